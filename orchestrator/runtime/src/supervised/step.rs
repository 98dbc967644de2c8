//! Deciding and publishing: the decision of a step from the answers taken, the action frame and
//! its resends, and the step's completion into the counters, recorder and telemetry.

use super::*;

impl Core {
    pub(super) fn send_action(
        &mut self,
        p: &Ports<'_>,
        step: u64,
        executed: u8,
        d: Option<&Decision>,
        missing: u8,
        (state, rx_ns): (&StateFrame, u64),
    ) -> Result<u64, RunError> {
        let mut h = FrameHeader::new(Role::Orchestrator, FrameKind::Action, self.run_id, step);
        h.answers_ns = state.header.sent_ns;
        h.received_ns = rx_ns;
        let release_at_ns = match (self.period_ns(), d) {
            (Some(period), Some(_)) => {
                if step == 0 {
                    self.anchor_ns = now_ns();
                }
                self.anchor_ns
                    .saturating_add(period.saturating_mul(step + 1))
            }
            _ => 0,
        };
        let f = ActionFrame {
            header: h,
            executed,
            layer: d.map_or(0, |d| d.layer as u8),
            authority: d.map_or(0, |d| d.authority as u8),
            vetoed: d.map_or(0, |d| u8::from(d.vetoed)),
            unguarded: d.map_or(0, |d| u8::from(d.unguarded)),
            scheme: self.spec.scheme.code(),
            missing,
            pad0: 0,
            release_at_ns,
        };
        if d.is_some() {
            self.last_action = Some(f);
        }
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
        let mut why_missing = c.why_missing.clone();
        for (i, slot) in c.got.iter().enumerate() {
            if slot.is_some() {
                continue;
            }
            missing |= 1 << i;
            let role = AGENTS[i];
            let why = match why_missing[i].take() {
                Some(w) => w,
                // A dead or stopped process is the cause even when forged frames arrived in
                // its name; a live one that sent only malformed frames is "malformed".
                None => match self.liveness.pid(role) {
                    None => "dead".to_string(),
                    Some(pid) if liveness::proc_state(pid) == ProcState::Stopped => {
                        "stopped".to_string()
                    }
                    Some(_) if c.malformed & (1 << i) != 0 => "malformed".to_string(),
                    Some(_) => "deadline".to_string(),
                },
            };
            if why == "stopped" {
                let first = self.roles.get(&role).is_some_and(|r| !r.stopped);
                if let Some(r) = self.roles.get_mut(&role) {
                    r.stopped = true;
                }
                if first {
                    if let Some(fi) = self.fault_of(role) {
                        let f = &mut self.report.faults[fi];
                        if f.detection_us.is_none() {
                            f.detection_us =
                                Some(now.saturating_sub(f.injected_ns) as f64 / 1_000.0);
                            f.how_detected = "deadline (process stopped)".into();
                        }
                    }
                    self.event(
                        Some(role),
                        EventKind::Unresponsive,
                        "missed its deadline: stopped".into(),
                    );
                }
            }
            if why == "deadline" {
                self.event(
                    Some(role),
                    EventKind::DeadlineMiss,
                    format!(
                        "no answer within {} us of the state",
                        c.deadline_ns.saturating_sub(c.state_rx_ns) / 1_000
                    ),
                );
            }
            if why == "malformed" {
                malformed_why |= 1 << i;
            } else {
                self.misses[i] += 1;
            }
            why_all.push(format!("{role}:{why}"));
        }
        if self.step == 0 && self.spec.strict_start && missing != 0 {
            let names: Vec<&str> = (0..3)
                .filter(|i| missing & (1 << i) != 0)
                .map(|i| AGENTS[i].name())
                .collect();
            return Err(RunError::Startup(format!(
                "no answer to the first state from: {} within {} ms ({}; check their command lines in the launch file and their stderr)",
                names.join(", "),
                self.spec.startup_timeout_ms,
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
        let t_decide = now_ns();
        let d = decide(self.spec.scheme, &self.spec.tree, &inputs);
        let decide_ns = now_ns().saturating_sub(t_decide);
        let desc = why_all.join(",");
        if missing != 0 {
            self.report.degraded_steps += 1;
            for w in &why_all {
                *self.report.degraded_by.entry(w.clone()).or_insert(0) += 1;
            }
        }
        // One event per change of what is missing (not per degraded step): the run file
        // shows when each fallback began and ended.
        if desc != self.missing_desc {
            if missing != 0 {
                let fallback = format!(
                    "missing {desc}: layer {}, authority {}{}",
                    d.layer.name(),
                    d.authority.name(),
                    if d.unguarded { ", unguarded" } else { "" }
                );
                let kind = EventKind::Fallback {
                    missing,
                    halted: d.executed.is_none(),
                    unguarded: d.unguarded,
                };
                self.event(None, kind, fallback);
            } else {
                self.event(
                    None,
                    EventKind::Recovered,
                    "every agent answered again".into(),
                );
            }
            self.missing_desc = desc;
        }
        if d.executed.is_none() {
            self.report.halted_steps += 1;
        }
        if d.unguarded {
            self.report.unguarded_steps += 1;
        }
        let code = ActionFrame::encode_move(d.executed);
        let step = self.step;
        let sent = self.send_action(p, step, code, Some(&d), missing, (&c.state, c.state_rx_ns))?;
        self.prev_action_ns = sent;
        self.last_send_ns = sent;
        self.executed.push(code);
        if step == 0 && missing == 0 {
            self.event(None, EventKind::Ready, "every role answered step 0".into());
        }
        let mut times = StepTimes {
            state_sent: c.state.header.sent_ns,
            state_in: c.state_rx_ns,
            decide_ns,
            action_sent: sent,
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
            times.scheduled = self.anchor_ns.saturating_add(period.saturating_mul(step));
        }
        let malformed = malformed_why;
        self.pending = Some(StepRow {
            record: StepRecord {
                step,
                state: c.full,
                inputs,
                decision: d,
                info: StepInfo::default(),
            },
            times,
            missed: missing & !malformed,
            malformed,
        });
        self.step += 1;
        self.report.steps_done = self.step;
        if let Some(e) = self.rec_err.take() {
            return Err(e.into());
        }
        Ok(())
    }

    /// A step whose next state arrived: score it, record it, publish the telemetry.
    pub(super) fn complete(&mut self, p: &Ports<'_>, row: StepRow) -> Result<(), RunError> {
        let m = &mut self.report.metrics;
        m.add(&row.record.decision, &row.record.info);
        self.latency.add(&row);
        if let Some(rec) = self.rec.as_mut() {
            rec.step(row)?;
        }
        if let Some(v) = self.records.as_mut() {
            v.push(row.record);
        }
        let m = &self.report.metrics;
        let mut t = TelemetryFrame {
            header: FrameHeader::new(
                Role::Orchestrator,
                FrameKind::Telemetry,
                self.run_id,
                row.record.step,
            ),
            visible: m.visible,
            invisible: m.invisible,
            fails: m.fails,
            blocks: m.blocks,
            closer: m.closer,
            halts: m.halts,
            reward: m.reward,
            e2e_ns: row.times.env_recv.saturating_sub(row.times.state_sent),
            misses: self.misses.map(|m| u32::try_from(m).unwrap_or(u32::MAX)),
            pad0: 0,
        };
        t.header.answers_ns = row.times.state_sent;
        p.telemetry.send(t)?;
        Ok(())
    }

    pub(super) fn period_ns(&self) -> Option<u64> {
        self.spec
            .rate_hz
            .filter(|hz| hz.is_finite() && *hz > 0.0)
            .map(|hz| (1e9 / hz).round() as u64)
    }
}
