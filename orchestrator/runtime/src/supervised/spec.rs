//! What a supervised run is asked to do ([`RunSpec`], [`Fault`], [`RoleCommand`]) and what it
//! reports ([`RunReport`], [`RunOutput`], [`RunError`]).

use crate::fault_config::FaultConfig;
use crate::liveness::LivenessError;
use crate::move_log::MoveLogError;
use crate::pacing::Paced;
pub use crate::role_command::{default_commands, RoleCommand, SwapRequest};
use copilot_core::decision_tree::TreeConfig;
use copilot_core::evaluator::StepRecord;
use copilot_core::metrics::Metrics;
use copilot_core::scheme::Scheme;
use copilot_ipc::{IpcError, WaitStrategy};
use copilot_protocol::frames::Role;
use copilot_protocol::services::RunName;
use copilot_runfile::latency::Latency;
use copilot_runfile::recorder::{RecorderError, RunEvent, RunSummary};
use serde::{Serialize, Serializer};
use std::collections::BTreeMap;
use std::path::PathBuf;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum RunError {
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error(transparent)]
    Liveness(#[from] LivenessError),
    #[error("starting the {role} process ({program}): {detail}")]
    Spawn {
        role: Role,
        program: String,
        detail: String,
    },
    #[error("{0}")]
    Stalled(String),
    #[error(transparent)]
    Record(#[from] RecorderError),
    #[error("start-up failed: {0}")]
    Startup(String),
    #[error(transparent)]
    MoveLog(#[from] MoveLogError),
    #[error("run name '{run}' is in use: its orchestrator is pid {pid} (node {node}); choose another --run, or wait for that run to end (`copilot top --run {run}` shows it)")]
    InUse {
        run: RunName,
        pid: i32,
        node: String,
    },
    #[error("the run did not end within its bound of {bound_ms} ms (at step {step}): look at the run's events (`copilot report RUN`), or raise the bound with --time-bound-s")]
    Bound { bound_ms: u64, step: u64 },
}

/// A fault to inject at the start of a step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum FaultKind {
    /// SIGKILL.
    Kill,
    /// SIGTERM (the process shuts down cleanly).
    Term,
    /// SIGSTOP, and SIGCONT this many steps later.
    Stop { steps: u64 },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Fault {
    pub role: Role,
    pub step: u64,
    pub kind: FaultKind,
}

#[derive(Debug, Clone)]
pub struct RunSpec {
    pub run: RunName,
    pub scheme: Scheme,
    pub tree: TreeConfig,
    pub steps: u64,
    pub seed: u64,
    /// How the loop is clocked and how long it waits.
    pub timing: RunTiming,
    /// Step 0 needs every role: one that dies before it or does not answer it within
    /// `startup_timeout_ms` fails the run (a configuration error) instead of starting it
    /// degraded.
    pub strict_start: bool,
    pub faults: FaultConfig,
    /// Roles to spawn; a role without a command must be started by somebody else and is found
    /// through iceoryx2's node registry.
    pub commands: BTreeMap<Role, RoleCommand>,
    pub schedule: Vec<Fault>,
    /// Silence the children's stderr.
    pub quiet: bool,
    /// Serve the control channel (`copilot swap`).
    pub control: bool,
    /// The launch file's placeholders of the run (`{bin_dir}`, `{env}`, ...,
    /// [`crate::session::RunPlan::vars`]): a command swapped in through the control channel
    /// is expanded with them, as the launch file's commands were.
    pub vars: BTreeMap<&'static str, String>,
}

/// How a run is clocked and how long it waits.
#[derive(Debug, Clone)]
pub struct RunTiming {
    /// Paced at a rate (the environment releases each state on schedule), with the agents'
    /// deadline; lockstep if None. The run file's `RunMode` is derived from it
    /// ([`crate::pacing::run_mode`]).
    pub paced: Option<Paced>,
    /// How the loop waits for frames.
    pub wait: WaitStrategy,
    /// How long step 0 waits for every role to come up.
    pub startup_timeout_ms: u64,
    /// How long the loop waits for a live environment before giving up.
    pub env_timeout_ms: u64,
    /// The run fails (`RunError::Bound`) when it lasts longer than this: a watchdog, so that
    /// no fault schedule can hang it (`copilot chaos` prints the bound it sets).
    pub max_wall_ms: Option<u64>,
}

impl Default for RunTiming {
    fn default() -> RunTiming {
        RunTiming {
            paced: None,
            wait: WaitStrategy::Event,
            startup_timeout_ms: 10_000,
            env_timeout_ms: 5_000,
            max_wall_ms: None,
        }
    }
}

impl RunSpec {
    pub fn new(run: RunName, scheme: Scheme, steps: u64) -> RunSpec {
        RunSpec {
            run,
            scheme,
            tree: TreeConfig::default(),
            steps,
            seed: 1,
            timing: RunTiming::default(),
            strict_start: false,
            faults: FaultConfig::default(),
            commands: BTreeMap::new(),
            schedule: Vec::new(),
            quiet: true,
            control: false,
            vars: BTreeMap::new(),
        }
    }
}

/// An event of the run as JSON (`copilot chaos --json`, `--events`): its kind by name (`died`,
/// `fallback`, ..., the names of `copilot report --events`), its time on the run file's clock.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NamedEvent<'a> {
    /// Monotonic nanoseconds (the run file's clock).
    pub t_ns: u64,
    pub step: u64,
    pub role: Option<Role>,
    pub kind: &'static str,
    pub detail: &'a str,
}

impl<'a> From<&'a RunEvent> for NamedEvent<'a> {
    fn from(e: &'a RunEvent) -> NamedEvent<'a> {
        NamedEvent {
            t_ns: e.t_ns,
            step: e.step,
            role: e.role,
            kind: e.kind.name(),
            detail: &e.detail,
        }
    }
}

fn events_by_name<S: Serializer>(events: &[RunEvent], s: S) -> Result<S::Ok, S::Error> {
    s.collect_seq(events.iter().map(NamedEvent::from))
}

/// What happened to one injected fault.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FaultRecord {
    pub fault: Fault,
    pub injected: bool,
    pub injected_ns: u64,
    /// From injection to the loop noticing (pidfd wake, or the missed deadline of a stopped
    /// process).
    pub detection_us: Option<f64>,
    /// From the process's end (or SIGCONT) to its first valid answer again.
    pub back_in_loop_us: Option<f64>,
    pub how_detected: String,
}

/// What a supervised run did, for `copilot chaos`, `copilot swap` and the tests. Its JSON is
/// flat (the groups are flattened), as it was before they were grouped.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct RunReport {
    pub run: String,
    pub scheme: String,
    pub steps_requested: u64,
    pub steps_done: u64,
    pub faults: Vec<FaultRecord>,
    #[serde(flatten)]
    pub inputs: InputCounts,
    #[serde(flatten)]
    pub recovery: Recovery,
    pub orchestrator_survived: bool,
    pub metrics: Metrics,
    /// Every event of the run, as the run file holds them (JSON: [`NamedEvent`]).
    #[serde(serialize_with = "events_by_name")]
    pub events: Vec<RunEvent>,
    pub elapsed_s: f64,
    /// The watchdog's bound, when the run had one ([`RunTiming::max_wall_ms`]).
    pub time_bound_ms: Option<u64>,
    /// Paced runs: the late releases and what the late policy did about them (`None`:
    /// lockstep).
    pub lateness: Option<Lateness>,
}

/// A paced run's late releases (more than half a period after their time,
/// [`crate::pacing::late_after_ns`]) and the late policy's corrections (docs/DESIGN.md "Timing
/// rules"). A release is judged when the state it produced arrives, so the last step's is not.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct Lateness {
    /// `--late`: anchor, skip or burst.
    pub policy: String,
    /// The step period and the tolerance before a release counts as late (ns).
    pub period_ns: u64,
    pub late_after_ns: u64,
    /// Releases more than `late_after_ns` after their time.
    pub late_steps: u64,
    /// The latest release against its time (ns; 0: none was late at all).
    pub worst_late_ns: u64,
    /// `skip`: slots of the grid dropped.
    pub periods_skipped: u64,
    /// `anchor`: times the schedule restarted from a late release.
    pub reanchors: u64,
}

/// What happened to the agents' answers: missing, rejected or late, and what the decision tree
/// did without them.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct InputCounts {
    /// Steps with at least one agent missing.
    pub degraded_steps: u64,
    /// `role:why` -> steps (why: dead, stopped, deadline, malformed, down).
    pub degraded_by: BTreeMap<String, u64>,
    /// role -> reason -> rejected frames (whoever sent them).
    pub malformed: BTreeMap<String, BTreeMap<String, u64>>,
    /// role -> sender (the pid of the publisher's process; `unknown` where iceoryx2 could not
    /// tell) -> reason -> rejected frames.
    pub rejected_by_sender: BTreeMap<String, BTreeMap<String, BTreeMap<String, u64>>>,
    /// Answers to an earlier step (after a stop, or superseded): ignored.
    pub late_frames: u64,
    /// Steps whose decision executed no move.
    pub halted_steps: u64,
    /// Steps whose move was executed without the blocker's verdict (the decision's `unguarded`).
    pub unguarded_steps: u64,
}

/// How the run recovered from its faults, and what that cost.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Recovery {
    /// role -> restarts.
    pub restarts: BTreeMap<String, u32>,
    /// `role: reason` of every role the supervisor gave up on.
    pub gave_up: Vec<String>,
    pub lost_steps: u64,
    pub duplicated_steps: u64,
    /// Steps of the environment re-executed in a restarted environment to reach the current
    /// step (not part of the run: its grid had already executed them once).
    pub env_forwarded_steps: u64,
    /// Restarted environments whose state after the replay differed from the last published.
    pub env_resume_mismatches: u64,
    /// Restarted environments given a snapshot to resume from (instead of step 0).
    pub env_snapshot_resumes: u64,
    /// Agents swapped through the control channel.
    pub swaps: u64,
    /// Actions sent again because the environment had not answered within 20 ms.
    pub action_resends: u64,
}

impl RunReport {
    pub fn detection_us(&self) -> Vec<f64> {
        self.faults.iter().filter_map(|f| f.detection_us).collect()
    }
    pub fn back_in_loop_us(&self) -> Vec<f64> {
        self.faults
            .iter()
            .filter_map(|f| f.back_in_loop_us)
            .collect()
    }
}

/// What [`super::run_full`] produced besides the fault report.
pub struct RunOutput {
    pub report: RunReport,
    /// Per-stage latency of every completed step (step 0 excluded).
    pub latency: Latency,
    /// The run file's summary entry.
    pub summary: RunSummary,
    /// Every completed step, when asked for (`keep_records`).
    pub records: Vec<StepRecord>,
    /// The finished run file, when recording.
    pub run_file: Option<PathBuf>,
    pub interrupted: bool,
}
