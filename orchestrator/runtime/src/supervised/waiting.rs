//! Waiting for a role instead of deciding without it (`restart-and-wait`, lockstep runs only):
//! a step whose agent is down, stopped or silent at the deadline is not decided; a stopped or
//! hung process is killed so that its supervisor restarts it, and the step is decided once the
//! new process answers. With agents that answer from the seed, the step and the state alone,
//! the run is then the fault-free run. Also the environment's silence: a stopped environment is
//! detected by its deadline like an agent, and restarted or continued by wall time.

use super::{StepLoop, AGENTS};
use crate::liveness::{self, ProcState};
use crate::supervisor::RestartPolicy;
use copilot_protocol::frames::Role;
use copilot_runfile::recorder::EventKind;

/// What the loop does about an agent that has not answered the current step by its deadline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Overdue {
    /// Decide without it: its fallback.
    Fallback,
    /// Keep waiting: it is being restarted, or it runs and may still answer.
    Wait,
    /// Kill it (stopped, or silent longer than a hang) and wait for its restart.
    Kill,
}

/// `waits`: the loop waits for this role in this run; `process`: the state of its process
/// (`None`: there is none, a restart is coming); `silent_ns`: how long it has owed the answer
/// (since the state arrived or since it started, the later); `hang_ns`: how long a running
/// process may stay silent before it counts as hung.
pub(super) fn overdue(
    waits: bool,
    process: Option<ProcState>,
    silent_ns: u64,
    hang_ns: u64,
) -> Overdue {
    match process {
        _ if !waits => Overdue::Fallback,
        // Dead: its pidfd reports it and the supervisor restarts it.
        None | Some(ProcState::Zombie | ProcState::Gone) => Overdue::Wait,
        Some(ProcState::Stopped) => Overdue::Kill,
        Some(_) if silent_ns >= hang_ns => Overdue::Kill,
        Some(_) => Overdue::Wait,
    }
}

/// What a stopped environment's policy does: restart it, or wait for the stop to end.
pub(super) fn restarts_a_stopped_env(policy: RestartPolicy) -> bool {
    matches!(
        policy,
        RestartPolicy::Always | RestartPolicy::RestartAndWait
    )
}

/// The EEG source in front of the human, as the loop sees it when the human's answer is late.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum SourceState {
    /// The run has no EEG source.
    None,
    Running,
    /// Stopped (SIGSTOP): killed so that its supervisor restarts it.
    Stopped,
    /// Dead or restarting: its pidfd reports it and the supervisor restarts it.
    Down,
}

/// The source's state from its process's (`None`: no process, a restart is coming).
pub(super) fn source_state(process: Option<ProcState>) -> SourceState {
    match process {
        None | Some(ProcState::Zombie | ProcState::Gone) => SourceState::Down,
        Some(ProcState::Stopped) => SourceState::Stopped,
        Some(_) => SourceState::Running,
    }
}

impl StepLoop {
    /// The EEG source's state, when this run starts one: a human fed by a stopped or dead source
    /// is silent through no fault of its own, so the source is handled and the human waited for.
    pub(super) fn source_of_human(&self) -> SourceState {
        if !self.spec.commands.contains_key(&Role::Eeg) {
            return SourceState::None;
        }
        source_state(self.procs.proc_state(Role::Eeg))
    }

    /// Whether the loop waits for `role` rather than using its fallback: its policy is
    /// `restart-and-wait`, the run is lockstep, this orchestrator starts the role (nobody else
    /// would restart it), and its supervisor has not given up.
    pub(super) fn waits_for(&self, role: Role) -> bool {
        self.period_ns().is_none()
            && self.spec.commands.contains_key(&role)
            && !(self.step == 0 && self.spec.strict_start)
            && self.procs.policy_waits(role)
    }

    /// At the current step's deadline, with answers missing: kill the stopped or hung agents the
    /// loop waits for and move the deadline on. `true`: the step keeps waiting.
    pub(super) fn hold_for_missing(&mut self, now: u64) -> bool {
        let Some(c) = self.collect.as_ref() else {
            return false;
        };
        let (got, state_rx, malformed) = (c.got.map(|a| a.is_some()), c.state_rx_ns, c.malformed);
        let mut hold = false;
        for (i, role) in AGENTS.into_iter().enumerate() {
            // A malformed answer is the agent's answer: missing at once, never waited for.
            if got[i] || malformed & (1 << i) != 0 {
                continue;
            }
            if role == Role::Human && self.waits_for(Role::Human) {
                match self.source_of_human() {
                    SourceState::Down => {
                        // The human has nothing to answer: wait for the source's restart.
                        hold = true;
                        continue;
                    }
                    SourceState::Stopped => {
                        hold = true;
                        let why = "deadline (EEG source stopped)";
                        self.detected(Role::Eeg, now, why);
                        self.kill_to_restart(Role::Eeg, why);
                        continue;
                    }
                    SourceState::Running | SourceState::None => {}
                }
            }
            let process = self.procs.proc_state(role);
            let since = self.procs.owes_since(role, state_rx);
            match overdue(
                self.waits_for(role),
                process,
                now.saturating_sub(since),
                self.procs.hang_ns(role, &self.spec.timing),
            ) {
                Overdue::Fallback => {}
                Overdue::Wait => hold = true,
                Overdue::Kill => {
                    hold = true;
                    let why = if process == Some(ProcState::Stopped) {
                        "deadline (process stopped)"
                    } else {
                        "deadline (hung)"
                    };
                    self.detected(role, now, why);
                    self.kill_to_restart(role, why);
                }
            }
        }
        if hold {
            let timeout = self.spec.faults.input_timeout_ms.saturating_mul(1_000_000);
            if let Some(c) = self.collect.as_mut() {
                c.deadline_ns = now.saturating_add(timeout);
                c.held = true;
            }
        }
        hold
    }

    /// SIGKILL a stopped or hung process so that its supervisor restarts it (its pidfd reports
    /// the death like any other).
    fn kill_to_restart(&mut self, role: Role, why: &str) {
        if let Some(pid) = self.procs.pid(role) {
            liveness::send_signal(pid, libc::SIGKILL);
        }
        self.procs.drop_continues(role);
        self.event(
            Some(role),
            EventKind::Unresponsive,
            format!("{why}: killed to be restarted"),
        );
    }

    /// How long the environment may be silent before a stop is looked for: the input timeout
    /// in lockstep, the period in a paced run.
    pub(super) fn env_deadline_ns(&self) -> u64 {
        self.pacing
            .env_deadline_ns(self.spec.faults.input_timeout_ms)
    }

    /// The environment has been silent past its deadline: a stopped process is detected (once)
    /// and handled by its policy: killed to be restarted, or left stopped until its SIGCONT,
    /// which then comes by wall time (its step cannot come while it is stopped).
    pub(super) fn env_silent(&mut self, now: u64) {
        let Some(pid) = self.procs.pid(Role::Env) else {
            return;
        };
        let Some(policy) = self.procs.restart_policy(Role::Env) else {
            return;
        };
        if self.procs.is_stopped(Role::Env) || liveness::proc_state(pid) != ProcState::Stopped {
            return;
        }
        self.procs.mark_stopped(Role::Env);
        let why = "deadline (process stopped)";
        self.detected(Role::Env, now, why);
        if restarts_a_stopped_env(policy) && self.spec.commands.contains_key(&Role::Env) {
            self.kill_to_restart(Role::Env, why);
        } else {
            let step_ns = self.period_ns().unwrap_or(1_000_000);
            self.procs
                .continue_by_wall_time(Role::Env, self.step, now, step_ns);
            self.event(
                Some(Role::Env),
                EventKind::Unresponsive,
                "missed its deadline: stopped; its stop ends by wall time".into(),
            );
        }
    }

    /// Whether the environment is known to be stopped (its silence is not a stall).
    pub(super) fn env_stopped(&self) -> bool {
        self.procs.is_stopped(Role::Env)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const HANG: u64 = 5_000_000_000;

    #[test]
    fn a_stopped_eeg_source_is_restarted_a_dead_one_awaited() {
        assert_eq!(source_state(None), SourceState::Down);
        assert_eq!(source_state(Some(ProcState::Zombie)), SourceState::Down);
        assert_eq!(source_state(Some(ProcState::Gone)), SourceState::Down);
        assert_eq!(source_state(Some(ProcState::Stopped)), SourceState::Stopped);
        assert_eq!(source_state(Some(ProcState::Running)), SourceState::Running);
    }

    #[test]
    fn without_the_policy_the_fallback_decides() {
        for p in [None, Some(ProcState::Stopped), Some(ProcState::Running)] {
            assert_eq!(overdue(false, p, HANG * 2, HANG), Overdue::Fallback);
        }
    }

    #[test]
    fn a_dead_role_is_awaited_a_stopped_one_killed_a_running_one_awaited_until_it_hangs() {
        assert_eq!(overdue(true, None, HANG * 9, HANG), Overdue::Wait);
        assert_eq!(
            overdue(true, Some(ProcState::Stopped), 0, HANG),
            Overdue::Kill
        );
        assert_eq!(
            overdue(true, Some(ProcState::Running), HANG - 1, HANG),
            Overdue::Wait
        );
        assert_eq!(
            overdue(true, Some(ProcState::Running), HANG, HANG),
            Overdue::Kill
        );
        assert_eq!(
            overdue(true, Some(ProcState::Zombie), HANG, HANG),
            Overdue::Wait
        );
    }

    #[test]
    fn a_stopped_environment_is_restarted_by_the_restarting_policies() {
        assert!(restarts_a_stopped_env(RestartPolicy::Always));
        assert!(restarts_a_stopped_env(RestartPolicy::RestartAndWait));
        assert!(!restarts_a_stopped_env(RestartPolicy::OnFailure));
        assert!(!restarts_a_stopped_env(RestartPolicy::Never));
    }
}
