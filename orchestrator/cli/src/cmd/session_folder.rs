//! A session folder of `copilot session` given to `copilot reproduce --session DIR` (every
//! block's run re-decided and checked: complete, every step asked for, every decision the
//! recorded one) and to `copilot export DIR --out FOLDER --format F` (every block's run
//! exported by `copilot-export`, one file per block).

use anyhow::{bail, Context, Result};
use copilot_runfile::json::write_json;
use copilot_runtime::study_session::{SessionIndex, INDEX_FILE};
use std::path::{Path, PathBuf};

/// Whether `dir` is a session folder (it holds the index).
pub fn is_session(dir: &Path) -> bool {
    dir.join(INDEX_FILE).is_file()
}

/// `copilot reproduce --session DIR`.
pub fn verify(dir: &Path, json: Option<&Path>) -> Result<()> {
    let index = SessionIndex::load(dir)?;
    outln!(
        "session {} (participant {}): re-deciding {} blocks' runs in {}",
        index.session,
        index.participant,
        index.block.len(),
        dir.display()
    );
    let mut problems = Vec::new();
    let mut rows = Vec::new();
    for (b, file) in index.run_files(dir) {
        let r = if file.exists() {
            super::replay::replay_file(&file).map_err(|e| format!("{e:#}"))
        } else {
            Err(format!("no run file {}", file.display()))
        };
        let (verdict, steps, mismatches, state) = match &r {
            Err(e) => (e.clone(), 0, 0, "missing".to_string()),
            Ok(r) => {
                let mut v = Vec::new();
                if let Some((d, _)) = &r.damage {
                    v.push(d.clone());
                }
                if r.steps != b.steps {
                    v.push(format!("{} of {} steps recorded", r.steps, b.steps));
                }
                if !r.mismatches.is_empty() {
                    v.push(format!("{} decisions differ", r.mismatches.len()));
                }
                let text = if v.is_empty() {
                    "ok".to_string()
                } else {
                    v.join("; ")
                };
                (
                    text,
                    r.steps,
                    r.mismatches.len(),
                    r.state.name().to_string(),
                )
            }
        };
        outln!(
            "  {:>2}. {:<16} {:<8} {:>8} steps  {:<11} {}",
            b.position,
            b.name,
            b.scheme,
            steps,
            state,
            verdict
        );
        if verdict != "ok" {
            problems.push(format!("block {}: {verdict}", b.name));
        }
        rows.push(serde_json::json!({
            "position": b.position, "block": b.name, "scheme": b.scheme, "env": b.env,
            "steps_asked": b.steps, "steps": steps, "mismatches": mismatches, "state": state,
            "run_file": file.display().to_string(), "ok": verdict == "ok", "verdict": verdict,
        }));
    }
    if let Some(p) = json {
        let doc = serde_json::json!({
            "session": index.session, "participant": index.participant, "order": index.order,
            "blocks": rows, "ok": problems.is_empty(),
        });
        write_json(p, &doc)?;
    }
    if !problems.is_empty() {
        bail!(
            "session {} does not reproduce: {}",
            index.session,
            problems.join("; ")
        );
    }
    outln!(
        "every block of session {} is complete and re-decides as recorded",
        index.session
    );
    Ok(())
}

/// The value of `--name V` or `--name=V` in `args`, and the arguments without it.
fn take_value(args: &[String], name: &str) -> (Option<String>, Vec<String>) {
    let (mut v, mut rest) = (None, Vec::new());
    let mut it = args.iter();
    while let Some(a) = it.next() {
        if a == name {
            v = it.next().cloned();
        } else if let Some(x) = a.strip_prefix(&format!("{name}=")) {
            v = Some(x.to_string());
        } else {
            rest.push(a.clone());
        }
    }
    (v, rest)
}

/// `copilot export` of a session folder (the arguments as given: the folder, `--out FOLDER`,
/// `--format F`, and what `copilot-export` takes besides); `None`: no session folder among
/// them, the arguments go to `copilot-export` untouched.
pub fn export(args: &[String]) -> Option<Result<()>> {
    let pos = args
        .iter()
        .position(|a| !a.starts_with('-') && is_session(Path::new(a)))?;
    Some(export_session(
        Path::new(&args[pos]),
        &[&args[..pos], &args[pos + 1..]].concat(),
    ))
}

fn export_session(dir: &Path, args: &[String]) -> Result<()> {
    let index = SessionIndex::load(dir)?;
    let (out, rest) = take_value(args, "--out");
    let (format, rest) = take_value(&rest, "--format");
    let (json, rest) = take_value(&rest, "--json");
    let (Some(out), Some(format)) = (out, format) else {
        bail!("exporting session folder {}: give --out FOLDER (one file per block is written into it) and --format parquet, csv or jsonl", dir.display());
    };
    if !["parquet", "csv", "jsonl"].contains(&format.as_str()) {
        bail!("--format {format}: choose parquet, csv or jsonl");
    }
    let out = PathBuf::from(out);
    if !out.is_dir() {
        // The folder asked for is made; its parent must exist (no folders made unasked).
        std::fs::create_dir(&out).with_context(|| {
            format!(
                "making the export folder {} (its parent folder must exist)",
                out.display()
            )
        })?;
    }
    let exe = super::sibling::find("export")?;
    let tmp = tempfile::tempdir().context("a temporary folder for the exports' JSON")?;
    let mut rows = Vec::new();
    for (b, file) in index.run_files(dir) {
        let target = out.join(format!("{}.{format}", b.name));
        let child_json = tmp.path().join(format!("{}.json", b.name));
        let st = std::process::Command::new(&exe)
            .arg(&file)
            .args(["--format", &format, "--out"])
            .arg(&target)
            .arg("--json")
            .arg(&child_json)
            .args(&rest)
            .status()
            .with_context(|| format!("starting {}", exe.display()))?;
        if !st.success() {
            bail!(
                "exporting block {} ({}) failed ({st}); the blocks before it are in {}",
                b.name,
                file.display(),
                out.display()
            );
        }
        let figures: serde_json::Value = std::fs::read(&child_json)
            .ok()
            .and_then(|t| serde_json::from_slice(&t).ok())
            .unwrap_or(serde_json::Value::Null);
        rows.push(serde_json::json!({
            "position": b.position, "block": b.name, "run_file": file.display().to_string(),
            "out": target.display().to_string(), "export": figures,
        }));
    }
    outln!(
        "exported the {} blocks of session {} into {}",
        rows.len(),
        index.session,
        out.display()
    );
    if let Some(j) = json {
        write_json(
            Path::new(&j),
            &serde_json::json!({"session": index.session, "blocks": rows}),
        )?;
    }
    Ok(())
}
