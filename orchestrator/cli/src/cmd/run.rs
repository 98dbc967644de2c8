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
use copilot_core::Scheme;
use copilot_env::{EnvConfig, EnvVariant};
use copilot_ipc::{self as ipc, WaitStrategy};
use copilot_protocol::frames::Role;
use copilot_protocol::services::RunName;
use copilot_runfile::json::write_json;
use copilot_runfile::latency::Latency;
use copilot_runfile::recorder::{RunMode, RunSummary};
use copilot_runtime::session::{
    self, Artifacts, PreparedSession, SessionOutcome, SessionPlan, SessionRequest,
};
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct RunArgs {
    /// Control scheme: td3, eeg-nb, eeg-fb, co-nb, co-ppb, co-fb, co-fb-sp, eeg-nb-sc.
    #[arg(long, default_value = "co-fb")]
    pub scheme: Scheme,
    /// Environment variant: visible or invisible.
    #[arg(long, default_value = "invisible")]
    pub env: EnvVariant,
    /// EEG subject (passed to the human agent's command as {subject}; the synthetic subject
    /// calibrated on first use); default 1. Not with --calibration, whose file is the subject.
    #[arg(long)]
    pub subject: Option<u32>,
    /// Number of steps.
    #[arg(long, default_value_t = 1000, value_parser = super::output::step_count, allow_negative_numbers = true)]
    pub steps: u64,
    /// Master seed; every role derives its own stream from it.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Paced mode at this step rate (Hz); without it the run is lockstep (as fast as possible).
    #[arg(long, value_parser = super::output::step_rate, allow_negative_numbers = true)]
    pub rate: Option<f64>,
    /// Paced mode: each agent's deadline after the state is published, in microseconds
    /// (default: half a period).
    #[arg(long)]
    pub deadline_us: Option<u64>,
    /// How the orchestrator waits for frames: event, spin or hybrid.
    #[arg(long, default_value = "event")]
    pub wait: WaitStrategy,
    /// Which agents the built-in launch file starts: trained (TD3 and blocker weights and a
    /// calibrated synthetic EEG subject, made on first use and cached) or stand-in (scripted
    /// human, oracle in the TD3 role, exact wall blocker). Ignored with --launch.
    #[arg(long, value_enum, default_value_t = Agents::Trained)]
    pub agents: Agents,
    /// The human of the built-in trained launch file: replay (the calibration's out-of-fold
    /// outputs) or online (a fifth process, the EEG source, streams the calibration's raw EEG
    /// and the human decodes every window in the loop: config/launch-online.toml). Ignored
    /// with --launch.
    #[arg(long, value_enum, default_value_t = HumanArg::Replay)]
    pub human: HumanArg,
    /// Calibration artifact for the human role (the launch file's `{calibration}`), e.g. a real
    /// subject written by `copilot calibrate --dataset eegmmidb --path DIR --out OUT`; default:
    /// a calibrated synthetic subject (--human online: the --eeg subject), made on first use.
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// --human online without --calibration: the EEGMMIDB subject folder (SNNN) the human is
    /// calibrated on and the EEG source streams (calibrated on first use and cached); default:
    /// the tree's tests/data/eegmmidb/S001.
    #[arg(long, conflicts_with = "calibration")]
    pub eeg: Option<PathBuf>,
    /// TD3 weights for the TD3 role (`{td3_weights}`; `copilot train --out DIR` writes them);
    /// default: trained on the embedded defaults on first use.
    #[arg(long)]
    pub td3_weights: Option<PathBuf>,
    /// Blocker weights (`{blocker_weights}`); default: trained on first use.
    #[arg(long)]
    pub blocker_weights: Option<PathBuf>,
    /// No progress bars (they are shown only on a terminal anyway).
    #[arg(long)]
    pub quiet: bool,
    #[command(flatten)]
    pub cache: super::cache_arg::CacheArg,
    /// Launch file naming each role's command line (default: the built-in
    /// config/launch-trained.toml, or config/launch.toml with --agents stand-in).
    #[arg(long)]
    pub launch: Option<PathBuf>,
    /// Run name (services live under copilot/<run>/); default r<pid>-<unix ms>.
    #[arg(long)]
    pub run: Option<RunName>,
    /// Run file to write (default: <cache dir>/runs/<run>.run).
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Seconds every role may take to start and answer the first state.
    #[arg(long, default_value_t = 30)]
    pub startup_timeout_s: u64,
    /// A role that runs elsewhere (repeatable): not started from the launch file; the run
    /// waits for it to join, e.g. through `copilot bridge --side orchestrator --role ROLE` for a
    /// role on another host (docs/DESIGN.md "Deployment").
    #[arg(long, value_parser = remote_role)]
    pub remote: Vec<Role>,
    /// Lockstep: milliseconds an agent may take before its frame counts as missing (default:
    /// 2000, or the `input_timeout_ms` of --faults); also how long a live environment may stay
    /// silent.
    #[arg(long)]
    pub lockstep_timeout_ms: Option<u64>,
    /// Fault-tolerance settings: restart policy per role, blocker fallback, health checks
    /// (config/faults/*.toml). Default: config/faults/default.toml (restart-and-wait).
    #[arg(long)]
    pub faults: Option<PathBuf>,
    /// Serve the control channel, so that `copilot swap ROLE --run RUN -- CMD` can replace a
    /// role's process during the run.
    #[arg(long)]
    pub control: bool,
    /// Also write metrics and latency as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// iceoryx2 (the runtime), or uds: the latency baseline over Unix domain sockets (lockstep,
    /// built-in agents, no launch file, no run file).
    #[arg(long, value_enum, default_value_t = Transport::Iceoryx2)]
    pub transport: Transport,
}

/// Which agents fill the roles; the same words as `copilot reproduce --agents`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Agents {
    /// TD3 and blocker weights and a calibrated synthetic EEG subject.
    Trained,
    /// Scripted human, oracle in the TD3 role, exact wall blocker (`builtin` before).
    #[value(alias = "builtin")]
    StandIn,
}

/// How the trained launch file's human decodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum HumanArg {
    Replay,
    Online,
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

fn run_uds(a: &RunArgs, run: &RunName) -> Result<(RunSummary, Latency)> {
    if a.rate.is_some() {
        bail!("--transport uds runs lockstep only: drop --rate");
    }
    let dir = std::env::temp_dir().join(format!("copilot-uds-{run}"));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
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
fn run_name(a: &RunArgs) -> Result<RunName> {
    Ok(match a.run.clone() {
        Some(r) => r,
        None => RunName::new(&format!("r{}-{}", std::process::id(), session::unix_ms()))?,
    })
}

pub fn run(a: RunArgs) -> Result<()> {
    ipc::init();
    let run = run_name(&a)?;
    if let (Some(n), Some(c)) = (a.subject, &a.calibration) {
        bail!(
            "--subject {n} with --calibration {}: the calibration file is the subject (the run records its subject); drop --subject",
            c.display()
        );
    }
    if a.transport == Transport::Uds {
        return uds_baseline(&a, &run);
    }
    let req = request(&a, run);
    let plan = session::plan(&req)?;
    let artifacts = artifacts(&a, &plan)?;
    let prepared = session::prepare(req, plan, artifacts)?;
    print_roles(&prepared);
    let out = prepared.run()?;
    print_outcome(&a, &out);
    if let Some(p) = &a.json {
        write_json(p, &outcome_json(&a, &out))?;
    }
    if out.output.interrupted {
        bail!("interrupted after {} steps", out.output.summary.steps_run);
    }
    Ok(())
}

/// `--transport uds`: the baseline run, its latency table and JSON.
fn uds_baseline(a: &RunArgs, run: &RunName) -> Result<()> {
    let (summary, latency) = run_uds(a, run)?;
    outln!(
        "{} over Unix domain sockets (baseline), {} steps, lockstep",
        a.scheme.label(),
        summary.steps_run
    );
    out!("{}", latency.table());
    if let Some(p) = &a.json {
        let doc = serde_json::json!({
            "run": run.to_string(), "transport": "uds", "scheme": a.scheme.name(),
            "steps": summary.steps_run, "latency": latency.json(),
            "metrics": summary.metrics,
        });
        write_json(p, &doc)?;
    }
    Ok(())
}

/// The runtime's request: the options as they are.
fn request(a: &RunArgs, run: RunName) -> SessionRequest {
    SessionRequest {
        run,
        scheme: a.scheme,
        env: a.env,
        subject: a.subject.unwrap_or(1),
        steps: a.steps,
        seed: a.seed,
        rate_hz: a.rate,
        deadline_us: a.deadline_us,
        wait: a.wait,
        agents: match a.agents {
            Agents::Trained => session::Agents::Trained,
            Agents::StandIn => session::Agents::StandIn,
        },
        human: match a.human {
            HumanArg::Replay => session::Human::Replay,
            HumanArg::Online => session::Human::Online,
        },
        eeg: a.eeg.clone(),
        cache: a.cache.dir.clone(),
        launch: a.launch.clone(),
        record: a.record.clone(),
        startup_timeout_s: a.startup_timeout_s,
        remote: a.remote.clone(),
        lockstep_timeout_ms: a.lockstep_timeout_ms,
        faults: a.faults.clone(),
        control: a.control,
    }
}

/// What runs, from the real command lines (not from what the defaults would have been).
fn print_roles(p: &PreparedSession) {
    outln!("roles (as started):");
    for (r, c) in p.commands() {
        outln!("  {:<8} {}", r.name(), c.argv().join(" "));
    }
    for r in p.remote() {
        outln!("  {:<8} (remote: waits for it to join)", r.name());
    }
    for (name, path) in p.artifacts() {
        outln!("  artifact {name}: {}", path.display());
    }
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
fn print_outcome(a: &RunArgs, out: &SessionOutcome) {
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

/// `--json`: the run's figures, latency, frame counts, faults, commands and artifacts.
fn outcome_json(a: &RunArgs, out: &SessionOutcome) -> serde_json::Value {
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
        "late": super::output::per_agent(&summary.late),
        "degraded_steps": r.inputs.degraded_steps, "restarts": r.recovery.restarts,
        "lost_steps": r.recovery.lost_steps, "duplicated_steps": r.recovery.duplicated_steps,
        "events": r.events.len(),
        "interrupted": out.output.interrupted, "run_file": out.run_file.display().to_string(),
        "commands": command_lines,
        "artifacts": artifacts,
    })
}

/// The default calibration of the online human: the --eeg subject folder, else the tree's
/// EEGMMIDB S001.
fn online_calibration(
    a: &RunArgs,
    cache: &std::path::Path,
    say: &mut dyn FnMut(String),
) -> Result<PathBuf> {
    let dir = match &a.eeg {
        Some(d) => d.clone(),
        None => copilot_study::defaults::tree_eegmmidb_subject().ok_or_else(|| {
            anyhow::anyhow!(
                "--human online: no --calibration or --eeg given, and the default recording tests/data/eegmmidb/S001 is not under the current directory or the checkout this binary was built from (run from the checkout, give --eeg DIR with an EEGMMIDB subject folder, or --calibration FILE from `copilot calibrate`)"
            )
        })?,
    };
    Ok(copilot_study::defaults::prepare_eegmmidb_calibration(
        cache, &dir, say,
    )?)
}

/// The artifact files the launch file's placeholders name: the ones given on the command line
/// (checked to load), the defaults (made on first use) for the rest, and nothing the launch file
/// does not use. A file given for a placeholder the launch file lacks is an error: no role
/// would read it. Here and not in the runtime: the defaults are trained and calibrated by the
/// study, and the files are checked by the model crates.
fn artifacts(a: &RunArgs, plan: &SessionPlan) -> Result<Artifacts> {
    let given = [
        ("calibration", &a.calibration),
        ("td3_weights", &a.td3_weights),
        ("blocker_weights", &a.blocker_weights),
    ];
    let mut out = Vec::new();
    for (name, file) in given {
        let placeholder = format!("{{{name}}}");
        let flag = format!("--{}", name.replace('_', "-"));
        match (file, plan.uses(name)) {
            (Some(p), false) => bail!(
                "{flag} {}: the launch file has no {placeholder} placeholder, so no role would read the file (the built-in --agents trained launch file has it; in your own launch file name {placeholder} in the role's command)",
                p.display()
            ),
            (Some(p), true) => {
                check_artifact(name, p).map_err(|e| anyhow::anyhow!("{flag} {}: {e}", p.display()))?;
                out.push((name, p.clone()));
            }
            (None, true) => out.push((name, default_artifact(a, name, &plan.cache)?)),
            (None, false) => {}
        }
    }
    Ok(out)
}

/// Whether a given artifact file loads as what its placeholder names.
fn check_artifact(name: &str, p: &std::path::Path) -> Result<(), String> {
    match name {
        "calibration" => copilot_decoder::Calibration::load(p)
            .map(|_| ())
            .map_err(|e| e.to_string()),
        "td3_weights" => copilot_td3::Td3Weights::load(p)
            .map(|_| ())
            .map_err(|e| e.to_string()),
        _ => copilot_blocker::BlockerWeights::load(p)
            .map(|_| ())
            .map_err(|e| e.to_string()),
    }
}

/// The default artifact of a placeholder, made on first use and cached.
fn default_artifact(a: &RunArgs, name: &str, cache: &std::path::Path) -> Result<PathBuf> {
    let say = &mut |line: String| eprintln!("{line}");
    Ok(match name {
        "calibration" if a.human == HumanArg::Online && a.launch.is_none() => {
            online_calibration(a, cache, say)?
        }
        "calibration" => {
            copilot_study::defaults::prepare_calibration(cache, a.subject.unwrap_or(1), say)?
        }
        "td3_weights" => copilot_study::defaults::prepare_td3(cache, a.env, !a.quiet, say)?,
        _ => copilot_study::defaults::prepare_blocker(cache, a.env, say)?,
    })
}

/// `--remote ROLE`: a role the orchestrator can wait for (not the orchestrator itself).
fn remote_role(s: &str) -> Result<Role, String> {
    match s.parse::<Role>() {
        Ok(r) if Role::AGENTS.contains(&r) || r == Role::Env => Ok(r),
        _ => Err(format!("'{s}': choose env, human, td3 or blocker")),
    }
}
