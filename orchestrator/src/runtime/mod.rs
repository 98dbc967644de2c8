//! The multi-process step loop: the orchestrator's side of a run over iceoryx2.
//!
//! Per step `s`: wait for the environment's state `s`; collect the human, TD3 and blocker frames
//! answering step `s` (each within its deadline); run [`decide`]; publish the action; when state
//! `s + 1` arrives, complete and record step `s` with the reward and events it reports. The calls
//! are the same as the in-process [`crate::Evaluator`]'s, so a lockstep run records the same
//! [`StepRecord`]s.
//!
//! A missing, late or malformed frame becomes a `None` input (the tree's per-role fallback
//! decides) and is counted per agent; the run file gets an event for each.

mod step_loop;

pub use step_loop::{run, summary, Ports};

use crate::decision_tree::TreeConfig;
use crate::latency::Latency;
use crate::metrics::Metrics;
use crate::recorder::{RecorderError, RunMode};
use crate::scheme::Scheme;
use copilot_shared::ipc::{IpcError, WaitStrategy};
use copilot_shared::services::RunName;
use thiserror::Error;

#[derive(Debug, Clone)]
pub struct RuntimeConfig {
    pub run: RunName,
    pub scheme: Scheme,
    pub tree: TreeConfig,
    pub steps: u64,
    pub mode: RunMode,
    pub wait: WaitStrategy,
    /// How long every role may take to answer step 0 (process start-up).
    pub startup_timeout_ns: u64,
    /// Lockstep: how long an agent may take before its frame counts as missing; also how long
    /// the environment may take to publish a state before the run fails.
    pub lockstep_timeout_ns: u64,
}

impl RuntimeConfig {
    pub const DEFAULT_STARTUP_TIMEOUT_NS: u64 = 30_000_000_000;
    pub const DEFAULT_LOCKSTEP_TIMEOUT_NS: u64 = 2_000_000_000;

    /// The period in ns of a paced run.
    pub fn period_ns(&self) -> Option<u64> {
        match self.mode {
            RunMode::Lockstep => None,
            RunMode::Paced { rate_hz, .. } => Some((1e9 / rate_hz).round() as u64),
        }
    }
}

/// Per-role deadlines for a paced run at `rate_hz`: `deadline_ns`, or half a period.
pub fn paced_mode(rate_hz: f64, deadline_ns: Option<u64>) -> Result<RunMode, String> {
    if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 100_000.0) {
        return Err(format!(
            "rate {rate_hz} Hz is out of range: give a step rate in (0, 100000] Hz"
        ));
    }
    let period = (1e9 / rate_hz).round() as u64;
    let d = deadline_ns.unwrap_or(period / 2);
    if d == 0 || d >= period {
        return Err(format!(
            "deadline {d} ns must be positive and shorter than the period ({period} ns at {rate_hz} Hz)"
        ));
    }
    Ok(RunMode::Paced {
        rate_hz,
        deadlines_ns: [d; 3],
    })
}

#[derive(Debug, Error)]
pub enum RuntimeError {
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error(transparent)]
    Record(#[from] RecorderError),
    #[error("start-up failed: {0}")]
    Startup(String),
    #[error("the environment published no state for step {step} within {timeout_ms} ms")]
    EnvSilent { step: u64, timeout_ms: u64 },
    #[error("{0}")]
    Supervisor(String),
}

/// What a finished (or interrupted) run produced.
pub struct RunOutcome {
    pub steps_run: u64,
    pub metrics: Metrics,
    pub latency: Latency,
    pub misses: [u64; 3],
    pub malformed: [u64; 3],
    pub late: [u64; 3],
    pub interrupted: bool,
}
