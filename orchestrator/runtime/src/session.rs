//! The one run plan of every command that starts a multi-process run (`copilot run`, `copilot
//! chaos`, `copilot session`, and `copilot reproduce --ipc`, which starts `copilot run`): the
//! launch file and the role commands, the clock and deadlines, the fault settings, the tree, the
//! timeouts and the run file's header, resolved from one [`SessionRequest`] by one function each
//! ([`plan`], [`prepare`]) into a [`RunPlan`], which gives the loop's [`RunSpec`]
//! ([`RunPlan::spec`]) and the header ([`RunPlan::header`]). The same options give the same plan,
//! whichever command was given them; what a command does not ask for comes from its
//! [`CommandDefaults`] (which agents, which fault file), and each command says which agents it
//! starts.
//!
//! It goes in three steps because the artifacts a launch file names (trained weights, a
//! calibration) are made by crates the runtime must not use (the study, the model crates):
//! [`plan`] picks the launch file, the caller resolves the artifacts its placeholders name,
//! [`prepare`] expands the role commands (which the caller may show before anything starts)
//! and [`PreparedSession::run`] records and runs them.

use crate::fault_config::{FaultConfig, FaultConfigError};
use crate::launcher::{self, LaunchError, LaunchFile};
use crate::pacing::{self, LatePolicy, Paced, PacingError};
use crate::role_command::{self, RoleCommand};
use crate::supervised::{self, RunError, RunOutput, RunSpec};
use copilot_core::decision_tree::TreeConfig;
use copilot_core::Scheme;
use copilot_env::{EnvConfig, EnvVariant};
use copilot_ipc::{self as ipc, WaitStrategy};
use copilot_protocol::frames::Role;
use copilot_protocol::services::RunName;
use copilot_runfile::recorder::{Recorder, RecorderError, RunHeader, RunMode};
use std::collections::BTreeMap;
use std::path::PathBuf;
use thiserror::Error;

/// The compiled-in fault settings of `copilot run` and `copilot session`.
pub const DEFAULT_FAULTS: &str = include_str!("../../../config/faults/default.toml");
/// The compiled-in fault settings of `copilot chaos` (every role restarted, short timeouts).
pub const CHAOS_FAULTS: &str = include_str!("../../../config/faults/chaos.toml");
/// Lockstep: how long an agent may take in `copilot run` without `--lockstep-timeout-ms` or
/// `--faults`.
const DEFAULT_LOCKSTEP_TIMEOUT_MS: u64 = 2000;
/// The shortest time a live environment may stay silent before it counts as hung: a stopped
/// environment is continued by wall time (`copilot chaos --stop env@S+N`), and a restarted one
/// fast-forwards its steps, both well within it.
const ENV_TIMEOUT_MIN_MS: u64 = 2000;

/// Which agents the built-in launch files start.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Agents {
    /// TD3 and blocker weights and a calibrated EEG subject (config/launch-trained.toml).
    Trained,
    /// Scripted human, oracle in the TD3 role, exact wall blocker (config/launch.toml).
    StandIn,
}

impl Agents {
    pub fn name(self) -> &'static str {
        match self {
            Agents::Trained => "trained",
            Agents::StandIn => "stand-in",
        }
    }
}

/// How the trained launch file's human decodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Human {
    /// The calibration's out-of-fold outputs.
    Replay,
    /// An EEG source process streams raw EEG, decoded in the loop (config/launch-online.toml).
    Online,
}

/// What a command uses for what its options leave out: the only place where `copilot run`,
/// `copilot chaos` and `copilot session` may differ. Given the same options (`--agents`,
/// `--faults`, ...) they build the same plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CommandDefaults {
    /// The agents without `--agents` (and without `--launch`).
    pub agents: Agents,
    /// The fault file without `--faults`.
    pub faults: &'static str,
    /// Lockstep: an agent's timeout without `--lockstep-timeout-ms` or `--faults` (`None`: the
    /// default fault file's `input_timeout_ms`).
    pub lockstep_timeout_ms: Option<u64>,
}

/// `copilot run` and `copilot session`: the trained agents, restart-and-wait, 2 s per agent
/// in lockstep (a debug build's networks may be slow).
pub const RUN_DEFAULTS: CommandDefaults = CommandDefaults {
    agents: Agents::Trained,
    faults: DEFAULT_FAULTS,
    lockstep_timeout_ms: Some(DEFAULT_LOCKSTEP_TIMEOUT_MS),
};

/// `copilot chaos`: the stand-in agents (the role binaries' built-in models, no artifact to
/// make first) and config/faults/chaos.toml, whose 20 ms timeout detects a stopped agent at
/// once.
pub const CHAOS_DEFAULTS: CommandDefaults = CommandDefaults {
    agents: Agents::StandIn,
    faults: CHAOS_FAULTS,
    lockstep_timeout_ms: None,
};

/// Everything one run is asked to do: the options every run-starting command shares.
#[derive(Debug, Clone)]
pub struct SessionRequest {
    pub run: RunName,
    pub scheme: Scheme,
    pub env: EnvVariant,
    pub subject: u32,
    pub steps: u64,
    pub seed: u64,
    /// Paced at this rate (Hz); lockstep if None.
    pub rate_hz: Option<f64>,
    /// Paced: each agent's deadline (default half a period).
    pub deadline_us: Option<u64>,
    /// Paced: what the schedule does after a late release (default: re-anchor).
    pub late: LatePolicy,
    pub wait: WaitStrategy,
    /// The agents of the built-in launch files (default: the command's).
    pub agents: Option<Agents>,
    pub human: Human,
    /// The recording the online human is calibrated on (only checked here: it is an artifact).
    pub eeg: Option<PathBuf>,
    /// The artifact cache (default [`launcher::cache_dir`]); runs are recorded under it.
    pub cache: Option<PathBuf>,
    /// The launch file (default: the built-in one of `agents` and `human`).
    pub launch: Option<PathBuf>,
    /// The run file (default `<cache>/runs/<run>.run`).
    pub record: Option<PathBuf>,
    pub startup_timeout_s: u64,
    /// The run's wall-clock bound in seconds (default [`run_time_bound_ms`]).
    pub time_bound_s: Option<u64>,
    /// Roles not started here: the run waits for them to join.
    pub remote: Vec<Role>,
    /// A role's command replaced (`Some(argv)`, placeholders expanded as in a launch file) or
    /// not started (`None`: it joins as a remote role), after the launch file's.
    pub overrides: Vec<(Role, Option<Vec<String>>)>,
    /// Where `{bin_dir}` points (default [`launcher::bin_dir`]).
    pub bin_dir: Option<PathBuf>,
    pub lockstep_timeout_ms: Option<u64>,
    /// The fault settings (default: the command's).
    pub faults: Option<PathBuf>,
    /// Serve the control channel (`copilot swap`).
    pub control: bool,
    /// What the options above leave out.
    pub defaults: CommandDefaults,
}

impl SessionRequest {
    /// A request with every option at its default: lockstep, event waits, 30 s start-up.
    pub fn new(
        run: RunName,
        scheme: Scheme,
        env: EnvVariant,
        steps: u64,
        defaults: CommandDefaults,
    ) -> SessionRequest {
        SessionRequest {
            run,
            scheme,
            env,
            subject: 1,
            steps,
            seed: 1,
            rate_hz: None,
            deadline_us: None,
            late: LatePolicy::default(),
            wait: WaitStrategy::Event,
            agents: None,
            human: Human::Replay,
            eeg: None,
            cache: None,
            launch: None,
            record: None,
            startup_timeout_s: 30,
            time_bound_s: None,
            remote: Vec::new(),
            overrides: Vec::new(),
            bin_dir: None,
            lockstep_timeout_ms: None,
            faults: None,
            control: false,
            defaults,
        }
    }

    /// The agents the built-in launch files start: `--agents`, else the command's.
    pub fn agents(&self) -> Agents {
        self.agents.unwrap_or(self.defaults.agents)
    }
}

/// The artifact files a launch file's placeholders name, by placeholder (`calibration`,
/// `td3_weights`, `blocker_weights`).
pub type Artifacts = Vec<(&'static str, PathBuf)>;

#[derive(Debug, Error)]
pub enum SessionError {
    #[error(transparent)]
    Pacing(#[from] PacingError),
    /// Options that do not go together, said in the command's words.
    #[error("{0}")]
    Options(String),
    #[error(transparent)]
    Launch(#[from] LaunchError),
    #[error(transparent)]
    Faults(#[from] FaultConfigError),
    #[error(transparent)]
    Record(#[from] RecorderError),
    #[error(transparent)]
    ArtifactHash(#[from] crate::provenance::ArtifactHashError),
    #[error("run {run} failed")]
    Run {
        run: RunName,
        #[source]
        source: RunError,
    },
}

/// The launch file chosen and the clock of the run, before any artifact is resolved.
pub struct SessionPlan {
    paced: Option<Paced>,
    /// The run file's mode (lockstep, or paced with the agents' deadlines).
    pub mode: RunMode,
    launch: LaunchFile,
    /// The launch file's text: which placeholders it uses ([`SessionPlan::uses`]).
    pub launch_text: String,
    /// The artifact cache.
    pub cache: PathBuf,
}

impl SessionPlan {
    /// Whether the launch file starts the role `name` (e.g. `eeg`, the EEG source).
    pub fn has_role(&self, name: &str) -> bool {
        self.launch.roles.contains_key(name)
    }

    /// The roles the launch file starts, by name.
    pub fn roles(&self) -> impl Iterator<Item = &str> {
        self.launch.roles.keys().map(String::as_str)
    }

    /// Whether the launch file's `role` names `{name}` in its command or environment.
    pub fn role_uses(&self, role: &str, name: &str) -> bool {
        let p = format!("{{{name}}}");
        self.launch.roles.get(role).is_some_and(|s| {
            s.command
                .iter()
                .chain(s.env.values())
                .any(|a| a.contains(&p))
        })
    }

    /// Whether the launch file names `{name}` (so a role reads that artifact).
    pub fn uses(&self, name: &str) -> bool {
        let placeholder = format!("{{{name}}}");
        // A comment naming a placeholder (the launch files list them all) does not use it.
        self.launch_text
            .lines()
            .filter(|l| !l.trim_start().starts_with('#'))
            .any(|l| l.contains(&placeholder))
    }
}

/// The clock of the run, the options checked together, and the launch file.
pub fn plan(req: &SessionRequest) -> Result<SessionPlan, SessionError> {
    let paced = req
        .rate_hz
        .map(|hz| pacing::paced_mode(hz, req.deadline_us.map(|d| d.saturating_mul(1000))))
        .transpose()?
        .map(|p| p.with_late(req.late));
    // paced_mode always sets the deadline: the default is never used.
    let mode = pacing::run_mode(paced, 0);
    check_human(req)?;
    let (launch, launch_text) = launch_file(req)?;
    Ok(SessionPlan {
        paced,
        mode,
        launch,
        launch_text,
        cache: launcher::cache_dir(req.cache.as_deref()),
    })
}

/// `--eeg` and `--human online` only mean something to the built-in online launch file.
fn check_human(req: &SessionRequest) -> Result<(), SessionError> {
    let builtin_online = req.human == Human::Online && req.launch.is_none();
    if let (Some(d), false) = (&req.eeg, builtin_online) {
        return Err(SessionError::Options(format!(
            "--eeg {}: only the built-in online human reads a recording; add --human online (and drop --launch)",
            d.display()
        )));
    }
    if builtin_online && req.agents() == Agents::StandIn {
        return Err(SessionError::Options(
            "--human online runs with the trained agents: add --agents trained (or drop --agents stand-in)".into(),
        ));
    }
    Ok(())
}

/// The launch file given, else the built-in one of the agents and the human, with its text.
fn launch_file(req: &SessionRequest) -> Result<(LaunchFile, String), SessionError> {
    Ok(match (&req.launch, req.agents()) {
        (Some(p), _) => (
            LaunchFile::load(p)?,
            std::fs::read_to_string(p).unwrap_or_default(),
        ),
        (None, Agents::Trained) if req.human == Human::Online => (
            LaunchFile::online_file()?,
            launcher::ONLINE_LAUNCH.to_string(),
        ),
        (None, Agents::Trained) => (
            LaunchFile::trained_file()?,
            launcher::TRAINED_LAUNCH.to_string(),
        ),
        (None, Agents::StandIn) => (
            LaunchFile::default_file()?,
            launcher::DEFAULT_LAUNCH.to_string(),
        ),
    })
}

/// Everything a run is, resolved: what two commands given the same options agree on.
#[derive(Debug, Clone, PartialEq)]
pub struct RunPlan {
    pub run: RunName,
    pub scheme: Scheme,
    pub env: EnvVariant,
    pub subject: u32,
    pub steps: u64,
    pub seed: u64,
    /// The loop's clock: the rate and the agents' deadline (lockstep if None).
    pub paced: Option<Paced>,
    /// The run file's mode, from `paced`.
    pub mode: RunMode,
    pub wait: WaitStrategy,
    pub tree: TreeConfig,
    /// The fault settings, with the agents' timeout resolved.
    pub faults: FaultConfig,
    pub startup_timeout_ms: u64,
    /// How long a live environment may stay silent.
    pub env_timeout_ms: u64,
    /// The run fails with a clear error when it lasts longer ([`run_time_bound_ms`]).
    pub time_bound_ms: u64,
    /// Each started role's command; `{run}` and `{seed}` are filled in at every (re)start.
    pub commands: BTreeMap<Role, RoleCommand>,
    /// Roles that join from elsewhere.
    pub remote: Vec<Role>,
    /// The placeholders of the launch file (a swapped-in command gets the same).
    pub vars: BTreeMap<&'static str, String>,
    pub artifacts: Artifacts,
    /// The run file.
    pub record: PathBuf,
    pub control: bool,
}

impl RunPlan {
    /// The loop's spec: one role that does not come up fails step 0 (`strict_start`).
    pub fn spec(&self) -> RunSpec {
        let mut spec = RunSpec::new(self.run.clone(), self.scheme, self.steps);
        spec.tree = self.tree;
        spec.seed = self.seed;
        spec.timing.paced = self.paced;
        spec.timing.wait = self.wait;
        spec.timing.startup_timeout_ms = self.startup_timeout_ms;
        spec.timing.env_timeout_ms = self.env_timeout_ms;
        spec.timing.max_wall_ms = Some(self.time_bound_ms);
        spec.strict_start = true;
        spec.quiet = false;
        spec.control = self.control;
        spec.faults = self.faults.clone();
        spec.commands = self.commands.clone();
        spec.vars = self.vars.clone();
        spec
    }

    /// Each started role's command line as its first process gets it (`{run}`, `{seed}`
    /// filled in), in start order.
    pub fn started(&self) -> Vec<(Role, Vec<String>)> {
        self.commands
            .iter()
            .map(|(r, c)| (*r, c.argv_for(&self.run, self.seed)))
            .collect()
    }

    /// The run file's header: what was asked and the command lines as started.
    /// The run file's header; the artifacts are hashed for its provenance, so one that cannot be
    /// read is an error here, before anything starts.
    pub fn header(&self) -> Result<RunHeader, SessionError> {
        let provenance = crate::provenance::provenance(&self.artifacts)?;
        Ok(RunHeader {
            run: self.run.to_string(),
            scheme: self.scheme,
            env: EnvConfig::new(self.env),
            steps: self.steps,
            seed: self.seed,
            subject: self.subject,
            tree: self.tree,
            mode: self.mode,
            wait: self.wait.name().to_string(),
            commands: self
                .started()
                .into_iter()
                .map(|(r, argv)| (r.name().to_string(), argv))
                .collect(),
            started_unix_ms: unix_ms(),
            provenance,
            clock: crate::provenance::clock_anchor(),
        })
    }
}

/// A run whose role commands are expanded and checked, not yet started.
pub struct PreparedSession {
    plan: RunPlan,
}

/// Expand the launch file's commands with the run's placeholders and the `artifacts`, apply
/// the overrides, drop the remote roles, and check that every program named by a path exists;
/// resolve the fault settings and the timeouts.
pub fn prepare(
    req: SessionRequest,
    plan: SessionPlan,
    artifacts: Artifacts,
) -> Result<PreparedSession, SessionError> {
    let bin_dir = req.bin_dir.clone().unwrap_or_else(launcher::bin_dir);
    let mut vars = launcher::run_vars(
        &bin_dir,
        &plan.cache,
        req.env.name(),
        req.subject,
        req.steps,
        req.rate_hz,
    );
    for (name, path) in &artifacts {
        vars.insert(name, path.display().to_string());
    }
    let mut commands = role_command::from_launch(&plan.launch, &vars)?;
    let mut remote = req.remote.clone();
    for (role, argv) in &req.overrides {
        match argv {
            None => {
                commands.remove(role);
                remote.push(*role);
            }
            Some(argv) => {
                let c = RoleCommand::from_argv(argv)
                    .ok_or(LaunchError::EmptyCommand { role: *role })?;
                commands.insert(*role, c.expanded(&vars));
            }
        }
    }
    for r in &remote {
        commands.remove(r);
    }
    remote.sort();
    remote.dedup();
    role_command::ensure_role_binaries(&commands, &bin_dir)?;
    if let Some((r, c)) = commands
        .iter()
        .find(|(_, c)| c.program.components().count() > 1 && !c.program.exists())
    {
        return Err(SessionError::Options(format!(
            "the {r} command {} does not exist: build the binaries (cargo build --bins), or name another program",
            c.program.display()
        )));
    }
    let faults = match &req.faults {
        Some(p) => FaultConfig::load(p)?,
        None => FaultConfig::parse(req.defaults.faults)?,
    };
    let (input_timeout_ms, env_timeout_ms) = timeouts(&req, plan.paced, &faults);
    let tree = TreeConfig {
        blocker_missing: faults.blocker_missing,
        ..TreeConfig::default()
    };
    let startup_timeout_ms = req.startup_timeout_s.saturating_mul(1000);
    let time_bound_ms = match req.time_bound_s {
        Some(0) => {
            return Err(SessionError::Options(
                "--time-bound-s 0: a run needs time; give the bound in seconds (default: derived from the steps, rate and fault policy, docs/DESIGN.md \"The run's time bound\")".into(),
            ))
        }
        Some(s) => s.saturating_mul(1000),
        None => run_time_bound_ms(&Bound {
            steps: req.steps,
            period_ns: crate::pacing::period_ns(plan.paced.map(|p| p.rate_hz)),
            startup_ms: startup_timeout_ms,
            env_timeout_ms,
            faults: &faults,
            roles: commands.keys().copied().collect(),
        }),
    };
    let record = req
        .record
        .clone()
        .unwrap_or_else(|| plan.cache.join("runs").join(format!("{}.run", req.run)));
    Ok(PreparedSession {
        plan: RunPlan {
            run: req.run,
            scheme: req.scheme,
            env: req.env,
            subject: req.subject,
            steps: req.steps,
            seed: req.seed,
            paced: plan.paced,
            mode: plan.mode,
            wait: req.wait,
            tree,
            faults: FaultConfig {
                input_timeout_ms,
                ..faults
            },
            startup_timeout_ms,
            env_timeout_ms,
            time_bound_ms,
            commands,
            remote,
            vars,
            artifacts,
            record,
            control: req.control,
        },
    })
}

/// What a run's time bound is derived from.
pub struct Bound<'a> {
    pub steps: u64,
    /// Paced: the period; lockstep: `None`.
    pub period_ns: Option<u64>,
    pub startup_ms: u64,
    pub env_timeout_ms: u64,
    pub faults: &'a FaultConfig,
    /// The roles this orchestrator starts (and restarts).
    pub roles: Vec<Role>,
}

/// A lockstep step's share of the bound: far more than a step takes on a loaded machine
/// (tens of microseconds), so that only a run that stopped moving reaches it.
const BOUND_STEP_NS: u64 = 5_000_000;

/// The wall time within which a run must end (`--time-bound-s` overrides it): the start-up,
/// every step at the larger of its period and 5 ms, and for every role this orchestrator
/// starts, as many restarts as its policy allows in one window (`max_restarts`), each costing
/// the start-up time (a restarted role gets it to answer), the environment's timeout (a hang
/// is detected by it) and the longest backoff. Past it the run ends with
/// [`crate::supervised::RunError::Bound`]. The silence rule bounds each step's wait on its own
/// (`supervised::silence`); this bound is the whole run's, so that no schedule of faults, or
/// a role that fails in a way no rule foresaw, can keep a run going for ever.
pub fn run_time_bound_ms(b: &Bound<'_>) -> u64 {
    let step_ns = b.period_ns.unwrap_or(0).max(BOUND_STEP_NS);
    let steps_ms =
        u64::try_from(u128::from(b.steps) * u128::from(step_ns) / 1_000_000).unwrap_or(u64::MAX);
    let restarts_ms = b.roles.iter().fold(0u64, |acc, r| {
        let c = b.faults.role(*r);
        let each = b
            .startup_ms
            .saturating_add(b.env_timeout_ms)
            .saturating_add(c.backoff_max_ms);
        acc.saturating_add(u64::from(c.max_restarts).saturating_mul(each))
    });
    b.startup_ms
        .saturating_add(steps_ms)
        .saturating_add(restarts_ms)
}

/// The agents' lockstep timeout and the environment's: an agent may take
/// `--lockstep-timeout-ms`, else the `input_timeout_ms` of `--faults` when one is given, else
/// the command's default; a live environment may stay silent that long or four periods, and at
/// least 2 s.
fn timeouts(req: &SessionRequest, paced: Option<Paced>, faults: &FaultConfig) -> (u64, u64) {
    let lockstep_ms = match (req.lockstep_timeout_ms, &req.faults) {
        (Some(ms), _) => ms,
        (None, Some(_)) => faults.input_timeout_ms,
        (None, None) => req
            .defaults
            .lockstep_timeout_ms
            .unwrap_or(faults.input_timeout_ms),
    };
    let period_ms = paced.map_or(0, |p| (4e3 / p.rate_hz).ceil() as u64);
    let env_ms = lockstep_ms.max(period_ms).max(ENV_TIMEOUT_MIN_MS);
    (lockstep_ms, env_ms)
}

/// What a finished run gives: the loop's output and what was started.
pub struct SessionOutcome {
    pub run: RunName,
    pub mode: RunMode,
    /// Processes started from the launch file (remote roles not counted).
    pub processes: usize,
    /// Each started role's command line, in start order.
    pub commands: Vec<(Role, Vec<String>)>,
    pub artifacts: Artifacts,
    /// The run file written.
    pub run_file: PathBuf,
    pub output: RunOutput,
}

impl PreparedSession {
    /// The resolved plan.
    pub fn plan(&self) -> &RunPlan {
        &self.plan
    }

    /// The role commands, as they will be started (`{run}` and `{seed}` filled in).
    pub fn commands(&self) -> Vec<(Role, Vec<String>)> {
        self.plan.started()
    }

    /// The roles that run elsewhere.
    pub fn remote(&self) -> &[Role] {
        &self.plan.remote
    }

    pub fn artifacts(&self) -> &Artifacts {
        &self.plan.artifacts
    }

    /// Record and run the plan's own spec.
    pub fn run(self) -> Result<SessionOutcome, SessionError> {
        let spec = self.plan.spec();
        self.run_spec(spec, false)
    }

    /// Record and run `spec` (the plan's, with what a command adds: `copilot chaos`'s fault
    /// schedule and watchdog): the name claimed first, then the run file with the plan's
    /// header, then the supervised loop; afterwards the run's stale iceoryx2 resources are
    /// removed.
    pub fn run_spec(
        self,
        spec: RunSpec,
        keep_records: bool,
    ) -> Result<SessionOutcome, SessionError> {
        let plan = self.plan;
        let fail = |source| SessionError::Run {
            run: plan.run.clone(),
            source,
        };
        // The name first: a second run of the same name must not touch this run's file.
        let claim = supervised::claim(&plan.run).map_err(fail)?;
        let rec = Recorder::create(&plan.record, plan.header()?)?;
        let output = supervised::run_claimed(spec, Some(rec), keep_records, claim).map_err(fail)?;
        let cleaned = ipc::nodes::cleanup_dead(&plan.run.prefix()).unwrap_or(0);
        if cleaned > 0 {
            tracing::info!(cleaned, "removed stale iceoryx2 resources of dead nodes");
        }
        Ok(SessionOutcome {
            mode: plan.mode,
            processes: plan.commands.len(),
            commands: plan.started(),
            run_file: output.run_file.clone().unwrap_or(plan.record),
            run: plan.run,
            artifacts: plan.artifacts,
            output,
        })
    }
}

/// Milliseconds since the Unix epoch (0 on a clock before it).
pub fn unix_ms() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as u64)
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn request() -> SessionRequest {
        let mut r = SessionRequest::new(
            RunName::new("session-test").unwrap(),
            Scheme::CoFb,
            EnvVariant::Invisible,
            10,
            RUN_DEFAULTS,
        );
        r.cache = Some(PathBuf::from("/nonexistent-cache"));
        r
    }

    /// A folder with an (empty) `copilot`: the built-in launch files' program exists.
    fn bins() -> tempfile::TempDir {
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join("copilot"), b"").unwrap();
        d
    }

    fn prepared(r: SessionRequest) -> Result<RunPlan, SessionError> {
        let p = plan(&r)?;
        Ok(prepare(r, p, Vec::new())?.plan)
    }

    #[test]
    fn the_built_in_launch_file_follows_the_agents_and_the_human() {
        let p = plan(&request()).unwrap();
        assert_eq!(p.launch_text, launcher::TRAINED_LAUNCH);
        assert!(p.uses("td3_weights") && p.uses("calibration"));
        assert_eq!(p.mode, RunMode::Lockstep);
        let mut r = request();
        r.human = Human::Online;
        assert_eq!(plan(&r).unwrap().launch_text, launcher::ONLINE_LAUNCH);
        r.human = Human::Replay;
        r.agents = Some(Agents::StandIn);
        let p = plan(&r).unwrap();
        assert_eq!(p.launch_text, launcher::DEFAULT_LAUNCH);
        assert!(!p.uses("td3_weights"));
        // Chaos's default agents are the stand-ins.
        let mut r = request();
        r.defaults = CHAOS_DEFAULTS;
        assert_eq!(plan(&r).unwrap().launch_text, launcher::DEFAULT_LAUNCH);
    }

    #[test]
    fn options_that_do_not_go_together_are_refused() {
        let mut r = request();
        r.eeg = Some(PathBuf::from("S001"));
        let e = plan(&r).err().map(|e| e.to_string()).unwrap_or_default();
        assert!(
            e.starts_with("--eeg S001: only the built-in online human"),
            "{e}"
        );
        let mut r = request();
        r.human = Human::Online;
        r.agents = Some(Agents::StandIn);
        let e = plan(&r).err().map(|e| e.to_string()).unwrap_or_default();
        assert!(e.contains("drop --agents stand-in"), "{e}");
    }

    #[test]
    fn the_time_bound_grows_with_steps_period_and_the_restarts_the_policy_allows() {
        let faults = FaultConfig::parse(DEFAULT_FAULTS).unwrap();
        let b = |steps, period_ns, roles: Vec<Role>| {
            run_time_bound_ms(&Bound {
                steps,
                period_ns,
                startup_ms: 30_000,
                env_timeout_ms: 2_000,
                faults: &faults,
                roles,
            })
        };
        let c = faults.role(Role::Td3);
        let per_restart = u64::from(c.max_restarts) * (30_000 + 2_000 + c.backoff_max_ms);
        assert_eq!(b(0, None, vec![]), 30_000);
        // Lockstep: 5 ms a step; paced slower than that: the period.
        assert_eq!(b(1_000, None, vec![]), 35_000);
        assert_eq!(b(1_000, Some(1_000_000), vec![]), 35_000);
        assert_eq!(b(1_000, Some(1_000_000_000), vec![]), 1_030_000);
        assert_eq!(b(1_000, None, vec![Role::Td3]), 35_000 + per_restart);
        // No overflow, whatever the steps.
        assert_eq!(b(u64::MAX, Some(u64::MAX), vec![Role::Env]), u64::MAX);
    }

    #[test]
    fn timeouts_follow_the_options_then_the_fault_file_then_the_command() {
        let faults = FaultConfig::parse(DEFAULT_FAULTS).unwrap();
        let r = request();
        assert_eq!(
            timeouts(&r, None, &faults),
            (DEFAULT_LOCKSTEP_TIMEOUT_MS, ENV_TIMEOUT_MIN_MS)
        );
        let mut r = request();
        r.lockstep_timeout_ms = Some(50);
        assert_eq!(timeouts(&r, None, &faults), (50, ENV_TIMEOUT_MIN_MS));
        // Four periods at 1 Hz outlast the floor.
        let paced = Some(Paced::at_rate(1.0));
        assert_eq!(timeouts(&r, paced, &faults), (50, 4000));
        // A fault file given: its timeout; chaos without one: its own file's.
        let mut r = request();
        r.faults = Some(PathBuf::from("x.toml"));
        assert_eq!(timeouts(&r, None, &faults).0, faults.input_timeout_ms);
        let chaos = FaultConfig::parse(CHAOS_FAULTS).unwrap();
        let mut r = request();
        r.defaults = CHAOS_DEFAULTS;
        assert_eq!(timeouts(&r, None, &chaos).0, 20);
    }

    #[test]
    fn the_plan_gives_the_spec_and_the_header_one_clock_and_one_set_of_commands() {
        let b = bins();
        let mut r = request();
        r.agents = Some(Agents::StandIn);
        r.bin_dir = Some(b.path().to_path_buf());
        r.rate_hz = Some(200.0);
        r.seed = 7;
        let p = prepared(r.clone()).unwrap();
        assert_eq!(p.paced.and_then(|p| p.deadline_ns), Some(2_500_000));
        assert_eq!(p.paced.map(|p| p.late), Some(LatePolicy::Anchor));
        let s = p.spec();
        assert_eq!(s.timing.paced, p.paced);
        // The late policy asked for reaches the loop's clock.
        let mut skip = r.clone();
        skip.late = LatePolicy::Skip;
        let q = prepared(skip).unwrap();
        assert_eq!(
            q.spec().timing.paced.map(|p| p.late),
            Some(LatePolicy::Skip)
        );
        assert_eq!(s.commands, p.commands);
        assert_eq!(s.faults, p.faults);
        assert!(s.strict_start);
        let h = p.header().unwrap();
        assert_eq!(
            h.mode,
            RunMode::Paced {
                rate_hz: 200.0,
                deadlines_ns: [2_500_000; 3]
            }
        );
        // The header records the command lines as started: run and seed filled in.
        let td3 = &h.commands.iter().find(|(r, _)| r == "td3").unwrap().1;
        assert!(td3.windows(2).any(|w| w == ["--run", "session-test"]));
        assert!(td3.windows(2).any(|w| w == ["--seed", "7"]));
        // The plan keeps the placeholders: a restart or a re-run under another name fills
        // in its own.
        assert!(p.commands[&Role::Td3].args.contains(&"{run}".to_string()));
        // An override replaces a command (expanded like the launch file's); `None` makes
        // the role remote.
        r.overrides = vec![
            (
                Role::Td3,
                Some(vec!["{bin_dir}/copilot".into(), "x".into()]),
            ),
            (Role::Human, None),
        ];
        let p = prepared(r).unwrap();
        assert_eq!(p.commands[&Role::Td3].program, b.path().join("copilot"));
        assert!(!p.commands.contains_key(&Role::Human));
        assert_eq!(p.remote, vec![Role::Human]);
    }

    #[test]
    fn a_program_that_does_not_exist_is_refused_before_anything_starts() {
        let b = bins();
        let mut r = request();
        r.agents = Some(Agents::StandIn);
        r.bin_dir = Some(b.path().to_path_buf());
        r.overrides = vec![(Role::Td3, Some(vec!["/nonexistent/td3".into()]))];
        let e = prepared(r).err().map(|e| e.to_string()).unwrap_or_default();
        assert!(e.contains("/nonexistent/td3 does not exist"), "{e}");
    }
}
