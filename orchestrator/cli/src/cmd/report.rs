//! `copilot report RUN`: the metrics, deadline misses and latency of a recorded run, and its
//! fault events (detections, fallbacks, recoveries, restarts, swaps) counted per kind and role.

use super::output::{fmt_num, table};
use anyhow::{bail, Result};
use clap::Args;
use copilot_core::Metrics;
use copilot_runfile::json::write_json;
use copilot_runfile::latency::Latency;
use copilot_runfile::recorder::{Entry, EventKind, RunEvent, RunHeader, RunReader, RunSummary};
use copilot_runtime::run_state::RunState;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Debug, Args)]
pub struct ReportArgs {
    /// The run file written by `copilot run`, or a run name recorded in the runs folder
    /// <cache>/runs (`copilot runs` lists them).
    pub run: PathBuf,
    #[command(flatten)]
    pub cache: super::cache_arg::CacheArg,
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
        EventKind::Rejected { reason, .. } => format!("rejected:{}", reason.name()),
        other => other.name().to_string(),
    }
}

/// What an event counts for: a `rejected` event stands for its frames, any other for itself.
fn weight(k: &EventKind) -> u64 {
    match k {
        EventKind::Rejected { frames, .. } => u64::from(*frames),
        _ => 1,
    }
}

/// A `rejected` event's sender as the report names it: the pid, or `unknown` (0).
fn sender_key(sender: u32) -> String {
    match sender {
        0 => "unknown".into(),
        p => p.to_string(),
    }
}

fn event_json(e: &RunEvent, t0: u64) -> serde_json::Value {
    serde_json::json!({
        "t_ns": e.t_ns, "t_since_start_ns": e.t_ns.saturating_sub(t0), "step": e.step,
        "role": e.role.map(|r| r.name()), "kind": e.kind.name(),
        "reason": match e.kind { EventKind::Malformed { reason } | EventKind::Rejected { reason, .. } => Some(reason.name()), _ => None },
        "sender": match e.kind { EventKind::Rejected { sender, .. } => Some(sender_key(sender)), _ => None },
        "frames": match e.kind { EventKind::Rejected { frames, .. } => Some(frames), _ => None },
        "detail": e.detail,
    })
}

/// What a run file holds, tallied.
struct Tally {
    metrics: Metrics,
    latency: Latency,
    /// kind -> role ("-" for the run as a whole) -> count (of frames, for `rejected:*`).
    counts: BTreeMap<String, BTreeMap<String, u64>>,
    /// role -> sender (pid or `unknown`) -> reason -> rejected frames.
    rejected_by_sender: BTreeMap<String, BTreeMap<String, BTreeMap<String, u64>>>,
    events: Vec<RunEvent>,
    summary: Option<RunSummary>,
}

/// Every entry of the file: the steps' metrics and latency, the events counted and kept.
fn tally(reader: &mut RunReader) -> Tally {
    let mut t = Tally {
        metrics: Metrics::default(),
        latency: Latency::new(),
        counts: BTreeMap::new(),
        rejected_by_sender: BTreeMap::new(),
        events: Vec::new(),
        summary: None,
    };
    for e in reader.by_ref() {
        match e {
            Entry::Step(row) => {
                t.metrics.add(&row.record.decision, &row.record.info);
                t.latency.add(&row);
            }
            Entry::Event(ev) => {
                let role = ev.role.map_or("-", |r| r.name()).to_string();
                *t.counts
                    .entry(kind_key(&ev.kind))
                    .or_default()
                    .entry(role.clone())
                    .or_default() += weight(&ev.kind);
                if let EventKind::Rejected {
                    reason,
                    sender,
                    frames,
                } = ev.kind
                {
                    *t.rejected_by_sender
                        .entry(role)
                        .or_default()
                        .entry(sender_key(sender))
                        .or_default()
                        .entry(reason.name().to_string())
                        .or_default() += u64::from(frames);
                }
                t.events.push(ev);
            }
            Entry::Summary(s) => t.summary = Some(s),
            Entry::Header(_) => {}
        }
    }
    t
}

pub fn run(a: ReportArgs) -> Result<()> {
    let path = copilot_runfile::folder::resolve_in(&a.run, &a.cache.runs_dir())?;
    let (h, mut reader) = RunReader::open(&path)?;
    let t = tally(&mut reader);
    // Damage first: a reader must not take the figures below for a whole run.
    let state = RunState::of(&h, reader.damaged.as_deref(), t.summary.as_ref());
    let damage = damage_of(&path, &state, t.metrics.steps);
    if let Some((d, _)) = &damage {
        outln!("{d}");
    }
    let rows: Vec<(&str, String)> = t
        .metrics
        .figures()
        .iter()
        .map(|(k, v)| (*k, fmt_num(*v)))
        .collect();
    out!(
        "{}",
        table(
            &format!(
                "run {} ({}): {} on the {} grid, seed {}, {}",
                h.run,
                reader.path().display(),
                h.scheme.label(),
                h.env.variant.name(),
                h.seed,
                mode_words(&h.mode)
            ),
            &rows
        )
    );
    out!("{}", t.latency.table());
    print_provenance(&h);
    let t0 = t.events.first().map_or(0, |e| e.t_ns);
    print_events(&t, t0, a.events);
    if let Some(p) = &a.json {
        write_json(p, &report_json(&h, &t, t0, &state, &reader))?;
    }
    match damage {
        Some((d, true)) => bail!("{d}"),
        _ => Ok(()),
    }
}

pub use copilot_runfile::view::mode_words;

/// Where the run came from: the build, the machine, the artifacts by hash, the clock anchor.
fn print_provenance(h: &RunHeader) {
    let p = &h.provenance;
    let m = &p.machine;
    outln!(
        "recorded by copilot {} (commit {}) on {} ({}, {} cores, Linux {})",
        p.version,
        p.commit,
        m.host,
        m.cpu,
        m.cores,
        m.kernel
    );
    for a in &p.artifacts {
        outln!(
            "  artifact {}: {} ({} bytes, sha256 {})",
            a.name,
            a.path,
            a.bytes,
            a.sha256
        );
    }
    let c = &h.clock;
    outln!(
        "  clock anchor: monotonic {} ns = unix {} ns (± {} ns)",
        c.monotonic_ns,
        c.unix_ns,
        c.uncertainty_ns
    );
}

/// The event counts per kind and role, every event with `--events`, the summary's faults.
fn print_events(t: &Tally, t0: u64, every: bool) {
    outln!("events ({} in all; --events lists them):", t.events.len());
    for (k, by_role) in &t.counts {
        let total: u64 = by_role.values().sum();
        let roles: Vec<String> = by_role.iter().map(|(r, n)| format!("{r} {n}")).collect();
        outln!("  {k:<24} {total:>7}   ({})", roles.join(", "));
    }
    if !t.rejected_by_sender.is_empty() {
        outln!("rejected frames by sender:");
        for (role, by_sender) in &t.rejected_by_sender {
            for (sender, by_reason) in by_sender {
                let reasons: Vec<String> =
                    by_reason.iter().map(|(r, n)| format!("{r} {n}")).collect();
                outln!("  {role:<8} pid {sender:<10} {}", reasons.join(", "));
            }
        }
    }
    if every {
        outln!(
            "  {:>12} {:>9} {:<8} {:<18} detail",
            "t (ms)",
            "step",
            "role",
            "kind"
        );
        for e in &t.events {
            outln!(
                "  {:>12.3} {:>9} {:<8} {:<18} {}",
                e.t_ns.saturating_sub(t0) as f64 / 1e6,
                e.step,
                e.role.map_or("-", |r| r.name()),
                kind_key(&e.kind),
                e.detail
            );
        }
    }
    if let Some(s) = &t.summary {
        outln!(
            "  degraded steps {}, lost steps {}, duplicated steps {}, restarts env/human/td3/blocker {:?}",
            s.degraded_steps, s.lost_steps, s.duplicated_steps, s.restarts
        );
    }
}

/// `--json`: the header, the figures, the events, the summary and whether the file is whole.
fn report_json(
    h: &RunHeader,
    t: &Tally,
    t0: u64,
    state: &RunState,
    reader: &RunReader,
) -> serde_json::Value {
    let figures = super::output::metrics_json(&t.metrics.figures());
    serde_json::json!({
        "header": copilot_runfile::view::header_json(h),
        "run": h.run, "scheme": h.scheme.name(), "env": h.env.variant.name(), "seed": h.seed,
        "mode": super::output::mode_json(&h.mode), "metrics": figures, "latency": t.latency.json(),
        "event_counts": t.counts,
        "rejected_by_sender": t.rejected_by_sender,
        "events": t.events.iter().map(|e| event_json(e, t0)).collect::<Vec<_>>(),
        "summary": t.summary.as_ref().map(|s| serde_json::json!({
            "steps_run": s.steps_run, "misses": super::output::per_agent(&s.misses),
            "malformed": super::output::per_agent(&s.malformed),
            "late": super::output::per_agent(&s.late), "interrupted": s.interrupted,
            "degraded_steps": s.degraded_steps,
            "lost_steps": s.lost_steps, "duplicated_steps": s.duplicated_steps,
            "restarts": super::output::per_role(&s.restarts),
        })),
        "complete": *state == RunState::Complete, "state": state.name(), "status": state.to_string(),
        "damaged": reader.damaged,
    })
}

/// What a reader must know before the figures of a run file that is not a whole finished run:
/// the run is still live, was damaged, or never finished (an error: the figures cover only the
/// steps recovered); or it was interrupted (said, not an error: the file is whole). None for a
/// complete run.
pub fn damage_of(path: &Path, state: &RunState, steps: u64) -> Option<(String, bool)> {
    let p = path.display();
    match state {
        RunState::Complete => None,
        RunState::Interrupted { .. } => Some((format!("run file {p}: {state}"), false)),
        RunState::Live { pid } => Some((
            format!(
                "run file {p} is being recorded (its orchestrator is pid {pid}): the {steps} steps written so far"
            ),
            true,
        )),
        RunState::Damaged(d) => Some((
            format!("run file {p} damaged after {steps} steps: {d}; {steps} complete steps recovered"),
            true,
        )),
        RunState::Unfinished => Some((
            format!(
                "run file {p} has no summary: the run did not finish (it failed or was killed); {steps} complete steps recovered"
            ),
            true,
        )),
    }
}
