//! The options every command that starts a multi-process run shares (`copilot run`, `copilot
//! chaos`, the blocks of `copilot session`), and the one function that makes a run of them:
//! [`prepare`] checks them, resolves the artifacts (made by the study on first use) and hands
//! them to the runtime's run plan (`copilot_runtime::session`), so the same options give the
//! same spec, deadlines and agents whichever command was given them.

use anyhow::{bail, Result};
use clap::Args;
use copilot_core::Scheme;
use copilot_env::EnvVariant;
use copilot_ipc::WaitStrategy;
use copilot_protocol::frames::Role;
use copilot_protocol::services::RunName;
use copilot_runtime::pacing::LatePolicy;
use copilot_runtime::session::{
    self, Artifacts, CommandDefaults, PreparedSession, SessionPlan, SessionRequest,
};
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Args)]
pub struct RunOptions {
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
    /// Paced mode: what the schedule does after a step is released more than half a period
    /// late (a stall: the orchestrator or the environment stopped, an environment restart):
    /// anchor (default) restarts the schedule from the late release, the next step one period
    /// later; skip keeps step 0's grid and drops the slots the stall missed; burst releases
    /// every missed period as soon as it can (the behaviour before --late, for comparison).
    /// Each correction is a run event (re-anchored, skipped-periods); the report counts the
    /// late steps and the worst lateness.
    #[arg(long, value_name = "anchor|skip|burst")]
    pub late: Option<LatePolicy>,
    /// How the orchestrator waits for frames: event, spin or hybrid.
    #[arg(long, default_value = "event")]
    pub wait: WaitStrategy,
    /// Which agents the built-in launch file starts: trained (TD3 and blocker weights and a
    /// calibrated synthetic EEG subject, made on first use and cached) or stand-in (scripted
    /// human, oracle in the TD3 role, exact wall blocker). Default: trained for `run` and
    /// `session`, stand-in for `chaos` (each prints the agents it starts). Ignored with
    /// --launch.
    #[arg(long, value_enum)]
    pub agents: Option<Agents>,
    /// The human of the built-in trained launch file: replay (the calibration's out-of-fold
    /// outputs) or online (a fifth process, the EEG source, streams the calibration's raw EEG
    /// and the human decodes every window in the loop: config/launch-online.toml). Ignored
    /// with --launch.
    #[arg(long, value_enum, default_value_t = HumanArg::Replay)]
    pub human: HumanArg,
    /// Calibration artifact for the human role (the launch file's `{calibration}`), e.g. a real
    /// subject written by `copilot calibrate --dataset eegmmidb --path DIR --out OUT`; default:
    /// a calibrated synthetic subject (with an EEG source, --human online or a --launch file
    /// with an `eeg` role: the --eeg subject, S001 of the tree by default), made on first use.
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// --human online (or a --launch file with an `eeg` role) without --calibration: the
    /// EEGMMIDB subject folder (SNNN) the human is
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
    #[command(flatten)]
    pub cache: super::cache_arg::CacheArg,
    /// Launch file naming each role's command line (default: the built-in
    /// config/launch-trained.toml, or config/launch.toml with --agents stand-in).
    #[arg(long)]
    pub launch: Option<PathBuf>,
    /// Directory of the role binaries, the launch file's `{bin_dir}` (default: beside this
    /// executable).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// Run name (services live under copilot/<run>/); default r<pid>-<unix ms> (chaos:
    /// chaos-<pid>).
    #[arg(long)]
    pub run: Option<RunName>,
    /// Run file to write (default: <cache>/runs/<run>.run).
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Seconds every role may take to start and answer the first state.
    #[arg(long, default_value_t = 30)]
    pub startup_timeout_s: u64,
    /// The run's wall-clock bound in seconds: past it the run ends with an error. Default:
    /// derived from the steps, the rate and the fault policy (start-up, 5 ms or a period per
    /// step, and every restart the policy allows; docs/DESIGN.md "The run's time bound");
    /// `chaos`: its watchdog (also from its fault schedule).
    #[arg(long)]
    pub time_bound_s: Option<u64>,
    /// A role that runs elsewhere (repeatable): not started from the launch file; the run
    /// waits for it to join, e.g. through `copilot bridge --side orchestrator --role ROLE` for a
    /// role on another host (docs/DESIGN.md "Deployment").
    #[arg(long, value_parser = remote_role)]
    pub remote: Vec<Role>,
    /// Lockstep: milliseconds an agent may take before its frame counts as missing (default:
    /// the `input_timeout_ms` of --faults; without --faults 2000 for `run`, the 20 of
    /// config/faults/chaos.toml for `chaos`).
    #[arg(long)]
    pub lockstep_timeout_ms: Option<u64>,
    /// Fault-tolerance settings: restart policy per role, blocker fallback, health checks
    /// (config/faults/*.toml). Default: config/faults/default.toml (restart-and-wait); for
    /// `chaos` config/faults/chaos.toml.
    #[arg(long)]
    pub faults: Option<PathBuf>,
    /// Serve the control channel, so that `copilot swap ROLE --run RUN -- CMD` can replace a
    /// role's process during the run.
    #[arg(long)]
    pub control: bool,
    /// Run CMD as the human role instead of the launch file's command, keeping every other
    /// role and default of the mode (--human online: the EEG source and S001's calibration),
    /// e.g. `--human-cmd "python my_human.py --run {run}"`. Split at whitespace; the launch
    /// file's placeholders ({run}, {seed}, {calibration}, ...) are expanded.
    #[arg(long, value_name = "CMD")]
    pub human_cmd: Option<String>,
    /// Run CMD as the TD3 role (as --human-cmd).
    #[arg(long, value_name = "CMD")]
    pub td3_cmd: Option<String>,
    /// Run CMD as the blocker role (as --human-cmd).
    #[arg(long, value_name = "CMD")]
    pub blocker_cmd: Option<String>,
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

/// `--remote ROLE`: a role the orchestrator can wait for (not the orchestrator itself).
fn remote_role(s: &str) -> Result<Role, String> {
    match s.parse::<Role>() {
        Ok(r) if Role::AGENTS.contains(&r) || r == Role::Env => Ok(r),
        _ => Err(format!("'{s}': choose env, human, td3 or blocker")),
    }
}

/// What a command adds to the shared options: its defaults, the roles it replaces.
pub struct Command<'a> {
    pub defaults: CommandDefaults,
    /// `--cmd ROLE=CMD` (Some) and `ROLE=-` (None).
    pub overrides: Vec<(Role, Option<Vec<String>>)>,
    /// Training progress bars of a default artifact made now.
    pub progress: bool,
    pub say: &'a mut dyn FnMut(String),
}

/// The runtime's request: the options as they are.
pub fn request(o: &RunOptions, run: RunName, c: &Command<'_>) -> SessionRequest {
    let mut r = SessionRequest::new(run, o.scheme, o.env, o.steps, c.defaults);
    r.subject = o.subject.unwrap_or(1);
    r.seed = o.seed;
    r.rate_hz = o.rate;
    r.deadline_us = o.deadline_us;
    r.late = o.late.unwrap_or_default();
    r.wait = o.wait;
    r.agents = o.agents.map(|a| match a {
        Agents::Trained => session::Agents::Trained,
        Agents::StandIn => session::Agents::StandIn,
    });
    r.human = match o.human {
        HumanArg::Replay => session::Human::Replay,
        HumanArg::Online => session::Human::Online,
    };
    r.eeg = o.eeg.clone();
    r.cache = o.cache.dir.clone();
    r.launch = o.launch.clone();
    r.bin_dir = o.bin_dir.clone();
    r.record = o.record.clone();
    r.startup_timeout_s = o.startup_timeout_s;
    r.time_bound_s = o.time_bound_s;
    r.remote = o.remote.clone();
    r.overrides = c.overrides.clone();
    r.lockstep_timeout_ms = o.lockstep_timeout_ms;
    r.faults = o.faults.clone();
    r.control = o.control;
    r
}

/// The run the options ask for, ready to start: the options checked together, the plan, its
/// artifacts, its role commands. The one way every command builds a run.
pub fn prepare(o: &RunOptions, run: RunName, c: &mut Command<'_>) -> Result<PreparedSession> {
    if let (Some(n), Some(cal)) = (o.subject, &o.calibration) {
        bail!(
            "--subject {n} with --calibration {}: the calibration file is the subject (the run records its subject); drop --subject",
            cal.display()
        );
    }
    if let (Some(late), None) = (o.late, o.rate) {
        bail!(
            "--late {}: only a paced run has a schedule to keep after a stall; add --rate HZ (or drop --late)",
            late.name()
        );
    }
    let mut req = request(o, run, c);
    req.overrides = role_overrides(o, &c.overrides)?;
    let plan = session::plan(&req)?;
    let artifacts = artifacts(o, &plan, &req.overrides, c)?;
    Ok(session::prepare(req, plan, artifacts)?)
}

/// The command's own replacements (chaos's `--cmd ROLE=CMD`), then `--human-cmd`, `--td3-cmd`
/// and `--blocker-cmd`: at most one per role.
fn role_overrides(
    o: &RunOptions,
    given: &[(Role, Option<Vec<String>>)],
) -> Result<Vec<(Role, Option<Vec<String>>)>> {
    let mut out = given.to_vec();
    let flags = [
        (Role::Human, "--human-cmd", &o.human_cmd),
        (Role::Td3, "--td3-cmd", &o.td3_cmd),
        (Role::Blocker, "--blocker-cmd", &o.blocker_cmd),
    ];
    for (role, flag, cmd) in flags {
        let Some(cmd) = cmd else { continue };
        let argv: Vec<String> = cmd.split_whitespace().map(String::from).collect();
        if argv.is_empty() {
            bail!(
                "{flag} '{cmd}': the command is empty: give a program and its arguments, e.g. {flag} \"python my_agent.py --run {{run}}\""
            );
        }
        let name = role.name();
        if out.iter().any(|(r, _)| *r == role) {
            bail!("{flag} and --cmd {name}=...: two commands for the {name} role; give one");
        }
        if o.remote.contains(&role) {
            bail!("{flag} with --remote {name}: the {name} role cannot run here and join from elsewhere; drop one");
        }
        out.push((role, Some(argv)));
    }
    Ok(out)
}

/// The artifact files the launch file's placeholders name: the ones given on the command line
/// (checked to load), the defaults (made on first use) for the rest, and nothing the launch file
/// does not use. A file given for a placeholder the launch file lacks is an error: no role
/// would read it. Here and not in the runtime: the defaults are trained and calibrated by the
/// study, and the files are checked by the model crates.
fn artifacts(
    o: &RunOptions,
    plan: &SessionPlan,
    overrides: &[(Role, Option<Vec<String>>)],
    c: &mut Command<'_>,
) -> Result<Artifacts> {
    let given = [
        ("calibration", &o.calibration),
        ("td3_weights", &o.td3_weights),
        ("blocker_weights", &o.blocker_weights),
    ];
    let mut out = Vec::new();
    for (name, file) in given {
        let placeholder = format!("{{{name}}}");
        let flag = format!("--{}", name.replace('_', "-"));
        // A role whose command is replaced reads what its new command names, not what the
        // launch file's line did (a swapped-in TD3 needs no trained TD3 weights).
        let replaced: Vec<&str> = overrides
            .iter()
            .filter(|(_, argv)| argv.is_some())
            .map(|(r, _)| r.name())
            .collect();
        let by_launch = plan
            .roles()
            .filter(|r| !replaced.contains(r))
            .any(|r| plan.role_uses(r, name));
        let in_overrides = overrides
            .iter()
            .filter_map(|(_, argv)| argv.as_ref())
            .any(|argv| argv.iter().any(|a| a.contains(&placeholder)));
        match (file, by_launch || in_overrides) {
            (Some(p), false) => bail!(
                "{flag} {}: the launch file has no {placeholder} placeholder, so no role would read the file (the built-in --agents trained launch file has it; in your own launch file name {placeholder} in the role's command)",
                p.display()
            ),
            (Some(p), true) => {
                check_artifact(name, p)
                    .map_err(|e| anyhow::anyhow!("{flag} {}: {e}", p.display()))?;
                out.push((name, p.clone()));
            }
            (None, true) => out.push((name, default_artifact(o, name, plan, c)?)),
            (None, false) => {}
        }
    }
    Ok(out)
}

/// Whether a given artifact file loads as what its placeholder names.
fn check_artifact(name: &str, p: &Path) -> Result<(), String> {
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
/// The calibration of a run with an EEG source (--human online, or a --launch file with an
/// `eeg` role) is the online one: the source must stream a recording, and the synthetic
/// subject the replayed human defaults to would be a silent change of subject.
fn default_artifact(
    o: &RunOptions,
    name: &str,
    plan: &SessionPlan,
    c: &mut Command<'_>,
) -> Result<PathBuf> {
    let say = &mut *c.say;
    let cache = plan.cache.as_path();
    let online = (o.human == HumanArg::Online && o.launch.is_none()) || plan.has_role("eeg");
    Ok(match name {
        "calibration" if online => online_calibration(o, cache, say)?,
        "calibration" => {
            copilot_study::defaults::prepare_calibration(cache, o.subject.unwrap_or(1), say)?
        }
        "td3_weights" => copilot_study::defaults::prepare_td3(cache, o.env, c.progress, say)?,
        _ => copilot_study::defaults::prepare_blocker(cache, o.env, say)?,
    })
}

/// The default calibration of the online human: the --eeg subject folder, else the tree's
/// EEGMMIDB S001.
fn online_calibration(
    o: &RunOptions,
    cache: &Path,
    say: &mut dyn FnMut(String),
) -> Result<PathBuf> {
    let dir = match &o.eeg {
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

/// What runs, from the real command lines (not from what the defaults would have been).
pub fn print_roles(p: &PreparedSession, title: &str) {
    outln!("{title}");
    for (r, argv) in p.commands() {
        outln!("  {:<8} {}", r.name(), argv.join(" "));
    }
    for r in p.remote() {
        outln!("  {:<8} (remote: waits for it to join)", r.name());
    }
    for (name, path) in p.artifacts() {
        outln!("  artifact {name}: {}", path.display());
    }
}

#[cfg(test)]
mod tests {
    use crate::cmd::{chaos, run};
    use clap::Parser;
    use copilot_runfile::recorder::RunMode;
    use copilot_runtime::session::RunPlan;

    #[derive(Parser)]
    struct Run {
        #[command(flatten)]
        a: run::RunArgs,
    }

    #[derive(Parser)]
    struct Chaos {
        #[command(flatten)]
        a: chaos::ChaosArgs,
    }

    /// A folder with an (empty) `copilot`: the built-in launch files' program exists.
    fn bins() -> tempfile::TempDir {
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join("copilot"), b"").unwrap();
        d
    }

    fn tree_file(rel: &str) -> String {
        format!("{}/../../{rel}", env!("CARGO_MANIFEST_DIR"))
    }

    fn run_plan(args: &[String]) -> RunPlan {
        let a = Run::try_parse_from(std::iter::once("x".to_string()).chain(args.iter().cloned()))
            .unwrap()
            .a;
        let name = run::run_name(&a.opts).unwrap();
        run::prepare(&a, name).unwrap().plan().clone()
    }

    fn chaos_plan(args: &[String]) -> (RunPlan, copilot_runtime::supervised::RunSpec) {
        let a = Chaos::try_parse_from(std::iter::once("x".to_string()).chain(args.iter().cloned()))
            .unwrap()
            .a;
        let p = chaos::prepare(&a).unwrap();
        let spec = chaos::build_spec(&a, p.plan()).unwrap();
        (p.plan().clone(), spec)
    }

    #[test]
    fn run_and_chaos_build_the_same_plan_from_the_same_options() {
        let b = bins();
        let dir = tempfile::tempdir().unwrap();
        let flags: Vec<String> = [
            "--agents",
            "stand-in",
            "--scheme",
            "co-nb",
            "--env",
            "visible",
            "--rate",
            "200",
            "--seed",
            "3",
            "--steps",
            "40",
            "--subject",
            "2",
            "--wait",
            "hybrid",
            "--startup-timeout-s",
            "5",
            "--run",
            "same-plan",
            "--remote",
            "human",
        ]
        .map(String::from)
        .into_iter()
        .chain([
            "--faults".into(),
            tree_file("config/faults/default.toml"),
            "--bin-dir".into(),
            b.path().display().to_string(),
            "--record".into(),
            dir.path().join("x.run").display().to_string(),
        ])
        .collect();
        let from_run = run_plan(&flags);
        let (from_chaos, chaos_spec) = chaos_plan(&flags);
        assert_eq!(from_run, from_chaos);
        // The finding: `--rate 200` is a 2.5 ms deadline (half the 5 ms period), in
        // the plan, the spec chaos runs and the header both record.
        assert_eq!(
            from_run.mode,
            RunMode::Paced {
                rate_hz: 200.0,
                deadlines_ns: [2_500_000; 3]
            }
        );
        assert_eq!(chaos_spec.timing.paced, from_run.spec().timing.paced);
        assert_eq!(chaos_spec.commands, from_run.spec().commands);
        assert_eq!(chaos_spec.faults, from_run.spec().faults);
        assert_eq!(chaos_spec.timing.env_timeout_ms, from_run.env_timeout_ms);
        assert_eq!(
            from_run.header().unwrap().mode,
            from_chaos.header().unwrap().mode
        );
        assert_eq!(
            from_run.header().unwrap().commands,
            from_chaos.header().unwrap().commands
        );
        // A deadline given is the same deadline in both.
        let mut with_deadline = flags.clone();
        with_deadline.extend(["--deadline-us".into(), "1000".into()]);
        let p = run_plan(&with_deadline);
        assert_eq!(p, chaos_plan(&with_deadline).0);
        assert_eq!(p.paced.and_then(|p| p.deadline_ns), Some(1_000_000));
        // The late policy: re-anchor unless asked; the one asked for in both.
        use copilot_runtime::pacing::LatePolicy;
        assert_eq!(from_run.paced.map(|p| p.late), Some(LatePolicy::Anchor));
        for (word, policy) in [("skip", LatePolicy::Skip), ("burst", LatePolicy::Burst)] {
            let mut with_late = flags.clone();
            with_late.extend(["--late".into(), word.into()]);
            let p = run_plan(&with_late);
            assert_eq!(p, chaos_plan(&with_late).0);
            assert_eq!(p.spec().timing.paced.map(|p| p.late), Some(policy));
        }
    }

    #[test]
    fn late_without_a_rate_or_an_unknown_policy_is_refused() {
        let parse = |extra: &[&str]| {
            let mut argv = vec!["x", "--agents", "stand-in", "--run", "late-refused"];
            argv.extend(extra);
            Run::try_parse_from(argv).map(|r| r.a)
        };
        let a = parse(&["--late", "skip"]).unwrap();
        let e = run::prepare(&a, run::run_name(&a.opts).unwrap())
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(
            e.starts_with("--late skip: only a paced run has a schedule")
                && e.contains("--rate HZ"),
            "{e}"
        );
        let e = parse(&["--rate", "100", "--late", "replay"])
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(
            e.contains("'replay' is not a late policy: choose anchor, skip or burst"),
            "{e}"
        );
    }

    /// `--human-cmd` (and `--td3-cmd`, `--blocker-cmd`) swaps only that role's program, its
    /// placeholders expanded, in `run` and `chaos` alike; the other roles stay the mode's.
    #[test]
    fn a_role_command_option_swaps_only_that_roles_program() {
        use copilot_protocol::frames::Role;
        let b = bins();
        let dir = tempfile::tempdir().unwrap();
        let base: Vec<String> = vec![
            "--agents".into(),
            "stand-in".into(),
            "--run".into(),
            "cmd-swap".into(),
            "--steps".into(),
            "7".into(),
            "--bin-dir".into(),
            b.path().display().to_string(),
            "--record".into(),
            dir.path().join("x.run").display().to_string(),
        ];
        let plain = run_plan(&base);
        let mut swapped = base.clone();
        swapped.extend([
            "--human-cmd".into(),
            "python3 my_human.py --run {run} --steps {steps}".into(),
            "--blocker-cmd".into(),
            "my-blocker --seed {seed}".into(),
        ]);
        let p = run_plan(&swapped);
        let h = &p.commands[&Role::Human];
        assert_eq!(h.program, std::path::PathBuf::from("python3"));
        // {run} and {seed} are filled per start (each attempt has its own name), the others now.
        assert_eq!(h.args, ["my_human.py", "--run", "{run}", "--steps", "7"]);
        assert_eq!(
            p.commands[&Role::Blocker].program,
            std::path::PathBuf::from("my-blocker")
        );
        for r in [Role::Env, Role::Td3] {
            assert_eq!(p.commands[&r], plain.commands[&r], "{r}");
        }
        assert_eq!(chaos_plan(&swapped).0.commands, p.commands);

        let parse = |extra: &[&str]| {
            let mut v = base.clone();
            v.extend(extra.iter().map(|s| s.to_string()));
            let a = Run::try_parse_from(std::iter::once("x".to_string()).chain(v))
                .unwrap()
                .a;
            run::prepare(&a, run::run_name(&a.opts).unwrap())
                .err()
                .map(|e| e.to_string())
                .unwrap_or_default()
        };
        assert!(parse(&["--td3-cmd", "  "]).contains("the command is empty"));
        assert!(parse(&["--human-cmd", "x", "--remote", "human"])
            .contains("cannot run here and join from elsewhere"));
        let mut c = swapped.clone();
        c.extend(["--cmd".into(), "human=./other".into()]);
        let a = Chaos::try_parse_from(std::iter::once("x".to_string()).chain(c))
            .unwrap()
            .a;
        let e = chaos::prepare(&a).err().unwrap().to_string();
        assert!(e.contains("two commands for the human role"), "{e}");
    }

    /// A --launch file with an EEG source gets the online calibration (S001 of the tree) by
    /// default, not the replayed human's synthetic subject (a silent change of subject before).
    #[test]
    fn a_launch_file_with_an_eeg_source_defaults_to_the_online_calibration() {
        let b = bins();
        let dir = tempfile::tempdir().unwrap();
        let launch = dir.path().join("online.toml");
        let text = std::fs::read_to_string(tree_file("config/launch-online.toml")).unwrap();
        std::fs::write(&launch, text).unwrap();
        let argv_rest: Vec<String> = vec![
            "--run".into(),
            "eeg-default".into(),
            "--bin-dir".into(),
            b.path().display().to_string(),
            "--cache".into(),
            dir.path().join("cache").display().to_string(),
            "--td3-cmd".into(),
            "td3-stand-in".into(),
            "--blocker-cmd".into(),
            "blocker-stand-in".into(),
            "--record".into(),
            dir.path().join("x.run").display().to_string(),
        ];
        let mut argv = vec!["--launch".to_string(), launch.display().to_string()];
        argv.extend(argv_rest.iter().cloned());
        let a = Run::try_parse_from(std::iter::once("x".to_string()).chain(argv))
            .unwrap()
            .a;
        let p = run::prepare(&a, run::run_name(&a.opts).unwrap()).unwrap();
        let cal = p
            .artifacts()
            .iter()
            .find(|(n, _)| *n == "calibration")
            .map(|(_, f)| f.display().to_string())
            .expect("a calibration");
        assert!(cal.contains("eegmmidb"), "{cal}");
        // The swapped-in TD3 and blocker read no trained weights: none is made for them.
        let names: Vec<_> = p.artifacts().iter().map(|(n, _)| *n).collect();
        assert_eq!(names, ["calibration"]);
        // chaos resolves the same placeholders from the same options (its roles would
        // otherwise get a literal {calibration} and restart forever).
        let mut c = vec!["--launch".to_string(), launch.display().to_string()];
        c.extend(argv_rest.iter().cloned());
        let a = Chaos::try_parse_from(std::iter::once("x".to_string()).chain(c))
            .unwrap()
            .a;
        let cp = chaos::prepare(&a).unwrap();
        assert_eq!(cp.artifacts(), p.artifacts());
        let eeg = &cp.plan().commands[&copilot_protocol::frames::Role::Eeg];
        assert!(eeg.args.contains(&cal), "{:?}", eeg.args);
    }

    #[test]
    fn chaos_differs_from_run_only_by_its_documented_defaults() {
        let b = bins();
        let dir = tempfile::tempdir().unwrap();
        let common: Vec<String> = vec![
            "--run".into(),
            "defaults".into(),
            "--bin-dir".into(),
            b.path().display().to_string(),
            "--record".into(),
            dir.path().join("x.run").display().to_string(),
        ];
        let (chaos_default, _) = chaos_plan(&common);
        // Chaos without --agents and --faults is run with the stand-ins and chaos.toml.
        let mut explicit = common.clone();
        explicit.extend([
            "--agents".into(),
            "stand-in".into(),
            "--faults".into(),
            tree_file("config/faults/chaos.toml"),
        ]);
        assert_eq!(run_plan(&explicit), chaos_default);
        assert_eq!(chaos_default.faults.input_timeout_ms, 20);
        assert!(chaos_default.commands[&copilot_protocol::frames::Role::Td3]
            .args
            .contains(&"oracle".to_string()));
    }

    #[test]
    fn the_runs_of_reproduce_ipc_are_plans_of_copilot_run() {
        let b = bins();
        let dir = tempfile::tempdir().unwrap();
        let launch = dir.path().join("launch.toml");
        std::fs::write(&launch, copilot_runtime::launcher::DEFAULT_LAUNCH).unwrap();
        let record = dir.path().join("s-kaya-3.run");
        let run = copilot_protocol::services::RunName::new("s-kaya-3").unwrap();
        let words = copilot_study::ipc::run_args(
            &launch,
            copilot_core::Scheme::CoPpb,
            copilot_env::EnvVariant::Visible,
            120,
            987,
            &run,
            &record,
        );
        let mut argv: Vec<std::ffi::OsString> = vec!["copilot".into()];
        argv.extend(words);
        argv.extend(["--bin-dir".into(), b.path().as_os_str().to_owned()]);
        let crate::Command::Run(a) = crate::parse_args(argv).unwrap().command else {
            panic!("not a run")
        };
        let p = run::prepare(&a, run.clone()).unwrap().plan().clone();
        assert_eq!(
            (p.scheme, p.env, p.steps, p.seed, &p.run, &p.record, p.mode),
            (
                copilot_core::Scheme::CoPpb,
                copilot_env::EnvVariant::Visible,
                120,
                987,
                &run,
                &record,
                RunMode::Lockstep
            )
        );
        // The same words to `copilot run` by hand give the same plan.
        let by_hand: Vec<String> = [
            "--launch",
            launch.to_str().unwrap(),
            "--scheme",
            "co-ppb",
            "--env",
            "visible",
            "--steps",
            "120",
            "--seed",
            "987",
            "--run",
            "s-kaya-3",
            "--record",
            record.to_str().unwrap(),
            "--bin-dir",
            b.path().to_str().unwrap(),
        ]
        .map(String::from)
        .to_vec();
        assert_eq!(run_plan(&by_hand), p);
    }
}
