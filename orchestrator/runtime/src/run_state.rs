//! What state a recorded run is in, from the truth: its file (summary, damage) and the node
//! registry (is its orchestrator alive?). `copilot runs`, `report` and `replay` say the same.

use crate::liveness;
use copilot_protocol::services::RunName;
use copilot_runfile::recorder::{RunHeader, RunSummary};

/// The state of one run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RunState {
    /// Its orchestrator is alive: the run is being recorded (its file is `.partial` and grows).
    Live { pid: i32 },
    /// Every step asked for was run and the summary written.
    Complete,
    /// Stopped early (Ctrl-C, SIGTERM) and ended cleanly, with its summary.
    Interrupted { steps_run: u64, steps_asked: u64 },
    /// No summary and nobody records it: the run failed or its orchestrator was killed.
    Unfinished,
    /// The file is truncated or corrupt after some chunks.
    Damaged(String),
}

impl RunState {
    /// The state of the run whose file has `header`, `damage` and `summary`. A live run comes
    /// first: the tail of a file being written may look torn to a reader.
    pub fn of(header: &RunHeader, damage: Option<&str>, summary: Option<&RunSummary>) -> RunState {
        if let Some(pid) = live_pid(&header.run) {
            return RunState::Live { pid };
        }
        match (damage, summary) {
            (Some(d), _) => RunState::Damaged(d.to_string()),
            (None, None) => RunState::Unfinished,
            (None, Some(s)) if s.interrupted => RunState::Interrupted {
                steps_run: s.steps_run,
                steps_asked: header.steps,
            },
            (None, Some(_)) => RunState::Complete,
        }
    }

    /// One word for tables and JSON: live, complete, interrupted, unfinished, damaged.
    pub fn name(&self) -> &'static str {
        match self {
            RunState::Live { .. } => "live",
            RunState::Complete => "complete",
            RunState::Interrupted { .. } => "interrupted",
            RunState::Unfinished => "unfinished",
            RunState::Damaged(_) => "damaged",
        }
    }

    /// Whether `copilot runs --clean-partial` may remove the run's `.partial` file: never while
    /// the run is live.
    pub fn cleanable(&self) -> bool {
        !matches!(self, RunState::Live { .. })
    }
}

impl std::fmt::Display for RunState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RunState::Live { pid } => write!(f, "live (orchestrator pid {pid})"),
            RunState::Complete => f.write_str("complete"),
            RunState::Interrupted {
                steps_run,
                steps_asked,
            } => write!(f, "interrupted after {steps_run} of {steps_asked} steps"),
            RunState::Unfinished => f.write_str("unfinished (failed or killed: no summary)"),
            RunState::Damaged(d) => write!(f, "damaged: {d}"),
        }
    }
}

/// The pid of the live orchestrator of the run named `run`, if any (not this process).
pub fn live_pid(run: &str) -> Option<i32> {
    let name = RunName::new(run).ok()?;
    copilot_ipc::quiet_iceoryx2();
    match liveness::other_orchestrator(&name) {
        Ok(owner) => owner.map(|n| n.pid),
        Err(e) => {
            tracing::warn!(error = %e, run, "reading the node registry: the run is taken as not live");
            None
        }
    }
}

/// Waits (up to `bound`, polling every 20 ms) until no live process holds a node of run `run`,
/// then removes the dead nodes' resources. A killed orchestrator's roles exit on their own once
/// they see it gone (within a few hundred ms); starting the run's name again before that meets
/// their half-made services ("HangsInCreation"). A stopped one never would: with no live
/// orchestrator it is SIGKILLed ([`crate::dead_runs`]). Err: the pids still alive at the bound.
pub fn wait_until_gone(run: &str, bound: std::time::Duration) -> Result<(), Vec<i32>> {
    let Ok(name) = RunName::new(run) else {
        return Ok(());
    };
    copilot_ipc::quiet_iceoryx2();
    let prefix = name.prefix();
    let start = std::time::Instant::now();
    loop {
        let alive: Vec<i32> = copilot_ipc::nodes::list(&prefix)
            .map(|v| v.into_iter().filter(|n| n.alive).map(|n| n.pid).collect())
            .unwrap_or_default();
        if alive.is_empty() {
            let _ = copilot_ipc::nodes::cleanup_dead(&prefix);
            return Ok(());
        }
        if let Err(e) = crate::dead_runs::clean(&prefix) {
            tracing::warn!(error = %e, run, "cleaning up the stopped roles of a dead run");
        }
        if start.elapsed() >= bound {
            return Err(alive);
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use copilot_core::decision_tree::TreeConfig;
    use copilot_core::scheme::Scheme;
    use copilot_core::Metrics;
    use copilot_env::{EnvConfig, EnvVariant};
    use copilot_runfile::recorder::RunMode;

    fn header(run: &str) -> RunHeader {
        RunHeader {
            run: run.into(),
            scheme: Scheme::CoFb,
            env: EnvConfig::new(EnvVariant::Invisible),
            steps: 200,
            seed: 1,
            subject: 1,
            tree: TreeConfig::default(),
            mode: RunMode::Lockstep,
            wait: "event".into(),
            commands: vec![],
            started_unix_ms: 0,
            provenance: Default::default(),
            clock: Default::default(),
        }
    }

    fn summary(steps_run: u64, interrupted: bool) -> RunSummary {
        RunSummary {
            steps_run,
            metrics: Metrics::default(),
            misses: [0; 3],
            malformed: [0; 3],
            late: [0; 3],
            interrupted,
            degraded_steps: 0,
            lost_steps: 0,
            duplicated_steps: 0,
            restarts: [0; 4],
            clock_end: Default::default(),
        }
    }

    #[test]
    fn a_run_nobody_holds_is_gone_at_once() {
        let t = std::time::Instant::now();
        assert_eq!(
            wait_until_gone(
                "no-process-runs-this-name-1",
                std::time::Duration::from_secs(5)
            ),
            Ok(())
        );
        assert!(t.elapsed() < std::time::Duration::from_secs(1));
    }

    #[test]
    fn a_file_that_nobody_records_says_what_it_holds() {
        // A name no orchestrator serves (nor could: it is not a valid run name).
        let h = header("no run/of this name");
        let s = summary(200, false);
        assert_eq!(RunState::of(&h, None, Some(&s)), RunState::Complete);
        let cut = summary(57, true);
        let state = RunState::of(&h, None, Some(&cut));
        assert_eq!(
            state,
            RunState::Interrupted {
                steps_run: 57,
                steps_asked: 200
            }
        );
        assert_eq!(state.to_string(), "interrupted after 57 of 200 steps");
        assert_eq!(RunState::of(&h, None, None), RunState::Unfinished);
        let torn = RunState::of(&h, Some("chunk 3: checksum"), Some(&s));
        assert_eq!(torn.name(), "damaged");
        assert!(torn.cleanable() && RunState::Unfinished.cleanable());
    }

    #[test]
    fn a_live_run_is_never_cleanable() {
        let live = RunState::Live { pid: 42 };
        assert!(!live.cleanable());
        assert_eq!(live.name(), "live");
        assert_eq!(live.to_string(), "live (orchestrator pid 42)");
    }
}
