//! Deciding and publishing: the decision of a step from the answers taken, the action frame and
//! its resends, and the step's completion into the counters, recorder and telemetry.

use super::*;
use copilot_protocol::frames::{role_state, TELEMETRY_STAGES};
use copilot_runfile::latency::{stage_values, STAGES};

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

impl Core {
    /// The kernel that decides this run's steps.
    pub(super) fn kernel(&self) -> Kernel {
        Kernel {
            run_id: self.run_id,
            scheme: self.spec.scheme,
            tree: self.spec.tree,
        }
    }

    /// The paced release time of step `step`'s action (0: lockstep). Step 0's decision anchors
    /// the schedule.
    fn release_at(&mut self, step: u64) -> u64 {
        let Some(period) = self.period_ns() else {
            return 0;
        };
        if step == 0 {
            self.pacing.anchor_ns = now_ns();
        }
        pacing::release_at_ns(self.pacing.anchor_ns, period, step)
    }

    /// Publish a decided action (kept for resends) and return its send time.
    fn publish_decided(&mut self, p: &Ports<'_>, f: ActionFrame) -> Result<u64, RunError> {
        self.pacing.last_action = Some(f);
        Ok(p.action.send(f)?)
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

    pub(super) fn finish_step(&mut self, p: &Ports<'_>) -> Result<(), RunError> {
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
            let why = Missing::cause(
                self.procs.liveness.pid(role).map(liveness::proc_state),
                c.malformed & (1 << i) != 0,
            );
            if why == Missing::Stopped {
                let first = self.procs.roles.get(&role).is_some_and(|r| !r.stopped);
                if let Some(r) = self.procs.roles.get_mut(&role) {
                    r.stopped = true;
                }
                if first {
                    self.detected(role, now, "deadline (process stopped)");
                    self.event(
                        Some(role),
                        EventKind::Unresponsive,
                        "missed its deadline: stopped".into(),
                    );
                }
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
                self.ledger.misses[i] += 1;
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
        let release_at_ns = self.release_at(step);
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
        let desc = why_all.join(",");
        if missing != 0 {
            self.ledger.report.inputs.degraded_steps += 1;
            for w in &why_all {
                *self
                    .ledger
                    .report
                    .inputs
                    .degraded_by
                    .entry(w.clone())
                    .or_insert(0) += 1;
            }
        }
        // One event per change of what is missing (not per degraded step): the run file
        // shows when each fallback began and ended.
        if let Some((kind, detail)) = fallback_change(&self.ledger.missing_desc, &desc, missing, &d)
        {
            self.event(None, kind, detail);
            self.ledger.missing_desc = desc;
        }
        if d.executed.is_none() {
            self.ledger.report.inputs.halted_steps += 1;
        }
        if d.unguarded {
            self.ledger.report.inputs.unguarded_steps += 1;
        }
        let code = decided.action.executed;
        let sent = self.publish_decided(p, decided.action)?;
        self.pacing.prev_action_ns = sent;
        self.pacing.last_send_ns = sent;
        self.resume.executed.push(code);
        if step == 0 && missing == 0 {
            self.event(None, EventKind::Ready, "every role answered step 0".into());
        }
        let mut times = StepTimes {
            state_sent: c.state.header.sent_ns,
            state_in: c.state_rx_ns,
            decide_ns,
            action_sent: sent,
            human_source_ns: u64::from(c.human_source_ns),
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
        if let (Some(period), true) = (self.period_ns(), step > 0) {
            times.scheduled = pacing::scheduled_ns(self.pacing.anchor_ns, period, step);
        }
        let malformed = malformed_why;
        self.sinks.pending = Some(StepRow {
            record: decided.record,
            times,
            missed: missing & !malformed,
            malformed,
        });
        self.step += 1;
        self.ledger.report.steps_done = self.step;
        if let Some(e) = self.sinks.rec_err.take() {
            return Err(e.into());
        }
        Ok(())
    }

    /// A step whose next state arrived: score it, record it, publish the telemetry.
    pub(super) fn complete(&mut self, p: &Ports<'_>, row: StepRow) -> Result<(), RunError> {
        let m = &mut self.ledger.report.metrics;
        m.add(&row.record.decision, &row.record.info);
        self.sinks.latency.add(&row);
        if let Some(rec) = self.sinks.rec.as_mut() {
            rec.step(row)?;
        }
        if let Some(v) = self.sinks.records.as_mut() {
            v.push(row.record);
        }
        let t = self.telemetry(&row);
        p.telemetry.send(t)?;
        Ok(())
    }

    /// The telemetry of a completed step: the running totals, every role process's state and
    /// the step's latency per stage (the latency table's stages; none at step 0).
    fn telemetry(&self, row: &StepRow) -> TelemetryFrame {
        let sat = |v: u64| u32::try_from(v).unwrap_or(u32::MAX);
        let m = &self.ledger.report.metrics;
        let inputs = &self.ledger.report.inputs;
        let mut t = TelemetryFrame::new(self.run_id, row.record.step);
        t.visible = m.visible;
        t.invisible = m.invisible;
        t.fails = m.fails;
        t.blocks = m.blocks;
        t.closer = m.closer;
        t.halts = m.halts;
        t.reward = m.reward;
        t.e2e_ns = row.times.env_recv.saturating_sub(row.times.state_sent);
        t.misses = self.ledger.misses.map(sat);
        t.steps_requested = self.spec.steps;
        t.degraded = inputs.degraded_steps;
        t.scheme = self.spec.scheme.code();
        for (i, role) in TelemetryFrame::ROLES.into_iter().enumerate() {
            t.role_state[i] = if !self.spec.commands.contains_key(&role) {
                role_state::ABSENT
            } else if self.procs.roles.get(&role).is_some_and(|r| r.stopped) {
                role_state::STOPPED
            } else if self.procs.liveness.is_watched(role) {
                role_state::ALIVE
            } else {
                role_state::DOWN
            };
            let name = role.name();
            let recovery = &self.ledger.report.recovery;
            t.restarts[i] = recovery.restarts.get(name).copied().unwrap_or(0);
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

    pub(super) fn period_ns(&self) -> Option<u64> {
        pacing::period_ns(self.spec.timing.rate_hz)
    }
}

/// The event of a change in what is missing (`prev` -> `now`, each `role:why,...`, empty:
/// nothing): a fallback that begins or changes, or the recovery; `None` when nothing changed.
pub(super) fn fallback_change(
    prev: &str,
    now: &str,
    missing: u8,
    d: &Decision,
) -> Option<(EventKind, String)> {
    if prev == now {
        return None;
    }
    if missing == 0 {
        return Some((EventKind::Recovered, "every agent answered again".into()));
    }
    let detail = format!(
        "missing {now}: layer {}, authority {}{}",
        d.layer.name(),
        d.authority.name(),
        if d.unguarded { ", unguarded" } else { "" }
    );
    let kind = EventKind::Fallback {
        missing,
        halted: d.executed.is_none(),
        unguarded: d.unguarded,
    };
    Some((kind, detail))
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

    #[test]
    fn one_event_per_change_of_what_is_missing() {
        let inputs = StepInputs {
            human: None,
            td3: None,
            blocker: None,
        };
        let d = copilot_core::decide(Scheme::ALL[0], &TreeConfig::default(), &inputs);
        assert_eq!(fallback_change("", "", 0, &d), None);
        assert_eq!(fallback_change("td3:dead", "td3:dead", 0b010, &d), None);
        let (kind, detail) = fallback_change("", "td3:dead", 0b010, &d).unwrap();
        assert_eq!(
            kind,
            EventKind::Fallback {
                missing: 0b010,
                halted: d.executed.is_none(),
                unguarded: d.unguarded,
            }
        );
        assert!(detail.starts_with("missing td3:dead: layer "), "{detail}");
        let (kind, _) = fallback_change("td3:dead", "td3:dead,blocker:stopped", 0b110, &d).unwrap();
        assert!(matches!(kind, EventKind::Fallback { missing: 0b110, .. }));
        let (kind, detail) = fallback_change("td3:dead", "", 0, &d).unwrap();
        assert_eq!(kind, EventKind::Recovered);
        assert_eq!(detail, "every agent answered again");
    }
}
