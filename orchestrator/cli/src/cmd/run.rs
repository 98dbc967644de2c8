//! `copilot run`: the multi-process runtime. Starts the environment and the three agents from
//! the launch file, waits until every role answered the first state, runs the scheme (lockstep,
//! or paced with `--rate`) through the supervised step loop (deaths detected by pidfd, per-role
//! fallbacks, restarts per `--faults`), records every step and fault event, stops the processes
//! and cleans up. The run's assembly is `copilot_runtime::session`'s; here are the options, the
//! artifacts (made by the study on first use) and the printing.

use super::output::{fmt_num, table};
use anyhow::{bail, Context, Result};
use clap::Args;
use copilot_core::decision_tree::TreeConfig;
use copilot_env::{EnvConfig, EnvVariant};
use copilot_ipc as ipc;
use copilot_protocol::services::RunName;
use copilot_runfile::json::write_json;
use copilot_runfile::latency::Latency;
use copilot_runfile::recorder::{RunMode, RunSummary};
use copilot_runtime::session::{self, SessionOutcome};
use std::path::PathBuf;

pub use super::run_options::{HumanArg, RunOptions};

#[derive(Debug, Args)]
pub struct RunArgs {
    /// The options of every run (shared with `copilot chaos`: the same options, the same run).
    #[command(flatten)]
    pub opts: RunOptions,
    /// No progress bars (they are shown only on a terminal anyway).
    #[arg(long)]
    pub quiet: bool,
    /// Also write metrics and latency as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// iceoryx2 (the runtime), or uds: the latency baseline over Unix domain sockets (lockstep,
    /// built-in agents, no launch file, no run file).
    #[arg(long, value_enum, default_value_t = Transport::Iceoryx2)]
    pub transport: Transport,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Transport {
    Iceoryx2,
    Uds,
}

/// `copilot uds-role`: one role process of the UDS baseline.
#[derive(Debug, Args)]
pub struct UdsRoleArgs {
    #[arg(long)]
    pub role: copilot_protocol::frames::Role,
    #[arg(long)]
    pub dir: PathBuf,
    #[arg(long, default_value = "invisible")]
    pub env: EnvVariant,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

pub fn uds_role(a: UdsRoleArgs) -> Result<()> {
    Ok(copilot_uds::role_main(
        a.role,
        &a.dir,
        EnvConfig::new(a.env),
        a.seed,
    )?)
}

fn run_uds(a: &RunOptions, run: &RunName) -> Result<(RunSummary, Latency)> {
    if a.rate.is_some() {
        bail!("--transport uds runs lockstep only: drop --rate");
    }
    let dir = std::env::temp_dir().join(format!("copilot-uds-{run}"));
    // 0700: the role sockets live here; nobody else may connect to them.
    copilot_protocol::artifact::create_private_dir_all(&dir)
        .with_context(|| format!("creating {}", dir.display()))?;
    let exe = std::env::current_exe().context("locating the copilot executable")?;
    let mut children = Vec::new();
    let result =
        copilot_uds::orchestrate(&dir, a.scheme, &TreeConfig::default(), a.steps, &mut || {
            for role in ["env", "human", "td3", "blocker"] {
                let mut cmd = std::process::Command::new(&exe);
                copilot_runtime::rt_priority::start_children_at_original(&mut cmd);
                copilot_runtime::role_command::die_with_parent(&mut cmd);
                let c = cmd
                    .args(["uds-role", "--role", role, "--dir"])
                    .arg(&dir)
                    .args(["--env", a.env.name(), "--seed", &a.seed.to_string()])
                    .spawn()
                    .map_err(|e| copilot_uds::UdsError::Spawn(format!("the uds {role}: {e}")))?;
                children.push(c);
            }
            Ok(())
        });
    for c in children.iter_mut() {
        let _ = c.kill();
        let _ = c.wait();
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(result?)
}

/// The run's name: `--run`, else r<pid>-<unix ms>.
pub fn run_name(a: &RunOptions) -> Result<RunName> {
    Ok(match a.run.clone() {
        Some(r) => r,
        None => RunName::new(&format!("r{}-{}", std::process::id(), session::unix_ms()))?,
    })
}

pub fn run(a: RunArgs) -> Result<()> {
    ipc::init();
    let run = run_name(&a.opts)?;
    if a.transport == Transport::Uds {
        return uds_baseline(&a, &run);
    }
    let prepared = prepare(&a, run)?;
    super::run_options::print_roles(&prepared, "roles (as started):");
    let out = prepared.run()?;
    print_outcome(&a.opts, &out);
    if let Some(p) = &a.json {
        write_json(p, &outcome_json(&a.opts, &out))?;
    }
    if out.output.interrupted {
        bail!("interrupted after {} steps", out.output.summary.steps_run);
    }
    Ok(())
}

/// The run the options ask for ([`super::run_options::prepare`], `copilot run`'s defaults).
pub fn prepare(a: &RunArgs, run: RunName) -> Result<session::PreparedSession> {
    let say = &mut |line: String| eprintln!("{line}");
    super::run_options::prepare(
        &a.opts,
        run,
        &mut super::run_options::Command {
            defaults: session::RUN_DEFAULTS,
            overrides: Vec::new(),
            progress: !a.quiet,
            say,
        },
    )
}

/// `--transport uds`: the baseline run, its latency table and JSON.
fn uds_baseline(a: &RunArgs, run: &RunName) -> Result<()> {
    let (summary, latency) = run_uds(&a.opts, run)?;
    outln!(
        "{} over Unix domain sockets (baseline), {} steps, lockstep",
        a.opts.scheme.label(),
        summary.steps_run
    );
    out!("{}", latency.table());
    if let Some(p) = &a.json {
        let doc = serde_json::json!({
            "run": run.to_string(), "transport": "uds", "scheme": a.opts.scheme.name(),
            "steps": summary.steps_run, "latency": latency.json(),
            "metrics": summary.metrics,
        });
        write_json(p, &doc)?;
    }
    Ok(())
}

/// "lockstep", or "paced R Hz, deadline D us".
fn mode_text(mode: &RunMode) -> String {
    match mode {
        RunMode::Lockstep => "lockstep".to_string(),
        RunMode::Paced {
            rate_hz,
            deadlines_ns,
        } => {
            format!("paced {rate_hz} Hz, deadline {} us", deadlines_ns[0] / 1000)
        }
    }
}

/// The metrics table, the latency table, the frame counts, the faults and the run file.
pub fn print_outcome(a: &RunOptions, out: &SessionOutcome) {
    let (summary, latency, r) = (&out.output.summary, &out.output.latency, &out.output.report);
    let rows: Vec<(&str, String)> = summary
        .metrics
        .figures()
        .iter()
        .map(|(k, v)| (*k, fmt_num(*v)))
        .collect();
    let title = format!(
        "{} on the {} grid, {} steps, seed {}, {} (run {}, {} processes)",
        a.scheme.label(),
        a.env.name(),
        summary.steps_run,
        a.seed,
        mode_text(&out.mode),
        out.run,
        out.processes
    );
    out!("{}", table(&title, &rows));
    out!("{}", latency.table());
    outln!(
        "  malformed frames: human {}, td3 {}, blocker {}; late frames dropped: {}",
        summary.malformed[0],
        summary.malformed[1],
        summary.malformed[2],
        summary.late.iter().sum::<u64>()
    );
    super::chaos::print_senders(&r.inputs.rejected_by_sender);
    if let Some(l) = &r.lateness {
        outln!("  {}", lateness_text(l));
    }
    let restarts: u32 = r.recovery.restarts.values().sum();
    if r.inputs.degraded_steps > 0
        || restarts > 0
        || r.recovery.lost_steps > 0
        || r.recovery.duplicated_steps > 0
    {
        outln!(
            "  faults: {} steps degraded, {restarts} restarts, {} lost steps, {} duplicated steps (events: copilot report {})",
            r.inputs.degraded_steps,
            r.recovery.lost_steps,
            r.recovery.duplicated_steps,
            out.run_file.display()
        );
    }
    outln!("run file: {}", out.run_file.display());
}

/// A paced run's late releases and what `--late` did about them, in one line.
pub fn lateness_text(l: &copilot_runtime::supervised::Lateness) -> String {
    format!(
        "schedule (--late {}): {} steps released more than {} us late, the worst {} us late; {} re-anchors, {} periods skipped",
        l.policy,
        l.late_steps,
        l.late_after_ns / 1_000,
        fmt_num(l.worst_late_ns as f64 / 1e3),
        l.reanchors,
        l.periods_skipped
    )
}

/// `--json`: the run's figures, latency, frame counts, faults, commands and artifacts.
pub fn outcome_json(a: &RunOptions, out: &SessionOutcome) -> serde_json::Value {
    let (summary, latency, r) = (&out.output.summary, &out.output.latency, &out.output.report);
    let command_lines: serde_json::Map<String, serde_json::Value> = out
        .commands
        .iter()
        .map(|(r, argv)| (r.name().to_string(), serde_json::json!(argv)))
        .collect();
    let artifacts: serde_json::Map<String, serde_json::Value> = out
        .artifacts
        .iter()
        .map(|(k, v)| (k.to_string(), serde_json::json!(v.display().to_string())))
        .collect();
    let figures = super::output::metrics_json(&summary.metrics.figures());
    serde_json::json!({
        "run": out.run.to_string(), "scheme": a.scheme.name(), "env": a.env.name(),
        "steps": summary.steps_run, "seed": a.seed, "mode": super::output::mode_json(&out.mode), "wait": a.wait.name(),
        "metrics": figures, "latency": latency.json(),
        "malformed": super::output::per_agent(&summary.malformed),
        "rejected": r.inputs.malformed, "rejected_by_sender": r.inputs.rejected_by_sender,
        "late": super::output::per_agent(&summary.late),
        "degraded_steps": r.inputs.degraded_steps, "restarts": r.recovery.restarts,
        "lost_steps": r.recovery.lost_steps, "duplicated_steps": r.recovery.duplicated_steps,
        "events": r.events.len(), "lateness": r.lateness,
        "interrupted": out.output.interrupted, "run_file": out.run_file.display().to_string(),
        "commands": command_lines,
        "artifacts": artifacts,
    })
}
