//! `copilot report RUN`: the metrics, deadline misses and latency of a recorded run.

use super::output::{fmt_num, table, write_json};
use anyhow::Result;
use clap::Args;
use copilot_orchestrator::latency::Latency;
use copilot_orchestrator::recorder::{Entry, EventKind, RunReader};
use copilot_orchestrator::Metrics;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct ReportArgs {
    /// The run file written by `copilot run`.
    pub run: PathBuf,
    /// Also write the report as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

pub fn run(a: ReportArgs) -> Result<()> {
    let (h, mut reader) = RunReader::open(&a.run)?;
    let mut metrics = Metrics::default();
    let mut latency = Latency::new();
    let mut events = std::collections::BTreeMap::<String, u64>::new();
    let mut summary = None;
    for e in reader.by_ref() {
        match e {
            Entry::Step(row) => {
                metrics.add(&row.record.decision, &row.record.info);
                latency.add(&row);
            }
            Entry::Event(ev) => {
                let key = match ev.kind {
                    EventKind::DeadlineMiss { role } => format!("deadline miss ({role})"),
                    EventKind::Late { role } => format!("late frame ({role})"),
                    EventKind::Malformed { role, reason } => {
                        format!("malformed ({role}: {reason})")
                    }
                    EventKind::RoleExited { role, .. } => format!("exited ({role})"),
                    other => format!("{other:?}").to_lowercase(),
                };
                *events.entry(key).or_default() += 1;
            }
            Entry::Summary(s) => summary = Some(s),
            Entry::Header(_) => {}
        }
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
    for (k, n) in &events {
        println!("  event {k}: {n}");
    }
    let complete = summary.is_some() && reader.damaged.is_none();
    if let Some(d) = &reader.damaged {
        println!("  run file damaged after {} steps: {d}", metrics.steps);
    } else if summary.is_none() {
        println!("  run file has no summary: the run did not finish");
    }
    if let Some(p) = &a.json {
        let figures: serde_json::Map<String, serde_json::Value> = metrics
            .figures()
            .iter()
            .map(|(k, v)| (k.to_string(), serde_json::json!(v)))
            .collect();
        let doc = serde_json::json!({
            "run": h.run, "scheme": h.scheme.name(), "env": h.env.variant.name(), "seed": h.seed,
            "mode": format!("{:?}", h.mode), "metrics": figures, "latency": latency.json(),
            "events": events, "complete": complete, "damaged": reader.damaged,
        });
        write_json(p, &doc)?;
    }
    Ok(())
}
