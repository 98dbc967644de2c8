//! `copilot run` as a library: one multi-process run assembled from its request — the launch
//! file, the role commands, the run file's header, the [`RunSpec`] and its timeouts — and run
//! through [`supervised::run_full`].
//!
//! It goes in three steps because the artifacts a launch file names (trained weights, a
//! calibration) are made by crates the runtime must not use (the study, the model crates):
//! [`plan`] picks the launch file, the caller resolves the artifacts its placeholders name,
//! [`prepare`] expands the role commands (which the caller may show before anything starts)
//! and [`PreparedSession::run`] records and runs them.

use crate::fault_config::{FaultConfig, FaultConfigError};
use crate::launcher::{self, LaunchError, LaunchFile};
use crate::pacing::{self, Paced, PacingError};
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

/// The compiled-in fault settings of `copilot run`.
pub const DEFAULT_FAULTS: &str = include_str!("../../../config/faults/default.toml");
/// Lockstep: how long an agent may take, without `--lockstep-timeout-ms` or `--faults`.
const DEFAULT_LOCKSTEP_TIMEOUT_MS: u64 = 2000;

/// Which agents the built-in launch files start.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Agents {
    /// TD3 and blocker weights and a calibrated EEG subject (config/launch-trained.toml).
    Trained,
    /// Scripted human, oracle in the TD3 role, exact wall blocker (config/launch.toml).
    StandIn,
}

/// How the trained launch file's human decodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Human {
    /// The calibration's out-of-fold outputs.
    Replay,
    /// An EEG source process streams raw EEG, decoded in the loop (config/launch-online.toml).
    Online,
}

/// Everything one run is asked to do (the options of `copilot run`).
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
    pub wait: WaitStrategy,
    pub agents: Agents,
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
    /// Roles not started here: the run waits for them to join.
    pub remote: Vec<Role>,
    pub lockstep_timeout_ms: Option<u64>,
    /// The fault settings (default [`DEFAULT_FAULTS`]).
    pub faults: Option<PathBuf>,
    /// Serve the control channel (`copilot swap`).
    pub control: bool,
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
    /// Whether the launch file names `{name}` (so a role reads that artifact).
    pub fn uses(&self, name: &str) -> bool {
        self.launch_text.contains(&format!("{{{name}}}"))
    }
}

/// The clock of the run, the options checked together, and the launch file.
pub fn plan(req: &SessionRequest) -> Result<SessionPlan, SessionError> {
    let paced = req
        .rate_hz
        .map(|hz| pacing::paced_mode(hz, req.deadline_us.map(|d| d.saturating_mul(1000))))
        .transpose()?;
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
    if builtin_online && req.agents == Agents::StandIn {
        return Err(SessionError::Options(
            "--human online runs with the trained agents: drop --agents stand-in".into(),
        ));
    }
    Ok(())
}

/// The launch file given, else the built-in one of the agents and the human, with its text.
fn launch_file(req: &SessionRequest) -> Result<(LaunchFile, String), SessionError> {
    Ok(match (&req.launch, req.agents) {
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

/// A run whose role commands are expanded and checked, not yet started.
pub struct PreparedSession {
    req: SessionRequest,
    plan: SessionPlan,
    commands: BTreeMap<Role, RoleCommand>,
    artifacts: Artifacts,
}

/// Expand the launch file's commands with the run's placeholders and the `artifacts`, drop the
/// remote roles, and check that every role binary it names is built.
pub fn prepare(
    req: SessionRequest,
    plan: SessionPlan,
    artifacts: Artifacts,
) -> Result<PreparedSession, SessionError> {
    let mut vars = launcher::run_vars(
        &launcher::bin_dir(),
        &plan.cache,
        req.env.name(),
        req.subject,
        req.steps,
        req.rate_hz,
    );
    vars.insert("run", req.run.to_string());
    vars.insert("seed", req.seed.to_string());
    for (name, path) in &artifacts {
        vars.insert(name, path.display().to_string());
    }
    // Expanded once: what the run file records is what is started.
    let mut commands = role_command::from_launch(&plan.launch, &vars)?;
    for r in &req.remote {
        commands.remove(r);
    }
    role_command::ensure_role_binaries(&commands, &launcher::bin_dir())?;
    Ok(PreparedSession {
        req,
        plan,
        commands,
        artifacts,
    })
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
    /// The role commands, as they will be started.
    pub fn commands(&self) -> &BTreeMap<Role, RoleCommand> {
        &self.commands
    }

    /// The roles that run elsewhere.
    pub fn remote(&self) -> &[Role] {
        &self.req.remote
    }

    pub fn artifacts(&self) -> &Artifacts {
        &self.artifacts
    }

    /// Record and run: the fault settings, the run file's header, the spec and its timeouts,
    /// then the supervised loop; afterwards the run's stale iceoryx2 resources are removed.
    pub fn run(self) -> Result<SessionOutcome, SessionError> {
        let PreparedSession {
            req,
            plan,
            commands,
            artifacts,
        } = self;
        let record = req
            .record
            .clone()
            .unwrap_or_else(|| plan.cache.join("runs").join(format!("{}.run", req.run)));
        let faults = match &req.faults {
            Some(p) => FaultConfig::load(p)?,
            None => FaultConfig::parse(DEFAULT_FAULTS)?,
        };
        let tree = TreeConfig {
            blocker_missing: faults.blocker_missing,
            ..TreeConfig::default()
        };
        // The name first: a second run of the same name must not touch this run's file.
        let claim = supervised::claim(&req.run).map_err(|source| SessionError::Run {
            run: req.run.clone(),
            source,
        })?;
        let provenance = crate::provenance::provenance(&artifacts)?;
        let rec = Recorder::create(
            &record,
            header(&req, plan.mode, tree, &commands, provenance),
        )?;
        let started: Vec<(Role, Vec<String>)> =
            commands.iter().map(|(r, c)| (*r, c.argv())).collect();
        let processes = commands.len();
        let spec = spec(&req, plan.paced, tree, faults, commands);
        let output = supervised::run_claimed(spec, Some(rec), false, claim).map_err(|source| {
            SessionError::Run {
                run: req.run.clone(),
                source,
            }
        })?;
        let cleaned = ipc::nodes::cleanup_dead(&req.run.prefix()).unwrap_or(0);
        if cleaned > 0 {
            tracing::info!(cleaned, "removed stale iceoryx2 resources of dead nodes");
        }
        Ok(SessionOutcome {
            run: req.run,
            mode: plan.mode,
            processes,
            commands: started,
            artifacts,
            run_file: output.run_file.clone().unwrap_or(record),
            output,
        })
    }
}

/// The run file's header: what was asked and the command lines as started.
fn header(
    req: &SessionRequest,
    mode: RunMode,
    tree: TreeConfig,
    commands: &BTreeMap<Role, RoleCommand>,
    provenance: copilot_runfile::recorder::Provenance,
) -> RunHeader {
    RunHeader {
        run: req.run.to_string(),
        scheme: req.scheme,
        env: EnvConfig::new(req.env),
        steps: req.steps,
        seed: req.seed,
        subject: req.subject,
        tree,
        mode,
        wait: req.wait.name().to_string(),
        commands: commands
            .iter()
            .map(|(r, c)| (r.name().to_string(), c.argv()))
            .collect(),
        started_unix_ms: unix_ms(),
        provenance,
        clock: crate::provenance::clock_anchor(),
    }
}

/// The loop's spec. A lockstep agent may take `--lockstep-timeout-ms`, else the fault file's
/// `input_timeout_ms` when one is given, else 2 s; a live environment may stay silent that
/// long or four periods, whichever is longer.
fn spec(
    req: &SessionRequest,
    paced: Option<Paced>,
    tree: TreeConfig,
    faults: FaultConfig,
    commands: BTreeMap<Role, RoleCommand>,
) -> RunSpec {
    let mut spec = RunSpec::new(req.run.clone(), req.scheme, req.steps);
    spec.tree = tree;
    spec.seed = req.seed;
    spec.timing.paced = paced;
    spec.timing.wait = req.wait;
    spec.strict_start = true;
    spec.quiet = false;
    spec.control = req.control;
    spec.timing.startup_timeout_ms = req.startup_timeout_s.saturating_mul(1000);
    let lockstep_ms = match (req.lockstep_timeout_ms, &req.faults) {
        (Some(ms), _) => ms,
        (None, Some(_)) => faults.input_timeout_ms,
        (None, None) => DEFAULT_LOCKSTEP_TIMEOUT_MS,
    };
    let period_ms = paced.map_or(0, |p| (4e3 / p.rate_hz).ceil() as u64);
    spec.timing.env_timeout_ms = lockstep_ms.max(period_ms);
    spec.faults = FaultConfig {
        input_timeout_ms: lockstep_ms,
        ..faults
    };
    spec.commands = commands;
    spec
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
        SessionRequest {
            run: RunName::new("session-test").unwrap(),
            scheme: Scheme::CoFb,
            env: EnvVariant::Invisible,
            subject: 1,
            steps: 10,
            seed: 1,
            rate_hz: None,
            deadline_us: None,
            wait: WaitStrategy::Event,
            agents: Agents::Trained,
            human: Human::Replay,
            eeg: None,
            cache: Some(PathBuf::from("/nonexistent-cache")),
            launch: None,
            record: None,
            startup_timeout_s: 30,
            remote: Vec::new(),
            lockstep_timeout_ms: None,
            faults: None,
            control: false,
        }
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
        r.agents = Agents::StandIn;
        let p = plan(&r).unwrap();
        assert_eq!(p.launch_text, launcher::DEFAULT_LAUNCH);
        assert!(!p.uses("td3_weights"));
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
        r.agents = Agents::StandIn;
        let e = plan(&r).err().map(|e| e.to_string()).unwrap_or_default();
        assert!(e.contains("drop --agents stand-in"), "{e}");
    }

    #[test]
    fn timeouts_follow_the_options_then_the_fault_file() {
        let faults = FaultConfig::parse(DEFAULT_FAULTS).unwrap();
        let tree = TreeConfig::default();
        let s = spec(&request(), None, tree, faults.clone(), BTreeMap::new());
        assert_eq!(s.faults.input_timeout_ms, DEFAULT_LOCKSTEP_TIMEOUT_MS);
        assert_eq!(s.timing.env_timeout_ms, DEFAULT_LOCKSTEP_TIMEOUT_MS);
        assert_eq!(s.timing.startup_timeout_ms, 30_000);
        let mut r = request();
        r.lockstep_timeout_ms = Some(50);
        let paced = Some(Paced::at_rate(10.0));
        let s = spec(&r, paced, tree, faults, BTreeMap::new());
        assert_eq!(s.faults.input_timeout_ms, 50);
        // Four periods at 10 Hz outlast 50 ms.
        assert_eq!(s.timing.env_timeout_ms, 400);
    }
}
