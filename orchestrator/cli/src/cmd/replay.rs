//! `copilot replay RUN`: re-run the decision tree on every recorded step's inputs and confirm
//! that each decision matches the recorded one. A role that was missing at a step (dead, hung,
//! late or malformed) is recorded as a missing input, so degraded steps are re-decided through
//! the same fallback and checked like the others.

use anyhow::{bail, Result};
use clap::Args;
use copilot_core::decide;
use copilot_runfile::json::write_json;
use copilot_runfile::recorder::{Entry, RunReader};
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The run file written by `copilot run`, or a run name recorded in the runs folder
    /// <cache>/runs (`copilot runs` lists them).
    pub run: PathBuf,
    #[command(flatten)]
    pub cache: super::cache_arg::CacheArg,
    /// Also write the result as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// What re-deciding a run file found.
pub struct Replayed {
    pub run: String,
    pub scheme: copilot_core::Scheme,
    pub steps: u64,
    /// Steps whose decision differs from the recorded one.
    pub mismatches: Vec<u64>,
    pub degraded: u64,
    pub damaged: Option<String>,
    pub state: copilot_runtime::run_state::RunState,
    /// What is wrong with the file (and whether that fails the replay).
    pub damage: Option<(String, bool)>,
}

/// Re-decide every step of the run file at `path`.
pub fn replay_file(path: &std::path::Path) -> Result<Replayed> {
    let (h, mut reader) = RunReader::open(path)?;
    let (mut n, mut bad, mut degraded) = (0u64, Vec::new(), 0u64);
    let mut summary = None;
    for e in reader.by_ref() {
        if let Entry::Summary(s) = &e {
            summary = Some(*s);
        }
        if let Entry::Step(row) = e {
            n += 1;
            if row.missed != 0 || row.malformed != 0 {
                degraded += 1;
            }
            let d = decide(h.scheme, &h.tree, &row.record.inputs);
            if d != row.record.decision {
                bad.push(row.record.step);
            }
        }
    }
    let state =
        copilot_runtime::run_state::RunState::of(&h, reader.damaged.as_deref(), summary.as_ref());
    let damage = super::report::damage_of(path, &state, n);
    Ok(Replayed {
        run: h.run,
        scheme: h.scheme,
        steps: n,
        mismatches: bad,
        degraded,
        damaged: reader.damaged.clone(),
        state,
        damage,
    })
}

pub fn run(a: ReplayArgs) -> Result<()> {
    let path = copilot_runfile::folder::resolve_in(&a.run, &a.cache.runs_dir())?;
    let r = replay_file(&path)?;
    let (n, bad, degraded, damage) = (r.steps, &r.mismatches, r.degraded, &r.damage);
    if let Some((d, _)) = damage {
        outln!("{d}");
    }
    outln!(
        "replayed {n} steps of run {} ({}): {} decisions match, {} differ ({degraded} degraded steps among them)",
        r.run,
        r.scheme.label(),
        n - bad.len() as u64,
        bad.len()
    );
    if let Some(p) = &a.json {
        let doc = serde_json::json!({
            "run": r.run, "scheme": r.scheme.name(), "steps": n,
            "mismatches": bad.len(), "degraded_steps": degraded, "first_mismatches": bad.iter().take(20).collect::<Vec<_>>(),
            "damaged": r.damaged, "complete": damage.is_none(), "state": r.state.name(),
        });
        write_json(p, &doc)?;
    }
    if !bad.is_empty() {
        bail!(
            "{} decisions differ from the recording (first at steps {:?})",
            bad.len(),
            &bad[..bad.len().min(10)]
        );
    }
    match damage {
        Some((d, true)) => bail!("{d}"),
        _ => Ok(()),
    }
}
