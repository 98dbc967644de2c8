//! One pass of the loop: what to wait for next, the deadlines and the environment timeout.

use super::spec::{RunError, SwapRequest};
use super::{Ports, StepLoop, Tick};
use crate::pacing;
use copilot_ipc::now_ns;
use copilot_protocol::frames::Role;
use copilot_runfile::recorder::EventKind;

impl StepLoop {
    /// How long a live environment may stay silent: start-up at step 0.
    pub(super) fn env_timeout_ns(&self) -> u64 {
        let t = &self.spec.timing;
        pacing::env_timeout_ns(self.step, t.startup_timeout_ms, t.env_timeout_ms)
    }

    pub(super) fn env_up(&self) -> bool {
        self.procs.is_watched(Role::Env)
    }

    /// Everything that can be done without blocking; says how long to sleep.
    pub(super) fn tick(&mut self, p: &Ports<'_>) -> Result<Tick, RunError> {
        if self.procs.pid_event {
            self.procs.pid_event = false;
            self.handle_deaths()?;
        }
        let now = now_ns();
        if let Some(ms) = self.spec.timing.max_wall_ms {
            if now.saturating_sub(self.t0) > ms.saturating_mul(1_000_000) {
                return Err(RunError::Bound {
                    bound_ms: ms,
                    step: self.step,
                });
            }
        }
        self.due_restarts(now)?;
        if now >= self.procs.next_health_ns {
            self.health_check(now)?;
        }
        if let Some(ctl) = p.control {
            for req in ctl.poll()? {
                // The run's placeholders, as in its launch file: `{bin_dir}/copilot role td3`.
                let req = SwapRequest {
                    role: req.role,
                    command: req.command.expanded(&self.spec.vars),
                };
                let role = req.role;
                let cmd = req.command.display();
                self.swap(req)?;
                ctl.reply(&format!("{role} replaced by {cmd} at step {}", self.step))?;
            }
        }
        if self.rebuild {
            self.rebuild = false;
            return Ok(Tick::Rebuild);
        }
        self.drain_state(p)?;
        if self.step >= self.spec.steps {
            // The state after the last action proves the environment executed it; it is
            // awaited like any other state (a stopped, hung or killed environment handled by
            // the same rule, a restarted one fast-forwarded to it).
            if let Some(c) = self.collect.take() {
                self.resume.keep_last_state(c.state);
            }
            if self.resume.reached_step(self.spec.steps) {
                return Ok(self.done_or_exits_pending(now));
            }
            if self.env_gone_for_good() {
                self.last_outcome_lost();
                return Ok(Tick::Done);
            }
            return self.await_state(p, now);
        }
        if self.collect.is_none() {
            return self.await_state(p, now);
        }
        if self.procs.inject_for(self.step) {
            self.inject(now);
            // Faults are signals: a SIGKILLed process is seen by its pidfd on the next wait.
        }
        self.drain_agents(p)?;
        let now = now_ns();
        let deadline = self.collect.as_ref().map_or(now, |c| c.deadline_ns);
        let mut waiting = false;
        let mut all_answered = true;
        for i in 0..3 {
            let answered = self.collect.as_ref().is_some_and(|c| c.got[i].is_some());
            all_answered &= answered;
            if !answered && self.waitable(i) {
                waiting = true;
            }
        }
        let mut deadline = deadline;
        let held = self.collect.as_ref().is_some_and(|c| c.held);
        if self.step == 0 && !self.spec.strict_start && !held {
            let connected = [
                p.human.publishers() > 0,
                p.td3.publishers() > 0,
                p.blocker.publishers() > 0,
            ];
            // Start-up: once every agent's publisher is there, the agents are in their loops;
            // from then on the normal input timeout applies. (iceoryx2 0.10 can drop the first
            // sample of a publisher created after its subscriber, eclipse-iceoryx/iceoryx2#923:
            // such a step is counted degraded instead of stalling the start.)
            let all = (0..3).all(|i| connected[i] || !self.waitable(i));
            if all {
                let t = self.procs.all_connected_at(now);
                deadline = deadline.min(t + self.spec.faults.input_timeout_ms * 1_000_000);
            }
        }
        if !waiting || now >= deadline {
            if !all_answered {
                // Name a death that happened since the last wake-up as such.
                self.handle_deaths()?;
                if self.hold_for_missing(now)? {
                    return Ok(Tick::Wait(now));
                }
            }
            self.finish_step(p)?;
            return Ok(Tick::Wait(now));
        }
        let mut until = deadline.min(self.procs.next_health_ns);
        if let Some(t) = self.procs.next_restart_at() {
            until = until.min(t);
        }
        Ok(Tick::Wait(until))
    }

    /// Between steps: waiting for the environment's next state. Its silence is a stop, a
    /// stall or an unanswered action to re-send.
    fn await_state(&mut self, p: &Ports<'_>, now: u64) -> Result<Tick, RunError> {
        self.continue_due(now);
        let env_down = !self.env_up();
        // Paced: the environment holds the next state until the action's release time, so
        // its silence only counts from then.
        self.resume.silent_from(self.pacing.silence_base_ns());
        // A stop is looked for from the decided action's first send (resends do not make a
        // stopped environment any less silent).
        let stop_check_at = self
            .pacing
            .stop_silence_base_ns()
            .saturating_add(self.env_deadline_ns());
        // The silence rule kills (to restart) a hung environment this orchestrator started;
        // at a strict start, or for a remote one, a silent environment ends the run.
        let by_rule = self.spec.commands.contains_key(&Role::Env)
            && !(self.step == 0 && self.spec.strict_start);
        let hang_ns = if by_rule {
            self.procs
                .hang_ns(Role::Env, &self.spec.timing)
                .max(self.env_timeout_ns())
        } else {
            u64::MAX
        };
        let owes_since = self.procs.owes_since(Role::Env, self.resume.stall_since());
        if !env_down && now >= stop_check_at {
            self.watch_env(now, now.saturating_sub(owes_since), hang_ns)?;
        }
        let stopped = self.env_stopped();
        if now.saturating_sub(self.resume.stall_since()) > self.env_timeout_ns()
            && !env_down
            && !stopped
            && !by_rule
        {
            let msg = format!(
                "no state for step {} from a live environment within {} ms (action subscribers {}, state publishers {}, resends {})",
                self.step, self.env_timeout_ns() / 1_000_000, p.action.subscribers(), p.state.publishers(), self.pacing.resends()
            );
            return Err(if self.step == 0 {
                RunError::Startup(msg)
            } else {
                RunError::Stalled(msg)
            });
        }
        // Before the first action (start-up) there is nothing to re-send: a resend time
        // computed from the silence base 0 lies in the past and made this loop spin. (Taken
        // before a resend, as the wake-up time of the action as it was.)
        let resend_at = self.pacing.resend_at_ns().unwrap_or(u64::MAX);
        if !env_down && !stopped && !self.resume.forwarding() {
            if let Some(a) = self.pacing.resend_due(now) {
                tracing::debug!(step = self.step, "re-sending the action");
                let sent = p.action.send(a)?;
                self.pacing.resent(sent);
            }
        }
        if self.env_gone_for_good() {
            return Err(RunError::Stalled(
                "the environment is gone and its restart policy gives up".into(),
            ));
        }
        let mut until = if by_rule {
            owes_since.saturating_add(hang_ns)
        } else {
            self.resume.stall_since() + self.env_timeout_ns()
        };
        if let Some(t) = self.procs.restart_at(Role::Env) {
            until = until.min(t);
        }
        if now < stop_check_at {
            until = until.min(stop_check_at);
        }
        if let Some(t) = self.procs.next_wall_continue() {
            until = until.min(t);
        }
        Ok(Tick::Wait(
            until.min(self.procs.next_health_ns).min(resend_at),
        ))
    }

    /// The environment is down and no process of it is coming: its supervisor gave up, or
    /// its policy does not restart a clean exit. (A remote one may join again: not gone.)
    fn env_gone_for_good(&self) -> bool {
        !self.env_up()
            && self.spec.commands.contains_key(&Role::Env)
            && self.procs.restart_at(Role::Env).is_none()
            && !self.procs.pid_event
    }

    /// The run ends without the state after its last action (the environment is gone for
    /// good): the last step's outcome never came, so its record is lost, and said so.
    fn last_outcome_lost(&mut self) {
        if self.sinks.take_pending().is_some() {
            self.ledger.lost_steps(1);
            self.event(
                Some(Role::Env),
                EventKind::StepsLost,
                format!(
                    "the outcome of step {} never came: the environment is gone",
                    self.step.saturating_sub(1)
                ),
            );
        }
    }

    /// The run's steps are done. A kill or SIGTERM injected near the end may not have ended
    /// its process yet: the run waits for those exits (their pidfds wake it), at most the
    /// role's hang time after the last step, so that every fault is seen or known unseen.
    fn done_or_exits_pending(&mut self, now: u64) -> Tick {
        let from = *self.end_from.get_or_insert(now);
        let mut until = None::<u64>;
        for role in Role::PROCESSES {
            let Some(i) = self.procs.fault_of(role) else {
                continue;
            };
            if !self.ledger.exit_unseen(i) || !self.procs.is_watched(role) {
                continue;
            }
            let bound = from.saturating_add(self.procs.hang_ns(role, &self.spec.timing));
            if now < bound {
                until = Some(until.map_or(bound, |u| u.min(bound)));
            }
        }
        match until {
            Some(t) => Tick::Wait(t),
            None => Tick::Done,
        }
    }
}
