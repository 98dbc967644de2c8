//! Deciding and publishing: the decision of a step from the answers taken, the action frame and
//! its resends, and the step's completion into the counters, recorder and telemetry.

use super::spec::RunError;
use super::{Answer, Ports, StepLoop, AGENTS};
use crate::liveness::ProcState;
use crate::pacing::{CatchUp, Release};
use copilot_core::decision_tree::StepInputs;
use copilot_core::kernel::{Answering, Kernel};
use copilot_ipc::now_ns;
use copilot_protocol::frames::{ActionFrame, StateFrame, TelemetryFrame, TELEMETRY_STAGES};
use copilot_runfile::latency::{stage_values, STAGES};
use copilot_runfile::recorder::{EventKind, StepRow, StepTimes};

// The telemetry frame carries every stage of the latency table.
const _: () = assert!(STAGES.len() == TELEMETRY_STAGES);

/// Why an agent's answer to a step is missing (the run file's fallback events and the
/// report's `degraded_by` name it `role:why`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Missing {
    /// The process is not running.
    Dead,
    /// The process is stopped (SIGSTOP): not waited for until it continues.
    Stopped,
    /// It is alive but every frame it sent for this step was rejected.
    Malformed,
    /// It is alive and sent nothing valid before the deadline.
    Deadline,
}

impl Missing {
    /// The cause, from the process's state (`None`: no process) and whether a frame of it for
    /// this step was rejected. A dead or stopped process is the cause even when forged frames
    /// arrived in its name.
    pub(super) fn cause(process: Option<ProcState>, rejected: bool) -> Missing {
        match process {
            None => Missing::Dead,
            Some(ProcState::Stopped) => Missing::Stopped,
            Some(_) if rejected => Missing::Malformed,
            Some(_) => Missing::Deadline,
        }
    }

    pub(super) fn name(self) -> &'static str {
        match self {
            Missing::Dead => "dead",
            Missing::Stopped => "stopped",
            Missing::Malformed => "malformed",
            Missing::Deadline => "deadline",
        }
    }
}

impl StepLoop {
    /// The kernel that decides this run's steps.
    pub(super) fn kernel(&self) -> Kernel {
        Kernel {
            run_id: self.run_id,
            scheme: self.spec.scheme,
            tree: self.spec.tree,
        }
    }

    /// Publish an action re-sent to fast-forward a restarted environment (`executed`: its move code).
    pub(super) fn send_forwarded(
        &mut self,
        p: &Ports<'_>,
        step: u64,
        executed: u8,
        state: (&StateFrame, u64),
    ) -> Result<u64, RunError> {
        let at = Answering {
            state: state.0,
            received_ns: state.1,
        };
        let f = self.kernel().action(step, executed, None, 0, at, 0);
        Ok(p.action.send(f)?)
    }

    /// The late policy corrected the schedule after a late release: say so in the run's events.
    fn caught_up(&mut self, r: Release) {
        let prev = self.step.saturating_sub(1);
        let late_us = r.late_ns / 1_000;
        let (kind, detail) = match r.catch_up {
            CatchUp::OnTime | CatchUp::Late => return,
            CatchUp::Reanchored => (
                EventKind::Reanchored { late_ns: r.late_ns },
                format!("step {prev} released {late_us} us late: the schedule restarts from that release"),
            ),
            CatchUp::Skipped { periods } => (
                EventKind::Skipped {
                    late_ns: r.late_ns,
                    periods,
                },
                format!("step {prev} released {late_us} us late: {periods} periods of the grid skipped"),
            ),
        };
        self.event(None, kind, detail);
    }

    /// Publish a decided action (kept for resends) and return its send time.
    fn publish_decided(&mut self, p: &Ports<'_>, f: ActionFrame) -> Result<u64, RunError> {
        let sent = p.action.send(f)?;
        self.pacing.decided(f, sent);
        Ok(sent)
    }

    pub(super) fn finish_step(&mut self, p: &Ports<'_>) -> Result<(), RunError> {
        self.flush_rejections();
        let Some(c) = self.collect.take() else {
            return Ok(());
        };
        let now = now_ns();
        let mut missing = 0u8;
        let mut malformed_why = 0u8;
        let mut why_all = Vec::new();
        for (i, slot) in c.got.iter().enumerate() {
            if slot.is_some() {
                continue;
            }
            missing |= 1 << i;
            let role = AGENTS[i];
            let why = Missing::cause(self.procs.proc_state(role), c.malformed & (1 << i) != 0);
            if why == Missing::Stopped && self.procs.mark_stopped(role) {
                self.detected(role, now, "deadline (process stopped)");
                self.event(
                    Some(role),
                    EventKind::Unresponsive,
                    "missed its deadline: stopped".into(),
                );
            }
            if why == Missing::Deadline {
                self.event(
                    Some(role),
                    EventKind::DeadlineMiss,
                    format!(
                        "no answer within {} us of the state",
                        c.deadline_ns.saturating_sub(c.state_rx_ns) / 1_000
                    ),
                );
            }
            if why == Missing::Malformed {
                malformed_why |= 1 << i;
            } else {
                self.ledger.miss(i);
            }
            why_all.push(format!("{role}:{}", why.name()));
        }
        if self.step == 0 && self.spec.strict_start && missing != 0 {
            let names: Vec<&str> = (0..3)
                .filter(|i| missing & (1 << i) != 0)
                .map(|i| AGENTS[i].name())
                .collect();
            return Err(RunError::Startup(format!(
                "no answer to the first state from: {} within {} ms ({}; check their command lines in the launch file and their stderr)",
                names.join(", "),
                self.spec.timing.startup_timeout_ms,
                why_all.join(", ")
            )));
        }
        let mut inputs = StepInputs {
            human: None,
            td3: None,
            blocker: None,
        };
        for a in c.got.iter().flatten() {
            match a {
                Answer::Human(h) => inputs.human = Some(*h),
                Answer::Td3(t) => inputs.td3 = Some(*t),
                Answer::Blocker(b) => inputs.blocker = Some(*b),
            }
        }
        let step = self.step;
        let released = (step > 0).then_some(c.state.header.sent_ns);
        let (release_at_ns, release) = self.pacing.release_at(released, now_ns());
        if let Some(r) = release {
            self.caught_up(r);
        }
        let at = Answering {
            state: &c.state,
            received_ns: c.state_rx_ns,
        };
        let t_decide = now_ns();
        let decided = self
            .kernel()
            .step(step, at, c.full, inputs, missing, release_at_ns);
        let decide_ns = now_ns().saturating_sub(t_decide);
        let d = decided.record.decision;
        if let Some((kind, detail)) = self.ledger.decided(&why_all, missing, &d) {
            self.event(None, kind, detail);
        }
        let code = decided.action.executed;
        let sent = self.publish_decided(p, decided.action)?;
        self.resume.executed(code);
        if step == 0 && missing == 0 {
            self.event(None, EventKind::Ready, "every role answered step 0".into());
        }
        let mut times = StepTimes {
            state_sent: c.state.header.sent_ns,
            state_in: c.state_rx_ns,
            decide_ns,
            action_sent: sent,
            human_source_ns: u64::from(c.human_source_ns),
            scheduled: self.pacing.scheduled(),
            ..StepTimes::default()
        };
        for i in 0..3 {
            if c.got[i].is_some() {
                times.agent_recv[i] = c.hdr[i].received_ns;
                times.agent_sent[i] = c.hdr[i].sent_ns;
                times.agent_input_sent[i] = c.hdr[i].answers_ns;
                times.agent_in[i] = c.t_in[i];
            }
        }
        let malformed = malformed_why;
        self.sinks.hold(StepRow {
            record: decided.record,
            times,
            missed: missing & !malformed,
            malformed,
        });
        self.step += 1;
        self.ledger.steps_done(self.step);
        if let Some(e) = self.sinks.take_error() {
            return Err(e.into());
        }
        Ok(())
    }

    /// A step whose next state arrived: score it, record it, publish the telemetry.
    pub(super) fn complete(&mut self, p: &Ports<'_>, row: StepRow) -> Result<(), RunError> {
        self.ledger
            .metrics()
            .add(&row.record.decision, &row.record.info);
        self.sinks.complete(&row)?;
        let t = self.telemetry(&row);
        p.telemetry.send(t)?;
        Ok(())
    }

    /// The telemetry of a completed step: the running totals, every role process's state and
    /// the step's latency per stage (the latency table's stages; none at step 0).
    fn telemetry(&self, row: &StepRow) -> TelemetryFrame {
        let sat = |v: u64| u32::try_from(v).unwrap_or(u32::MAX);
        let report = self.ledger.report();
        let m = &report.metrics;
        let inputs = &report.inputs;
        let mut t = TelemetryFrame::new(self.run_id, row.record.step);
        t.visible = m.visible;
        t.invisible = m.invisible;
        t.fails = m.fails;
        t.blocks = m.blocks;
        t.closer = m.closer;
        t.halts = m.halts;
        t.reward = m.reward;
        t.e2e_ns = row.times.env_recv.saturating_sub(row.times.state_sent);
        t.misses = self.ledger.misses().map(sat);
        t.steps_requested = self.spec.steps;
        t.degraded = inputs.degraded_steps;
        t.scheme = self.spec.scheme.code();
        for (i, role) in TelemetryFrame::ROLES.into_iter().enumerate() {
            t.role_state[i] = self
                .procs
                .telemetry_state(role, self.spec.commands.contains_key(&role));
            let name = role.name();
            t.restarts[i] = report.recovery.restarts.get(name).copied().unwrap_or(0);
            t.malformed[i] = sat(inputs.malformed.get(name).map_or(0, |r| r.values().sum()));
        }
        if row.record.step > 0 {
            for (out, v) in t.stage_ns.iter_mut().zip(stage_values(row)) {
                *out = v.map_or(0, |v| sat(v.max(1)));
            }
        }
        t.header.answers_ns = row.times.state_sent;
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_dead_or_stopped_process_is_the_cause_even_with_rejected_frames() {
        for rejected in [false, true] {
            assert_eq!(Missing::cause(None, rejected), Missing::Dead);
            assert_eq!(
                Missing::cause(Some(ProcState::Stopped), rejected),
                Missing::Stopped
            );
        }
    }

    #[test]
    fn a_live_process_missed_its_deadline_or_sent_only_rejected_frames() {
        let live = Some(ProcState::Running);
        assert_eq!(Missing::cause(live, true), Missing::Malformed);
        assert_eq!(Missing::cause(live, false), Missing::Deadline);
        let names: Vec<_> = [
            Missing::Dead,
            Missing::Stopped,
            Missing::Malformed,
            Missing::Deadline,
        ]
        .map(Missing::name)
        .to_vec();
        assert_eq!(names, ["dead", "stopped", "malformed", "deadline"]);
    }
}
