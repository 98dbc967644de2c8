//! `copilot runs`: the recorded runs of the runs folder (`<cache dir>/runs`, where `copilot run`
//! records by default), newest first, with their scheme, grid, steps and state
//! ([`RunState`]: live, complete, interrupted, unfinished, damaged); `--clean-partial` removes
//! what failed or killed runs left (`.partial` files), never the file of a live run; `--clean`
//! SIGKILLs the stopped roles of dead runs and removes the dead nodes' shared memory and
//! registry files ([`copilot_runtime::dead_runs`]), never a live run's.

use anyhow::{bail, Context, Result};
use clap::Args;
use copilot_runfile::json::write_json;
use copilot_runfile::recorder::{Entry, RunReader};
use copilot_runtime::run_state::RunState;
use std::path::{Path, PathBuf};

#[derive(Debug, Args)]
pub struct RunsArgs {
    /// The runs folder (default: <cache>/runs).
    #[arg(long)]
    pub dir: Option<PathBuf>,
    #[command(flatten)]
    pub cache: super::cache_arg::CacheArg,
    /// Remove the `.partial` files of runs that did not finish (a live run's file is kept).
    #[arg(long)]
    pub clean_partial: bool,
    /// SIGKILL the stopped roles of runs whose orchestrator is dead (this user's processes
    /// only) and remove the shared memory and registry files of every dead node of a run; a
    /// live run is never touched.
    #[arg(long)]
    pub clean: bool,
    /// Also write the list as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// One recorded run as listed.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Listed {
    pub name: String,
    pub file: String,
    /// Last modification, UTC, `YYYY-MM-DD HH:MM:SS`.
    pub modified_utc: String,
    pub scheme: Option<String>,
    pub env: Option<String>,
    pub steps: u64,
    /// `live`, `complete`, `interrupted`, `unfinished`, `damaged` or `unreadable`.
    pub state: String,
    /// The state in words: `live (orchestrator pid 4242)`, `interrupted after 57 of 200
    /// steps`, `damaged: ...`, `unreadable: ...`.
    pub status: String,
    /// Whether `--clean-partial` may remove the file (not while its run is live).
    #[serde(skip)]
    cleanable: bool,
}

fn list_one(path: &Path) -> Listed {
    let file = path.display().to_string();
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let name = name
        .trim_end_matches(".partial")
        .trim_end_matches(".run")
        .to_string();
    let modified_utc = std::fs::metadata(path)
        .and_then(|m| m.modified())
        .ok()
        .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
        .map(|d| utc(d.as_secs()))
        .unwrap_or_else(|| "?".into());
    let mut out = Listed {
        name,
        file,
        modified_utc,
        scheme: None,
        env: None,
        steps: 0,
        state: "unreadable".into(),
        status: String::new(),
        cleanable: true,
    };
    match RunReader::open(path) {
        Err(e) => out.status = format!("unreadable: {e}"),
        Ok((h, mut reader)) => {
            out.scheme = Some(h.scheme.name().to_string());
            out.env = Some(h.env.variant.name().to_string());
            let mut summary = None;
            for e in reader.by_ref() {
                match e {
                    Entry::Step(_) => out.steps += 1,
                    Entry::Summary(s) => summary = Some(s),
                    _ => {}
                }
            }
            let state = RunState::of(&h, reader.damaged.as_deref(), summary.as_ref());
            out.state = state.name().into();
            out.status = state.to_string();
            out.cleanable = state.cleanable();
        }
    }
    out
}

/// `YYYY-MM-DD HH:MM:SS` of seconds since the epoch (UTC; civil-from-days, H. Hinnant).
pub fn utc(secs: u64) -> String {
    let days = i64::try_from(secs / 86_400).unwrap_or(i64::MAX / 2);
    let rem = secs % 86_400;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02} {:02}:{:02}:{:02}",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

pub fn run(a: RunsArgs) -> Result<()> {
    let dir = a.dir.clone().unwrap_or_else(|| a.cache.runs_dir());
    let mut listed = Vec::new();
    if dir.is_dir() {
        let entries =
            std::fs::read_dir(&dir).with_context(|| format!("reading {}", dir.display()))?;
        for e in entries {
            let p = e
                .with_context(|| format!("reading {}", dir.display()))?
                .path();
            let n = p.to_string_lossy();
            if n.ends_with(".run") || n.ends_with(".run.partial") {
                listed.push(list_one(&p));
            }
        }
    }
    listed.sort_by(|x, y| {
        y.modified_utc
            .cmp(&x.modified_utc)
            .then(x.name.cmp(&y.name))
    });
    outln!("runs in {} ({}):", dir.display(), listed.len());
    outln!(
        "  {:<32} {:<19} {:<9} {:<9} {:>9}  status",
        "name",
        "modified (UTC)",
        "scheme",
        "grid",
        "steps"
    );
    for r in &listed {
        outln!(
            "  {:<32} {:<19} {:<9} {:<9} {:>9}  {}",
            r.name,
            r.modified_utc,
            r.scheme.as_deref().unwrap_or("-"),
            r.env.as_deref().unwrap_or("-"),
            r.steps,
            r.status
        );
    }
    let mut removed = Vec::new();
    if a.clean_partial {
        let partial: Vec<&Listed> = listed
            .iter()
            .filter(|r| r.file.ends_with(".partial"))
            .collect();
        for r in partial.iter().filter(|r| r.cleanable) {
            std::fs::remove_file(&r.file).with_context(|| format!("removing {}", r.file))?;
            removed.push(r.file.clone());
        }
        let kept = partial.len() - removed.len();
        outln!(
            "removed {} .partial file(s); kept {kept} of live runs",
            removed.len()
        );
    }
    let cleaned = if a.clean {
        copilot_ipc::quiet_iceoryx2();
        let c = copilot_runtime::dead_runs::clean("copilot/")
            .context("cleaning up what dead runs left")?;
        let which = c
            .stopped_roles_killed
            .iter()
            .map(|s| format!("{}/{} (pid {})", s.run, s.role, s.pid))
            .collect::<Vec<_>>()
            .join(", ");
        outln!(
            "SIGKILLed {} stopped role(s) of dead runs{}{which}; removed the resources of {} dead node(s)",
            c.stopped_roles_killed.len(),
            if which.is_empty() { "" } else { ": " },
            c.nodes_cleaned
        );
        Some(c)
    } else {
        None
    };
    if let Some(p) = &a.json {
        write_json(
            p,
            &serde_json::json!({"dir": dir.display().to_string(), "runs": listed, "removed": removed, "cleaned": cleaned}),
        )?;
    }
    if let Some(c) = &cleaned {
        if !c.still_alive.is_empty() {
            bail!(
                "stopped roles of dead runs still alive after SIGKILL: {}",
                c.still_alive
                    .iter()
                    .map(|s| format!("{}/{} (pid {})", s.run, s.role, s.pid))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_dates_by_hand() {
        assert_eq!(utc(0), "1970-01-01 00:00:00");
        // 2000-02-29 12:34:56 (a leap day of a century leap year).
        assert_eq!(utc(951_827_696), "2000-02-29 12:34:56");
        assert_eq!(utc(1_797_724_800), "2026-12-20 00:00:00");
    }
}
