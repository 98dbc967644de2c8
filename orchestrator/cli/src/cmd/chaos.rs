//! `copilot chaos`: run a scheme over the four role processes while a schedule kills, stops or
//! terminates them, and report what the copilot did about it.

use super::output::{fmt_num, table};
use anyhow::{bail, Context, Result};
use clap::Args;
use copilot_core::check;
use copilot_protocol::frames::Role;
use copilot_protocol::services::RunName;
use copilot_runfile::json::write_json;
use copilot_runfile::latency::percentiles;
use copilot_runtime::chaos;
use copilot_runtime::session::{self, PreparedSession, RunPlan};
use copilot_runtime::supervised::{self, Fault, RunReport, RunSpec};
use std::path::PathBuf;

use super::run_options::RunOptions;

#[derive(Args, Debug)]
pub struct ChaosArgs {
    /// The options of every run (shared with `copilot run`: the same options, the same run;
    /// without --agents the stand-in agents, without --faults config/faults/chaos.toml).
    #[command(flatten)]
    pub opts: RunOptions,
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
    /// Replace a role's command: ROLE=CMD ARGS... (whitespace-separated; the launch file's
    /// placeholders, `{run}` and `{seed}` among them, are substituted). `ROLE=-` starts
    /// nothing: the role must be started by someone else (as --remote ROLE).
    #[arg(long = "cmd", value_name = "ROLE=CMD")]
    pub cmds: Vec<String>,
    /// Kill the orchestrator instead, N times: each round starts a child chaos run (one role
    /// started by hand), SIGKILLs its orchestrator once it runs, and reports how long each role
    /// lives on and what was left in /dev/shm before and after the next run's cleanup.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub orchestrator_kills: usize,
    /// With --orchestrator-kills: SIGSTOP these roles (env, human, td3, blocker; comma-separated)
    /// before each kill. The TD3 role is the one started by hand (not the orchestrator's child).
    #[arg(long, value_name = "ROLES", value_delimiter = ',')]
    pub stop_roles: Vec<Role>,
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
        a.opts.steps,
        a.opts.seed,
        !a.no_env_faults,
    ));
    if let Some(f) = schedule.iter().find(|f| f.step >= a.opts.steps) {
        bail!(
            "a fault at step {} is beyond the run's {} steps: raise --steps or move the fault",
            f.step,
            a.opts.steps
        );
    }
    schedule.sort_by_key(|f| f.step);
    Ok(schedule)
}

/// `--cmd ROLE=CMD ARGS...` (and `ROLE=-`): the roles the chaos run replaces.
fn overrides(a: &ChaosArgs) -> Result<Vec<(Role, Option<Vec<String>>)>> {
    let mut out = Vec::new();
    for c in &a.cmds {
        let (role, cmd) = c
            .split_once('=')
            .with_context(|| format!("--cmd '{c}': expected ROLE=CMD ARGS..."))?;
        let role: Role = role
            .parse()
            .map_err(|e| anyhow::anyhow!("--cmd '{c}': {e}"))?;
        if cmd.trim() == "-" {
            out.push((role, None));
            continue;
        }
        let argv: Vec<String> = cmd.split_whitespace().map(String::from).collect();
        if argv.is_empty() {
            bail!("--cmd '{c}': the command is empty");
        }
        out.push((role, Some(argv)));
    }
    Ok(out)
}

/// The chaos run's name: `--run`, else chaos-<pid>.
fn run_name(a: &ChaosArgs) -> Result<RunName> {
    Ok(match &a.opts.run {
        Some(r) => r.clone(),
        None => RunName::new(&format!("chaos-{}", std::process::id()))?,
    })
}

/// The run of `copilot run` with the same options ([`super::run_options::prepare`]), with
/// chaos's defaults for what they leave out.
pub fn prepare(a: &ChaosArgs) -> Result<PreparedSession> {
    let say = &mut |line: String| eprintln!("{line}");
    super::run_options::prepare(
        &a.opts,
        run_name(a)?,
        &mut super::run_options::Command {
            defaults: session::CHAOS_DEFAULTS,
            overrides: overrides(a)?,
            progress: false,
            say,
        },
    )
}

/// The plan's spec and what chaos adds: the fault schedule, the watchdog, the children's
/// stderr silenced unless `--verbose`, and a start that may be degraded (a fault may fall on
/// step 0).
pub fn build_spec(a: &ChaosArgs, plan: &RunPlan) -> Result<RunSpec> {
    let mut spec = plan.spec();
    spec.schedule = fault_schedule(a)?;
    spec.quiet = !a.verbose;
    spec.strict_start = false;
    let per_fault_ms = spec.timing.env_timeout_ms.saturating_add(
        spec.faults
            .roles
            .values()
            .map(|c| c.backoff_max_ms)
            .max()
            .unwrap_or(0),
    );
    if a.opts.time_bound_s.is_none() {
        spec.timing.max_wall_ms = Some(chaos::time_bound_ms(
            a.opts.steps,
            spec.schedule.len(),
            copilot_runtime::pacing::period_ns(a.opts.rate),
            per_fault_ms,
        ));
    }
    Ok(spec)
}

/// Which agents the chaos run starts: by default the stand-in agents (no trained artifact),
/// which a reader of its figures must know.
fn print_roles(a: &ChaosArgs, p: &PreparedSession) {
    use super::run_options::Agents;
    let title = match (&a.opts.launch, a.opts.agents, a.cmds.is_empty()) {
        (None, None, true) => "roles: the stand-in agents (scripted human, oracle in the TD3 role, wall blocker; no trained artifact; --agents trained, --launch or --cmd for others):",
        (None, Some(Agents::Trained), true) => "roles (the trained agents):",
        (None, Some(Agents::StandIn), true) => "roles (the stand-in agents):",
        _ => "roles (as given):",
    };
    super::run_options::print_roles(p, title);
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
    if let Some(l) = &r.lateness {
        rows.push(("late policy", l.policy.clone()));
        rows.push(("late steps", l.late_steps.to_string()));
        rows.push(("worst lateness (us)", fmt_num(l.worst_late_ns as f64 / 1e3)));
        rows.push(("re-anchors", l.reanchors.to_string()));
        rows.push(("periods skipped", l.periods_skipped.to_string()));
    }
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
    print_senders(&r.inputs.rejected_by_sender);
}

/// Rejected frames per role, sending process and reason (`copilot chaos`, `copilot run`).
pub fn print_senders(
    by: &std::collections::BTreeMap<
        String,
        std::collections::BTreeMap<String, std::collections::BTreeMap<String, u64>>,
    >,
) {
    for (role, senders) in by {
        for (sender, reasons) in senders {
            let r: Vec<String> = reasons.iter().map(|(k, n)| format!("{k} {n}")).collect();
            outln!(
                "  rejected {role} frames from pid {sender}: {}",
                r.join(", ")
            );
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
    let resimulation = check::resimulate(
        records,
        copilot_env::EnvConfig::new(a.opts.env),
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
    if let Some(r) = a
        .stop_roles
        .iter()
        .find(|r| r.agent_index().is_none() && **r != Role::Env)
    {
        bail!("--stop-roles {r}: only env, human, td3 and blocker can be stopped");
    }
    if a.orchestrator_kills > 0 {
        return super::orchestrator_kill::run(
            a.orchestrator_kills,
            &a.stop_roles,
            a.json.as_deref(),
        );
    }
    if !a.stop_roles.is_empty() {
        bail!("--stop-roles goes with --orchestrator-kills N (use --stop ROLE@STEP+N in a run)");
    }
    let prepared = prepare(&a)?;
    let spec = build_spec(&a, prepared.plan())?;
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
    print_roles(&a, &prepared);
    let out = prepared
        .run_spec(spec, a.verify)
        .context("chaos run")?
        .output;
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
