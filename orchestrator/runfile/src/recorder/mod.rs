//! The run file: every step's inputs, decision, timestamps and flags, and every event, streamed
//! to disk while the run goes on.
//!
//! ```text
//! offset size  field
//! 0      8     magic  b"CPLTRUN\0"
//! 8      4     format version (u32 LE), currently 7 (5 and 6 are still read, older ones
//!              are not)
//! 12     4     reserved, zero
//! 16     ...   chunks, each: payload length n (u32 LE), CRC-32 of the payload (u32 LE),
//!              n bytes of payload: the step rows as columns, the other entries as bincode
//!              (chunk.rs; formats 5 and 6: v5.rs)
//! ```
//!
//! The first chunk holds the [`RunHeader`], the last the [`RunSummary`]. Chunks are flushed every
//! [`CHUNK_ENTRIES`] entries, so a crash loses at most the last chunk: the reader stops at a
//! truncated or corrupt chunk, or at an entry whose values no run records (a grid size or cell
//! off the grid, a posterior, proto-action or risk the loop's frame checks refuse, an agent
//! mask beyond 3 bits, a non-finite reward: validate.rs), and reports it. The file is written as `<path>.partial` and renamed
//! to `<path>` when the run finishes, so a complete file never sits under the final name half
//! written.

use copilot_core::decision_tree::TreeConfig;
use copilot_core::evaluator::StepRecord;
use copilot_core::metrics::Metrics;
use copilot_core::scheme::Scheme;
use copilot_env::EnvConfig;
use copilot_protocol::frames::Role;
use copilot_protocol::validate::Reason;
use serde::{Deserialize, Serialize};
use std::fs::File;
use std::io::{BufReader, Read, Write};
use std::path::{Path, PathBuf};
use thiserror::Error;

mod bits;
mod chunk;
mod provenance;
mod reader;
mod steps;
mod times;
mod v5;
mod validate;
mod writer;

pub use provenance::{ArtifactRef, ClockAnchor, Machine, Provenance};
pub use reader::{read_all, read_all_from_bytes, RunFile, RunReader};
pub use writer::Recorder;

pub const MAGIC: [u8; 8] = *b"CPLTRUN\0";
/// 7: step rows as predicted columns (chunk.rs, steps.rs, bits.rs), no deflate. 6: format 5's
/// chunks with the event kinds `Rejected` (rejected frames per reason and sender), `Reanchored`
/// and `Skipped` (the paced catch-up) appended after `Finished`; 5: chunks deflated, timestamps
/// packed (v5.rs, times.rs); the header's provenance and clock anchors (both still read). 4: step
/// times record the EEG source's time (`human_source_ns`).
pub const VERSION: u32 = 7;
/// The first format of [`chunk`]'s columns; those before it have format 5's chunks.
pub const COLUMNS_FROM: u32 = 7;
/// The oldest format this build reads.
pub const OLDEST_READ: u32 = 5;
pub const CHUNK_ENTRIES: usize = 1024;
/// A chunk larger than this is corruption, not data.
const MAX_CHUNK: u32 = 256 << 20;

#[derive(Debug, Error)]
pub enum RecorderError {
    #[error("{path}: {detail}")]
    Io { path: PathBuf, detail: String },
    #[error("{path}: not a copilot run file (bad magic)")]
    BadMagic { path: PathBuf },
    #[error("{path}: run file format version {found}; this build reads versions {OLDEST_READ} to {VERSION} (record the run again with this build, or read it with the build that wrote it)")]
    WrongVersion { path: PathBuf, found: u32 },
    #[error("{path}: the 4 reserved bytes after the format version are {found:#010x}, not zero: the file is damaged (or not a run file of this format)")]
    Reserved { path: PathBuf, found: u32 },
    #[error("{path}: the first chunk holds no run header: {detail}")]
    NoHeader { path: PathBuf, detail: String },
    #[error("cannot encode a run file entry: {0}")]
    Encode(String),
}

/// How the step loop was clocked.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum RunMode {
    /// As fast as the slowest participant allows.
    Lockstep,
    /// A fixed step rate; each agent's frame must arrive within its deadline after the state.
    Paced {
        rate_hz: f64,
        /// Per agent, in `Role::AGENTS` order.
        deadlines_ns: [u64; 3],
    },
}

/// Everything needed to interpret and re-decide the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunHeader {
    pub run: String,
    pub scheme: Scheme,
    pub env: EnvConfig,
    pub steps: u64,
    pub seed: u64,
    pub subject: u32,
    pub tree: TreeConfig,
    pub mode: RunMode,
    pub wait: String,
    /// The command line of each role as launched.
    pub commands: Vec<(String, Vec<String>)>,
    pub started_unix_ms: u64,
    /// The software, machine, orchestrator command line and artifacts (by SHA-256).
    pub provenance: Provenance,
    /// The monotonic clock against the wall clock when the run started (the summary holds the
    /// anchor at its end).
    pub clock: ClockAnchor,
}

/// Monotonic timestamps (ns) of one step; 0 where the event did not happen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct StepTimes {
    /// The environment published this step's state.
    pub state_sent: u64,
    /// The orchestrator saw the state.
    pub state_in: u64,
    /// Per agent (`Role::AGENTS` order): received the state / published its answer / the
    /// orchestrator received that answer.
    pub agent_recv: [u64; 3],
    pub agent_sent: [u64; 3],
    /// `sent_ns` of the input each agent answered (the observation frame for TD3 and the
    /// blocker, the state frame for the human).
    pub agent_input_sent: [u64; 3],
    pub agent_in: [u64; 3],
    /// Duration of `decide`.
    pub decide_ns: u64,
    pub action_sent: u64,
    /// The environment received the action.
    pub env_recv: u64,
    /// The environment published the next state.
    pub next_state_sent: u64,
    /// Paced mode: when this step's state was scheduled (0 in lockstep).
    pub scheduled: u64,
    /// With an EEG source in front of the human (the online human): the source's time from the
    /// state published to its EEG block published; `agent_input_sent[0]` is then the block's
    /// send time. 0: the human answered the state itself.
    pub human_source_ns: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StepRow {
    pub record: StepRecord,
    pub times: StepTimes,
    /// Bit `i`: agent `Role::AGENTS[i]` missed its deadline this step.
    pub missed: u8,
    /// Bit `i`: agent `i`'s frame was malformed this step.
    pub malformed: u8,
}

/// What happened. Events concerning one role carry it in [`RunEvent::role`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum EventKind {
    /// The orchestrator started the run (before any role answered).
    Started,
    /// Every role answered step 0: the run proper starts.
    Ready,
    /// A role's process was started (first start, restart or swap).
    Spawned,
    /// A process nobody spawned joined the run (found in iceoryx2's node registry).
    Joined,
    /// Detection: the role's process died (pidfd), with its exit cause in the detail.
    Died,
    /// Detection: a live process missed its deadline and is stopped (SIGSTOP: a hang).
    Unresponsive,
    /// Detection: a live process's answer missed the step's deadline.
    DeadlineMiss,
    /// An answer to an earlier step arrived and was dropped.
    Late,
    /// Detection: the agent's own answer to the step was rejected, by reason: the agent is
    /// missing at once. (Every rejected frame, whoever sent it, is also in a [`EventKind::Rejected`].)
    Malformed {
        reason: Reason,
    },
    /// What is missing changed: the decision tree's fallback for it starts here.
    Fallback {
        /// Bit `i`: agent `Role::AGENTS[i]` is missing.
        missing: u8,
        halted: bool,
        unguarded: bool,
    },
    /// Every agent answers again: the fallback ends.
    Recovered,
    RestartScheduled,
    /// The restart policy gives up on the role: it stays down.
    GaveUp,
    /// A role that was not spawned by us died: waiting for a new process to join.
    AwaitingRejoin,
    /// A (re)started or continued role answered again.
    BackInLoop,
    /// The role's process was replaced by another command (`copilot swap`).
    Swap,
    /// A restarted environment is being fast-forwarded to the current step.
    EnvResume,
    /// The restarted environment reached the current step; `same`: its state equals the one
    /// the dead environment published last.
    EnvResumed {
        same: bool,
    },
    /// The environment published a state ahead of the current step.
    StepsLost,
    /// Stale iceoryx2 resources of dead nodes were removed.
    Cleanup,
    /// Chaos: a scheduled fault was injected / cleared (SIGCONT) / skipped (no process).
    FaultInjected,
    FaultCleared,
    FaultSkipped,
    /// A role did not exit on SIGTERM at shutdown and was killed.
    Killed,
    /// SIGINT/SIGTERM stopped the run early.
    Interrupted,
    Finished,
    /// Frames of the role's service rejected for `reason` since the previous such event (at most
    /// one per step, role, reason and sender): `frames` of them, from the process `sender`
    /// (0: unknown). A rejected frame that is not the agent's own answer to the step changes
    /// nothing else. (After `Finished`: the wire index of every older kind stays.)
    Rejected {
        reason: Reason,
        sender: u32,
        frames: u32,
    },
    // The paced schedule's catch-up (`--late`); after `Finished` so that the variants before
    // keep their codes in the file.
    /// A release came more than half a period late (`late_ns` after its time): the schedule
    /// restarts from it (`--late anchor`).
    Reanchored {
        late_ns: u64,
    },
    /// A release came `late_ns` late: the next `periods` slots of the grid are dropped
    /// (`--late skip`).
    Skipped {
        late_ns: u64,
        periods: u64,
    },
}

impl EventKind {
    /// The kebab-case name used in logs, reports and JSON.
    pub fn name(&self) -> &'static str {
        match self {
            EventKind::Started => "started",
            EventKind::Ready => "ready",
            EventKind::Spawned => "spawned",
            EventKind::Joined => "joined",
            EventKind::Died => "died",
            EventKind::Unresponsive => "unresponsive",
            EventKind::DeadlineMiss => "deadline-miss",
            EventKind::Late => "late",
            EventKind::Malformed { .. } => "malformed",
            EventKind::Fallback { .. } => "fallback",
            EventKind::Recovered => "recovered",
            EventKind::RestartScheduled => "restart-scheduled",
            EventKind::GaveUp => "gave-up",
            EventKind::AwaitingRejoin => "awaiting-rejoin",
            EventKind::BackInLoop => "back-in-loop",
            EventKind::Swap => "swap",
            EventKind::EnvResume => "env-resume",
            EventKind::EnvResumed { .. } => "env-resumed",
            EventKind::StepsLost => "steps-lost",
            EventKind::Cleanup => "cleanup",
            EventKind::FaultInjected => "fault-injected",
            EventKind::FaultCleared => "fault-cleared",
            EventKind::FaultSkipped => "fault-skipped",
            EventKind::Killed => "killed",
            EventKind::Interrupted => "interrupted",
            EventKind::Finished => "finished",
            EventKind::Rejected { .. } => "rejected",
            EventKind::Reanchored { .. } => "re-anchored",
            EventKind::Skipped { .. } => "skipped-periods",
        }
    }

    /// Detections of a fault (death, hang, missed deadline, malformed frame).
    pub fn is_detection(&self) -> bool {
        matches!(
            self,
            EventKind::Died
                | EventKind::Unresponsive
                | EventKind::DeadlineMiss
                | EventKind::Malformed { .. }
        )
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunEvent {
    /// Monotonic nanoseconds (the clock of every timestamp in the file).
    pub t_ns: u64,
    /// The step the loop was at.
    pub step: u64,
    pub role: Option<Role>,
    pub kind: EventKind,
    /// Human-readable particulars (pid, exit cause, restart attempt, ...).
    pub detail: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct RunSummary {
    pub steps_run: u64,
    pub metrics: Metrics,
    /// Per agent, `Role::AGENTS` order.
    pub misses: [u64; 3],
    pub malformed: [u64; 3],
    pub late: [u64; 3],
    pub interrupted: bool,
    /// Steps with at least one agent missing.
    pub degraded_steps: u64,
    /// Steps never executed / executed twice by the environment (both must be 0).
    pub lost_steps: u64,
    pub duplicated_steps: u64,
    /// Restarts per role, in `[env, human, td3, blocker]` order.
    pub restarts: [u32; 4],
    /// The monotonic clock against the wall clock when the run ended.
    pub clock_end: ClockAnchor,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Entry {
    Header(RunHeader),
    Step(StepRow),
    Event(RunEvent),
    Summary(RunSummary),
}

fn io_err(path: &Path, what: &str, e: std::io::Error) -> RecorderError {
    RecorderError::Io {
        path: path.to_path_buf(),
        detail: format!("{what}: {e}"),
    }
}

#[cfg(test)]
pub(crate) mod tests_support {
    use super::*;
    use copilot_core::decision_tree::{decide, StepInputs};
    use copilot_env::{EnvVariant, GridEnv};
    use copilot_protocol::agent::{BlockerOutput, MachineOutput};

    pub(crate) fn rows(n: u64) -> Vec<StepRow> {
        let mut env = GridEnv::new(EnvConfig::new(EnvVariant::Visible), 3).unwrap();
        (0..n)
            .map(|step| {
                let state = env.full_state();
                let inputs = StepInputs {
                    human: None,
                    td3: Some(MachineOutput {
                        action: copilot_env::OraclePolicy::decide(&state.obs),
                        proto: [0.0; 4],
                    }),
                    blocker: Some(BlockerOutput::none()),
                };
                let decision = decide(Scheme::Td3, &TreeConfig::default(), &inputs);
                let info = env.step_action(decision.executed);
                StepRow {
                    record: StepRecord {
                        step,
                        state,
                        inputs,
                        decision,
                        info,
                    },
                    times: StepTimes {
                        state_sent: step,
                        ..StepTimes::default()
                    },
                    missed: 0,
                    malformed: 0,
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests;
#[cfg(test)]
mod validate_tests;
