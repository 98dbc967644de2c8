//! `copilot chaos`: run a scheme over the four role processes while a schedule kills, stops or
//! terminates them, and report what the copilot did about it.

use super::output::{fmt_num, table};
use anyhow::{bail, Context, Result};
use clap::Args;
use copilot_core::check;
use copilot_core::decision_tree::TreeConfig;
use copilot_core::scheme::Scheme;
use copilot_protocol::frames::Role;
use copilot_protocol::services::RunName;
use copilot_runfile::json::write_json;
use copilot_runfile::latency::percentiles;
use copilot_runtime::chaos;
use copilot_runtime::fault_config::FaultConfig;
use copilot_runtime::supervised::{self, Fault, RoleCommand, RunReport, RunSpec};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// The compiled-in fault settings of chaos runs (every role restarted).
pub const CHAOS_FAULTS: &str = include_str!("../../../../config/faults/chaos.toml");

#[derive(Args, Debug)]
pub struct ChaosArgs {
    #[arg(long, default_value = "co-fb")]
    pub scheme: Scheme,
    /// visible or invisible.
    #[arg(long, default_value = "invisible")]
    pub env: String,
    #[arg(long, default_value_t = 1000, value_parser = super::output::step_count, allow_negative_numbers = true)]
    pub steps: u64,
    /// Master seed of the agents and of `--random`.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Paced at this many steps per second (default: lockstep).
    #[arg(long, value_parser = super::output::step_rate, allow_negative_numbers = true)]
    pub rate: Option<f64>,
    /// SIGKILL a role at a step: ROLE@STEP (repeatable).
    #[arg(long, value_name = "ROLE@STEP")]
    pub kill: Vec<String>,
    /// SIGSTOP a role at a step and SIGCONT it STEPS later: ROLE@STEP+STEPS (repeatable).
    #[arg(long, value_name = "ROLE@STEP+STEPS")]
    pub stop: Vec<String>,
    /// SIGTERM a role at a step: ROLE@STEP (repeatable).
    #[arg(long, value_name = "ROLE@STEP")]
    pub term: Vec<String>,
    /// Add N faults drawn from --seed.
    #[arg(long, default_value_t = 0)]
    pub random: usize,
    /// Leave the environment out of --random.
    #[arg(long)]
    pub no_env_faults: bool,
    /// Fault-tolerance settings (config/faults/*.toml); default: config/faults/chaos.toml.
    #[arg(long)]
    pub faults: Option<PathBuf>,
    /// Replace a role's command: ROLE=CMD ARGS... (whitespace-separated; `{run}` and `{seed}`
    /// are substituted). `ROLE=-` starts nothing: the role must be started by someone else.
    #[arg(long = "cmd", value_name = "ROLE=CMD")]
    pub cmds: Vec<String>,
    /// Run name (services under copilot/<run>/); default chaos-<pid>.
    #[arg(long)]
    pub run: Option<RunName>,
    /// Directory of the role binaries (default: beside this executable).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// Take the role commands from a launch file (the format of `copilot run --launch`,
    /// config/launch.toml); `{run}` and `{seed}` are filled in per (re)start. Default: the
    /// shipped binaries with their built-in models.
    #[arg(long)]
    pub launch: Option<PathBuf>,
    /// `{subject}` of the launch file.
    #[arg(long, default_value_t = 1)]
    pub subject: u32,
    /// Serve the control channel for `copilot swap`.
    #[arg(long)]
    pub control: bool,
    /// Kill the orchestrator instead, N times: each round starts a child chaos run (one role
    /// started by hand), SIGKILLs its orchestrator once it runs, and reports how long each role
    /// lives on and what was left in /dev/shm before and after the next run's cleanup.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub orchestrator_kills: usize,
    /// Check the run independently: re-simulate the grid from the seed and the recorded moves
    /// (every state and outcome must match), and run the same seed without faults and compare
    /// every step (in lockstep under restart-and-wait they must be equal).
    #[arg(long)]
    pub verify: bool,
    /// Show the role processes' stderr.
    #[arg(long)]
    pub verbose: bool,
    /// Write the report (figures, faults, events) as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write the run's event log (one JSON object per line).
    #[arg(long)]
    pub events: Option<PathBuf>,
    /// Run file to write: every step and every fault event (default: <cache>/runs/<run>.run;
    /// read it with `copilot report` and `copilot replay`).
    #[arg(long)]
    pub record: Option<PathBuf>,
    #[command(flatten)]
    pub cache: super::cache_arg::CacheArg,
}

/// The run file of a supervised run (`path`, else `<runs>/<run>.run`): its header from the spec.
pub fn recorder_for(
    spec: &RunSpec,
    env: &str,
    subject: u32,
    path: Option<&std::path::Path>,
    runs: &std::path::Path,
) -> Result<copilot_runfile::recorder::Recorder> {
    use copilot_runfile::recorder::{Recorder, RunHeader};
    let variant: copilot_env::EnvVariant = env
        .parse()
        .map_err(|e| anyhow::anyhow!("--env {env}: {e}"))?;
    let path = path
        .map(|p| p.to_path_buf())
        .unwrap_or_else(|| runs.join(format!("{}.run", spec.run)));
    let mode = copilot_runtime::pacing::run_mode(
        spec.timing.paced,
        spec.faults.input_timeout_ms.saturating_mul(1_000_000),
    );
    let header = RunHeader {
        run: spec.run.to_string(),
        scheme: spec.scheme,
        env: copilot_env::EnvConfig::new(variant),
        steps: spec.steps,
        seed: spec.seed,
        subject,
        tree: spec.tree,
        mode,
        wait: spec.timing.wait.name().to_string(),
        commands: spec
            .commands
            .iter()
            .map(|(r, c)| {
                let mut argv = vec![c.program.display().to_string()];
                argv.extend(c.args.iter().cloned());
                (r.name().to_string(), argv)
            })
            .collect(),
        started_unix_ms: copilot_runtime::session::unix_ms(),
        provenance: copilot_runtime::provenance::provenance(&[])?,
        clock: copilot_runtime::provenance::clock_anchor(),
    };
    Ok(Recorder::create(&path, header)?)
}

/// The faults `--kill`, `--stop`, `--term` and `--random` ask for, in step order.
fn fault_schedule(a: &ChaosArgs) -> Result<Vec<Fault>> {
    let mut schedule: Vec<Fault> = Vec::new();
    for (list, kind) in [(&a.kill, "kill"), (&a.stop, "stop"), (&a.term, "term")] {
        for s in list {
            schedule
                .push(chaos::parse_fault(s, kind).map_err(|e| anyhow::anyhow!("--{kind} {e}"))?);
        }
    }
    schedule.extend(chaos::random_schedule(
        a.random,
        a.steps,
        a.seed,
        !a.no_env_faults,
    ));
    if let Some(f) = schedule.iter().find(|f| f.step >= a.steps) {
        bail!(
            "a fault at step {} is beyond the run's {} steps: raise --steps or move the fault",
            f.step,
            a.steps
        );
    }
    schedule.sort_by_key(|f| f.step);
    Ok(schedule)
}

/// Each role's command: the default roles or `--launch`, with `--cmd ROLE=...` replacing (or
/// `ROLE=-` removing) one; every program named by a path must exist.
fn role_commands(a: &ChaosArgs) -> Result<BTreeMap<Role, RoleCommand>> {
    let bins = a
        .bin_dir
        .clone()
        .unwrap_or_else(copilot_runtime::launcher::bin_dir);
    let mut commands = match &a.launch {
        None => supervised::default_commands(&bins, &a.env)?,
        Some(p) => launch_commands(p, &bins, a)?,
    };
    for c in &a.cmds {
        let (role, cmd) = c
            .split_once('=')
            .with_context(|| format!("--cmd '{c}': expected ROLE=CMD ARGS..."))?;
        let role: Role = role
            .parse()
            .map_err(|e| anyhow::anyhow!("--cmd '{c}': {e}"))?;
        if cmd.trim() == "-" {
            commands.remove(&role);
            continue;
        }
        let argv: Vec<String> = cmd.split_whitespace().map(String::from).collect();
        let rc = RoleCommand::from_argv(&argv)
            .with_context(|| format!("--cmd '{c}': the command is empty"))?;
        commands.insert(role, rc);
    }
    for (r, c) in &commands {
        if c.program.components().count() > 1 && !c.program.exists() {
            bail!(
                "the {r} command {} does not exist: build the binaries (cargo build --bins) or give --bin-dir / --cmd",
                c.program.display()
            );
        }
    }
    Ok(commands)
}

pub fn build_spec(a: &ChaosArgs) -> Result<RunSpec> {
    let run = match &a.run {
        Some(r) => r.clone(),
        None => RunName::new(&format!("chaos-{}", std::process::id()))?,
    };
    let faults = match &a.faults {
        Some(p) => FaultConfig::load(p)?,
        None => FaultConfig::parse(CHAOS_FAULTS)?,
    };
    let schedule = fault_schedule(a)?;
    let commands = role_commands(a)?;
    let mut spec = RunSpec::new(run, a.scheme, a.steps);
    spec.tree = TreeConfig {
        blocker_missing: faults.blocker_missing,
        ..TreeConfig::default()
    };
    spec.seed = a.seed;
    // The same clock as `copilot run --rate`: the agents' deadline half a period.
    spec.timing.paced = a
        .rate
        .map(|hz| copilot_runtime::pacing::paced_mode(hz, None))
        .transpose()?;
    spec.faults = faults;
    spec.commands = commands;
    spec.schedule = schedule;
    spec.quiet = !a.verbose;
    spec.control = a.control;
    let per_fault_ms = spec.timing.env_timeout_ms.saturating_add(
        spec.faults
            .roles
            .values()
            .map(|c| c.backoff_max_ms)
            .max()
            .unwrap_or(0),
    );
    spec.timing.max_wall_ms = Some(chaos::time_bound_ms(
        a.steps,
        spec.schedule.len(),
        copilot_runtime::pacing::period_ns(a.rate),
        per_fault_ms,
    ));
    Ok(spec)
}

/// The role commands of a launch file, with everything but `{run}` and `{seed}` expanded (the
/// supervised loop fills those in at every start).
fn launch_commands(
    path: &std::path::Path,
    bins: &std::path::Path,
    a: &ChaosArgs,
) -> Result<BTreeMap<Role, RoleCommand>> {
    use copilot_runtime::launcher::{self, LaunchFile};
    let file = LaunchFile::load(path)?;
    let vars = launcher::run_vars(bins, &a.cache.path(), &a.env, a.subject, a.steps, a.rate);
    copilot_runtime::role_command::from_launch(&file, &vars)
        .with_context(|| format!("{}", path.display()))
}

/// Which agents the chaos run starts: by default the role binaries' built-in models (stand-in
/// agents, no trained artifact), which a reader of its figures must know.
fn print_roles(a: &ChaosArgs, spec: &RunSpec) {
    if a.launch.is_none() && a.cmds.is_empty() {
        outln!("roles: the role binaries' built-in models (stand-in agents, no trained artifact; --launch or --cmd for others):");
    } else {
        outln!("roles (as given):");
    }
    for (role, c) in &spec.commands {
        outln!("  {:<8} {}", role.name(), c.argv().join(" "));
    }
}

pub fn print(r: &RunReport) {
    let det = percentiles(&r.detection_us());
    let back = percentiles(&r.back_in_loop_us());
    let restarts: u32 = r.recovery.restarts.values().sum();
    let mut rows = vec![
        ("steps", format!("{}/{}", r.steps_done, r.steps_requested)),
        (
            "faults injected",
            r.faults.iter().filter(|f| f.injected).count().to_string(),
        ),
        ("detection p50 (us)", fmt_num(det.p50)),
        ("detection max (us)", fmt_num(det.max)),
        ("back in loop p50 (us)", fmt_num(back.p50)),
        ("back in loop max (us)", fmt_num(back.max)),
        ("steps degraded", r.inputs.degraded_steps.to_string()),
        ("restarts", restarts.to_string()),
        ("lost steps", r.recovery.lost_steps.to_string()),
        ("duplicated steps", r.recovery.duplicated_steps.to_string()),
        (
            "env steps fast-forwarded",
            r.recovery.env_forwarded_steps.to_string(),
        ),
        ("halted steps", r.inputs.halted_steps.to_string()),
        ("unguarded steps", r.inputs.unguarded_steps.to_string()),
        ("late frames", r.inputs.late_frames.to_string()),
        ("orchestrator survived", r.orchestrator_survived.to_string()),
    ];
    let malformed: u64 = r.inputs.malformed.values().flat_map(|m| m.values()).sum();
    rows.push(("malformed frames", malformed.to_string()));
    out!(
        "{}",
        table(&format!("chaos run {} ({})", r.run, r.scheme), &rows)
    );
    outln!("faults:");
    for f in &r.faults {
        outln!(
            "  {:<8} {:<7} @{:<6} detected {:>9} us by {:<26} back in {:>9} us",
            f.fault.role.name(),
            match f.fault.kind {
                supervised::FaultKind::Kill => "kill".to_string(),
                supervised::FaultKind::Term => "term".to_string(),
                supervised::FaultKind::Stop { steps } => format!("stop+{steps}"),
            },
            f.fault.step,
            f.detection_us.map_or("-".into(), fmt_num),
            if f.injected {
                f.how_detected.as_str()
            } else {
                "(not injected)"
            },
            f.back_in_loop_us.map_or("-".into(), fmt_num),
        );
    }
    if !r.inputs.degraded_by.is_empty() {
        outln!("degraded steps by cause:");
        for (k, v) in &r.inputs.degraded_by {
            outln!("  {k:<20} {v}");
        }
    }
    for (role, m) in &r.inputs.malformed {
        for (why, n) in m {
            outln!("  malformed {role}: {why} x{n}");
        }
    }
}

/// What `--verify` found.
#[derive(serde::Serialize)]
pub struct Verification {
    /// The grid re-simulated from the seed and the recorded executed moves.
    pub resimulation: check::CheckOutcome,
    /// The same seed without faults, compared step by step.
    pub against_fault_free: check::CheckOutcome,
    /// Whether the two runs must be equal (lockstep, every role restart-and-wait).
    pub must_equal: bool,
}

impl Verification {
    fn problems(&self) -> Vec<String> {
        let mut bad = Vec::new();
        if !self.resimulation.agrees() {
            bad.push(format!(
                "{} steps disagree with the re-simulated grid (first: {})",
                self.resimulation.differing_steps,
                self.resimulation.first.as_deref().unwrap_or("-")
            ));
        }
        if self.must_equal && !self.against_fault_free.agrees() {
            bad.push(format!(
                "{} steps differ from the fault-free run (first: {})",
                self.against_fault_free.differing_steps,
                self.against_fault_free.first.as_deref().unwrap_or("-")
            ));
        }
        bad
    }

    fn print(&self) {
        let line = |name: &str, c: &check::CheckOutcome| {
            outln!(
                "  {name:<28} {} steps, {} differ{}",
                c.steps,
                c.differing_steps,
                c.first
                    .as_ref()
                    .map_or(String::new(), |f| format!(" (first: {f})"))
            )
        };
        outln!("verification:");
        line("re-simulated grid", &self.resimulation);
        line("fault-free run, same seed", &self.against_fault_free);
    }
}

#[derive(serde::Serialize)]
struct ChaosJson<'a> {
    #[serde(flatten)]
    report: &'a RunReport,
    verification: Option<&'a Verification>,
}

/// `--verify`: the independent checks of a finished chaos run (its records, its spec).
fn verify(
    a: &ChaosArgs,
    spec: &RunSpec,
    records: &[copilot_core::evaluator::StepRecord],
) -> Result<Verification> {
    let variant: copilot_env::EnvVariant = a
        .env
        .parse()
        .map_err(|e| anyhow::anyhow!("--env {}: {e}", a.env))?;
    let resimulation = check::resimulate(
        records,
        copilot_env::EnvConfig::new(variant),
        copilot_protocol::seed::derive(spec.seed, "env"),
    )?;
    let mut clean = spec.clone();
    clean.schedule.clear();
    clean.control = false;
    clean.run = RunName::new(&format!("{}-clean", spec.run))
        .or_else(|_| RunName::new(&format!("chaos-clean-{}", std::process::id())))?;
    let reference = supervised::run_full(clean, None, true).context("the fault-free run")?;
    let must_equal =
        spec.timing.paced.is_none() && spec.faults.roles.values().all(|c| c.restart.waits());
    Ok(Verification {
        resimulation,
        against_fault_free: check::compare(&reference.records, records),
        must_equal,
    })
}

pub fn run(a: ChaosArgs) -> Result<()> {
    if a.orchestrator_kills > 0 {
        return super::orchestrator_kill::run(a.orchestrator_kills, a.json.as_deref());
    }
    let spec = build_spec(&a)?;
    let kept = a.verify.then(|| spec.clone());
    if let Some(ms) = spec.timing.max_wall_ms {
        outln!(
            "chaos run {}: {} steps, {} faults; it ends within {:.0} s (its watchdog)",
            spec.run,
            spec.steps,
            spec.schedule.len(),
            ms as f64 / 1e3
        );
    }
    print_roles(&a, &spec);
    // The name before the file: a second run of this name must not touch this run's file.
    let claim = supervised::claim(&spec.run).context("chaos run")?;
    let runs = a.cache.runs_dir();
    let rec = recorder_for(&spec, &a.env, a.subject, a.record.as_deref(), &runs)?;
    let out = supervised::run_claimed(spec, Some(rec), a.verify, claim).context("chaos run")?;
    let report = out.report;
    print(&report);
    if let Some(p) = &out.run_file {
        outln!("run file: {}", p.display());
    }
    let verification = match &kept {
        Some(spec) => Some(verify(&a, spec, &out.records)?),
        None => None,
    };
    if let Some(v) = &verification {
        v.print();
    }
    if let Some(p) = &a.json {
        write_json(
            p,
            &ChaosJson {
                report: &report,
                verification: verification.as_ref(),
            },
        )?;
    }
    if let Some(p) = &a.events {
        let mut text = String::new();
        for e in &report.events {
            text.push_str(&serde_json::to_string(e)?);
            text.push('\n');
        }
        copilot_protocol::artifact::write_atomic(p, text.as_bytes())
            .with_context(|| format!("writing the event log {}", p.display()))?;
    }
    let mut bad = chaos::verdict(&report);
    bad.extend(verification.iter().flat_map(|v| v.problems()));
    if !bad.is_empty() {
        bail!("chaos run failed: {}", bad.join("; "));
    }
    Ok(())
}
