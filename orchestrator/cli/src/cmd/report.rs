//! `copilot report RUN`: the metrics, deadline misses and latency of a recorded run, and its
//! fault events (detections, fallbacks, recoveries, restarts, swaps) counted per kind and role.

use super::output::{fmt_num, table, write_json};
use anyhow::{bail, Result};
use clap::Args;
use copilot_core::Metrics;
use copilot_runfile::latency::Latency;
use copilot_runfile::recorder::{Entry, EventKind, RunEvent, RunReader};
use std::path::{Path, PathBuf};

#[derive(Debug, Args)]
pub struct ReportArgs {
    /// The run file written by `copilot run`, or a run name recorded in the runs folder
    /// (`copilot runs` lists them).
    pub run: PathBuf,
    /// Also write the report as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Also print every event (time since the run started, step, role, kind, detail).
    #[arg(long)]
    pub events: bool,
}

/// The key an event is counted under: its kind, a malformed frame's reason included.
fn kind_key(k: &EventKind) -> String {
    match k {
        EventKind::Malformed { reason } => format!("malformed:{}", reason.name()),
        other => other.name().to_string(),
    }
}

fn event_json(e: &RunEvent, t0: u64) -> serde_json::Value {
    serde_json::json!({
        "t_ns": e.t_ns, "t_since_start_ns": e.t_ns.saturating_sub(t0), "step": e.step,
        "role": e.role.map(|r| r.name()), "kind": e.kind.name(),
        "reason": match e.kind { EventKind::Malformed { reason } => Some(reason.name()), _ => None },
        "detail": e.detail,
    })
}

pub fn run(a: ReportArgs) -> Result<()> {
    let path = super::runs::resolve(&a.run)?;
    let (h, mut reader) = RunReader::open(&path)?;
    let mut metrics = Metrics::default();
    let mut latency = Latency::new();
    // kind -> role ("-" for the run as a whole) -> count.
    let mut counts =
        std::collections::BTreeMap::<String, std::collections::BTreeMap<String, u64>>::new();
    let mut events: Vec<RunEvent> = Vec::new();
    let mut summary = None;
    for e in reader.by_ref() {
        match e {
            Entry::Step(row) => {
                metrics.add(&row.record.decision, &row.record.info);
                latency.add(&row);
            }
            Entry::Event(ev) => {
                let role = ev.role.map_or("-", |r| r.name()).to_string();
                *counts
                    .entry(kind_key(&ev.kind))
                    .or_default()
                    .entry(role)
                    .or_default() += 1;
                events.push(ev);
            }
            Entry::Summary(s) => summary = Some(s),
            Entry::Header(_) => {}
        }
    }
    // Damage first: a reader must not take the figures below for a whole run.
    let damage = damage_of(
        &path,
        reader.damaged.as_deref(),
        summary.is_some(),
        metrics.steps,
    );
    if let Some(d) = &damage {
        println!("{d}");
    }
    let rows: Vec<(&str, String)> = metrics
        .figures()
        .iter()
        .map(|(k, v)| (*k, fmt_num(*v)))
        .collect();
    print!(
        "{}",
        table(
            &format!(
                "run {} ({}): {} on the {} grid, seed {}, {:?}",
                h.run,
                reader.path().display(),
                h.scheme.label(),
                h.env.variant.name(),
                h.seed,
                h.mode
            ),
            &rows
        )
    );
    print!("{}", latency.table());
    println!("events ({} in all; --events lists them):", events.len());
    for (k, by_role) in &counts {
        let total: u64 = by_role.values().sum();
        let roles: Vec<String> = by_role.iter().map(|(r, n)| format!("{r} {n}")).collect();
        println!("  {k:<24} {total:>7}   ({})", roles.join(", "));
    }
    let t0 = events.first().map_or(0, |e| e.t_ns);
    if a.events {
        println!(
            "  {:>12} {:>9} {:<8} {:<18} detail",
            "t (ms)", "step", "role", "kind"
        );
        for e in &events {
            println!(
                "  {:>12.3} {:>9} {:<8} {:<18} {}",
                e.t_ns.saturating_sub(t0) as f64 / 1e6,
                e.step,
                e.role.map_or("-", |r| r.name()),
                kind_key(&e.kind),
                e.detail
            );
        }
    }
    if let Some(s) = &summary {
        println!(
            "  degraded steps {}, lost steps {}, duplicated steps {}, restarts env/human/td3/blocker {:?}",
            s.degraded_steps, s.lost_steps, s.duplicated_steps, s.restarts
        );
    }
    let complete = damage.is_none();
    if let Some(p) = &a.json {
        let figures = super::output::metrics_json(&metrics.figures());
        let doc = serde_json::json!({
            "run": h.run, "scheme": h.scheme.name(), "env": h.env.variant.name(), "seed": h.seed,
            "mode": super::output::mode_json(&h.mode), "metrics": figures, "latency": latency.json(),
            "event_counts": counts,
            "events": events.iter().map(|e| event_json(e, t0)).collect::<Vec<_>>(),
            "summary": summary.map(|s| serde_json::json!({
                "steps_run": s.steps_run, "misses": super::output::per_agent(&s.misses),
                "malformed": super::output::per_agent(&s.malformed),
                "late": super::output::per_agent(&s.late), "interrupted": s.interrupted,
                "degraded_steps": s.degraded_steps,
                "lost_steps": s.lost_steps, "duplicated_steps": s.duplicated_steps,
                "restarts": super::output::per_role(&s.restarts),
            })),
            "complete": complete, "damaged": reader.damaged,
        });
        write_json(p, &doc)?;
    }
    match damage {
        Some(d) => bail!("{d}"),
        None => Ok(()),
    }
}

/// What is wrong with a run file that is not whole: damaged (truncated or corrupt after some
/// chunks) or without its summary (the run did not finish); None for a whole file.
pub fn damage_of(
    path: &Path,
    damaged: Option<&str>,
    has_summary: bool,
    steps: u64,
) -> Option<String> {
    match (damaged, has_summary) {
        (Some(d), _) => Some(format!(
            "run file {} damaged after {steps} steps: {d}; {steps} complete steps recovered",
            path.display()
        )),
        (None, false) => Some(format!(
            "run file {} has no summary: the run did not finish (a .partial file or a killed run); {steps} complete steps recovered",
            path.display()
        )),
        (None, true) => None,
    }
}
