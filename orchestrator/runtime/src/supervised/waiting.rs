//! Waiting for a role instead of deciding without it (`restart-and-wait`, lockstep runs only),
//! and the environment's silence, through the one rule of [`super::silence`]: a step whose
//! agent is down, stopped or silent at the deadline is not decided; a stopped or hung process
//! is killed so that its supervisor restarts it, and the step is decided once the new process
//! answers (or, after [`super::silence::RESTARTS_PER_STEP`] restarts at the step, by the
//! agent's fallback). While the loop waits for anything, the environment is watched too: a
//! restarted agent gets its input from the environment's history, which a stopped environment
//! never delivers. With agents that answer from the seed, the step and the state alone, the
//! run is then the fault-free run.

use super::silence::{verdict, Silence, Verdict};
use super::spec::RunError;
use super::{StepLoop, AGENTS};
use crate::liveness;
use crate::supervisor::RestartPolicy;
use copilot_protocol::frames::Role;
use copilot_runfile::recorder::EventKind;

/// What a stopped environment's policy does: restart it, or wait for the stop to end.
pub(super) fn restarts_a_stopped_env(policy: RestartPolicy) -> bool {
    matches!(
        policy,
        RestartPolicy::Always | RestartPolicy::RestartAndWait
    )
}

impl StepLoop {
    /// Whether the loop waits for `role` rather than using its fallback: its policy is
    /// `restart-and-wait`, the run is lockstep, this orchestrator starts the role (nobody else
    /// would restart it), and its supervisor has not given up.
    pub(super) fn waits_for(&self, role: Role) -> bool {
        self.period_ns().is_none()
            && self.spec.commands.contains_key(&role)
            && !(self.step == 0 && self.spec.strict_start)
            && self.procs.policy_waits(role)
    }

    /// What the loop knows of a role it needs, for the silence rule.
    fn silence_of(
        &self,
        role: Role,
        silent_ns: u64,
        hang_ns: u64,
        restart_stopped: bool,
    ) -> Silence {
        Silence {
            needed: true,
            process: self.procs.proc_state(role),
            silent_ns,
            hang_ns,
            restarts_here: self.procs.restarts_here(role, self.step),
            gave_up: self.procs.gave_up(role),
            restart_stopped,
        }
    }

    /// Apply a kill verdict: the fault is detected, the process killed to be restarted.
    fn kill_silent(&mut self, role: Role, now: u64, stopped: bool, what: &str) {
        let why = match (stopped, what) {
            (true, "") => "deadline (process stopped)".to_string(),
            (false, "") => "deadline (hung)".to_string(),
            (true, w) => format!("deadline ({w} stopped)"),
            (false, w) => format!("deadline ({w} hung)"),
        };
        if stopped {
            self.procs.mark_stopped(role);
        }
        self.detected(role, now, &why);
        self.kill_to_restart(role, &why);
    }

    /// At the current step's deadline, with answers missing: apply the silence rule to the
    /// agents the loop waits for (and the EEG source in front of the human, and the
    /// environment their inputs come from) and move the deadline on. `true`: the step keeps
    /// waiting.
    pub(super) fn hold_for_missing(&mut self, now: u64) -> Result<bool, RunError> {
        let Some(c) = self.collect.as_ref() else {
            return Ok(false);
        };
        let (got, state_rx, malformed, given_up) = (
            c.got.map(|a| a.is_some()),
            c.state_rx_ns,
            c.malformed,
            c.given_up,
        );
        let mut hold = false;
        for (i, role) in AGENTS.into_iter().enumerate() {
            // A malformed answer is the agent's answer: missing at once, never waited for.
            if got[i] || (malformed | given_up) & (1 << i) != 0 || !self.waits_for(role) {
                continue;
            }
            if role == Role::Human && self.spec.commands.contains_key(&Role::Eeg) {
                // A human fed by a stopped or dead source is silent through no fault of its
                // own: the source is handled and the human waited for.
                let s = self.silence_of(Role::Eeg, 0, u64::MAX, true);
                match verdict(&s) {
                    Verdict::Fine => {}
                    Verdict::Wait | Verdict::ContinueByWallTime => {
                        hold = true;
                        continue;
                    }
                    Verdict::Kill { stopped } => {
                        self.kill_silent(Role::Eeg, now, stopped, "EEG source");
                        hold = true;
                        continue;
                    }
                    Verdict::GiveUp => {
                        self.give_up_step(i, "its EEG source");
                        continue;
                    }
                }
            }
            let since = self.procs.owes_since(role, state_rx);
            let hang = self.procs.hang_ns(role, &self.spec.timing);
            let s = self.silence_of(role, now.saturating_sub(since), hang, true);
            match verdict(&s) {
                Verdict::Fine | Verdict::Wait | Verdict::ContinueByWallTime => hold = true,
                Verdict::Kill { stopped } => {
                    self.kill_silent(role, now, stopped, "");
                    hold = true;
                }
                Verdict::GiveUp => self.give_up_step(i, "it"),
            }
        }
        if hold {
            // The agents' inputs come from the environment: a stopped one delivers nothing
            // to a restarted agent.
            self.watch_env(now, 0, u64::MAX)?;
            let timeout = self.spec.faults.input_timeout_ms.saturating_mul(1_000_000);
            if let Some(c) = self.collect.as_mut() {
                c.deadline_ns = now.saturating_add(timeout);
                c.held = true;
            }
        }
        Ok(hold)
    }

    /// Stop waiting for agent `idx` at this step: its fallback decides it.
    fn give_up_step(&mut self, idx: usize, what: &str) {
        let role = AGENTS[idx];
        if let Some(c) = self.collect.as_mut() {
            c.given_up |= 1 << idx;
        }
        let n = self.procs.restarts_here(role, self.step);
        self.event(
            Some(role),
            EventKind::GaveUp,
            format!(
                "not waited for at step {}: {what} did not answer after {n} restarts here (or its supervisor gave up); its fallback decides",
                self.step
            ),
        );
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

    /// The silence rule for the environment, which the loop needs whenever it waits: for its
    /// next state (`silent_ns`: how long it has owed it; `hang_ns`: how long a running one may
    /// be silent) or for agents whose inputs it publishes (`0`, `u64::MAX`: only a stop
    /// counts). A stopped process is detected once and handled by its policy: killed to be
    /// restarted, or left stopped until its SIGCONT, which then comes by wall time (its step
    /// cannot come while it is stopped). An environment restarted too often at one step, or
    /// given up, ends the run.
    pub(super) fn watch_env(
        &mut self,
        now: u64,
        silent_ns: u64,
        hang_ns: u64,
    ) -> Result<(), RunError> {
        let Some(policy) = self.procs.restart_policy(Role::Env) else {
            return Ok(());
        };
        let ours = self.spec.commands.contains_key(&Role::Env);
        if self.procs.pid(Role::Env).is_none() && !ours {
            // A remote environment that is gone: it may join again (health check).
            return Ok(());
        }
        let restart_stopped = ours && restarts_a_stopped_env(policy);
        let hang_ns = if ours { hang_ns } else { u64::MAX };
        let s = self.silence_of(Role::Env, silent_ns, hang_ns, restart_stopped);
        match verdict(&s) {
            Verdict::Fine | Verdict::Wait => {}
            Verdict::Kill { stopped } => self.kill_silent(Role::Env, now, stopped, ""),
            Verdict::ContinueByWallTime => {
                if self.procs.mark_stopped(Role::Env) {
                    self.detected(Role::Env, now, "deadline (process stopped)");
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
            Verdict::GiveUp => {
                let n = self.procs.restarts_here(Role::Env, self.step);
                return Err(RunError::Stalled(format!(
                    "no state for step {} from the environment after {n} restarts at this step (or its restart policy gives up); see the run's events",
                    self.step
                )));
            }
        }
        Ok(())
    }

    /// Whether the environment is known to be stopped (its silence is not a stall).
    pub(super) fn env_stopped(&self) -> bool {
        self.procs.is_stopped(Role::Env)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stopped_environment_is_restarted_by_the_restarting_policies() {
        assert!(restarts_a_stopped_env(RestartPolicy::Always));
        assert!(restarts_a_stopped_env(RestartPolicy::RestartAndWait));
        assert!(!restarts_a_stopped_env(RestartPolicy::OnFailure));
        assert!(!restarts_a_stopped_env(RestartPolicy::Never));
    }
}
