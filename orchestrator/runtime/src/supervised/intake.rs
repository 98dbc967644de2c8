//! Frame intake: the environment's states and the agents' answers taken off their ports and
//! validated (rejections counted by reason), and the resume check of a restarted environment.

use super::*;

impl Core {
    /// A frame that is never used: counted by reason, an event in the run file and the log.
    pub(super) fn reject(&mut self, role: Role, r: Reason, frame_step: u64) {
        *self
            .ledger
            .report
            .inputs
            .malformed
            .entry(role.name().into())
            .or_default()
            .entry(r.name().into())
            .or_insert(0) += 1;
        if let Some(i) = role.agent_index() {
            self.ledger.malformed[i] += 1;
            if let Some(c) = self.collect.as_mut() {
                c.malformed |= 1 << i;
            }
        }
        tracing::warn!(role = %role, step = self.step, reason = %r, "malformed frame treated as missing");
        self.event(
            Some(role),
            EventKind::Malformed { reason: r },
            format!("{}: frame of step {frame_step}", r.name()),
        );
    }

    pub(super) fn take<F: Frame, T>(
        &mut self,
        role: Role,
        f: &F,
        parse: impl Fn(&F, u64) -> Result<T, FrameError>,
    ) -> Option<T> {
        let expect = Expect {
            step: self.step,
            not_before_ns: self.pacing.prev_action_ns,
            now_ns: now_ns(),
        };
        let v = match parse(f, self.run_id) {
            Ok(v) => v,
            Err(e) => {
                self.reject(role, e.into(), f.header().step);
                return None;
            }
        };
        match check_timing(f.header(), &expect) {
            Ok(Timing::Current) => Some(v),
            Ok(Timing::Late) => {
                self.ledger.report.inputs.late_frames += 1;
                // History after a (re)start repeats the last answer: only a frame of the step
                // just decided is an answer that came too late.
                if f.header().step + 1 == self.step {
                    if let Some(i) = role.agent_index() {
                        self.ledger.late[i] += 1;
                    }
                    self.event(
                        Some(role),
                        EventKind::Late,
                        format!("answer to step {}", f.header().step),
                    );
                }
                None
            }
            Err(r) => {
                self.reject(role, r, f.header().step);
                None
            }
        }
    }

    pub(super) fn store(&mut self, idx: usize, a: Answer, hdr: FrameHeader) {
        let role = AGENTS[idx];
        let Some(c) = self.collect.as_mut() else {
            return;
        };
        if c.got[idx].is_some() {
            return;
        }
        let now = now_ns();
        c.got[idx] = Some(a);
        c.hdr[idx] = hdr;
        c.t_in[idx] = now;
        let Some(rs) = self.procs.roles.get_mut(&role) else {
            return;
        };
        rs.stopped = false;
        if rs.awaiting_back {
            rs.awaiting_back = false;
            let down = rs.supervisor.on_back(now);
            let from_cont = rs.resumed_ns.take().map(|t| now.saturating_sub(t));
            let back = from_cont.or(down);
            if let (Some(i), Some(b)) = (rs.open_fault.take(), back) {
                self.ledger.report.faults[i].back_in_loop_us = Some(b as f64 / 1_000.0);
            }
            self.event(
                Some(role),
                EventKind::BackInLoop,
                back.map_or("first answer".into(), |b| {
                    format!("{} us after going down", b / 1_000)
                }),
            );
        }
    }

    pub(super) fn drain_agents(&mut self, p: &Ports<'_>) -> Result<(), RunError> {
        let mut hs = std::mem::take(&mut self.bufs.human);
        p.human.drain(|f| hs.push(f))?;
        for f in hs.drain(..) {
            if let Some(v) = self.take(Role::Human, &f, |f, id| f.output(id)) {
                self.store(0, Answer::Human(v), f.header);
            }
        }
        self.bufs.human = hs;
        let mut ts = std::mem::take(&mut self.bufs.td3);
        p.td3.drain(|f| ts.push(f))?;
        for f in ts.drain(..) {
            if let Some(v) = self.take(Role::Td3, &f, |f, id| f.output(id)) {
                self.store(1, Answer::Td3(v), f.header);
            }
        }
        self.bufs.td3 = ts;
        let mut bs = std::mem::take(&mut self.bufs.blocker);
        p.blocker.drain(|f| bs.push(f))?;
        for f in bs.drain(..) {
            if let Some(v) = self.take(Role::Blocker, &f, |f, id| f.output(id)) {
                self.store(2, Answer::Blocker(v), f.header);
            }
        }
        self.bufs.blocker = bs;
        Ok(())
    }

    /// Take the environment's states: the one of the current step, or replay frames of a
    /// restarted environment.
    pub(super) fn drain_state(&mut self, p: &Ports<'_>) -> Result<(), RunError> {
        let mut frames = std::mem::take(&mut self.bufs.state);
        p.state.drain(|f| frames.push((f, now_ns())))?;
        let r = self.take_states(p, &frames);
        frames.clear();
        self.bufs.state = frames;
        r
    }

    pub(super) fn take_states(
        &mut self,
        p: &Ports<'_>,
        frames: &[(StateFrame, u64)],
    ) -> Result<(), RunError> {
        for &(f, rx) in frames {
            let full = match f.full_state(self.run_id) {
                Ok(full) => full,
                Err(e) => {
                    self.reject(Role::Env, Reason::from(e), f.header.step);
                    continue;
                }
            };
            let k = f.header.step;
            let target = self.resume.executed.len();
            if let Some(sent) = self.resume.replay_sent {
                if k < target {
                    // Fast-forward: the restarted environment re-executes step k as decided.
                    if k >= sent {
                        let code = self.resume.executed.get(k)?.ok_or_else(|| {
                            RunError::Stalled(format!("the move log has no step {k}"))
                        })?;
                        self.send_replayed(p, k, code, (&f, rx))?;
                        self.resume.replay_sent = Some(k + 1);
                        self.ledger.report.recovery.env_replayed_steps += 1;
                    }
                    continue;
                }
                if k == target {
                    self.resume.replay_sent = None;
                    // The dead environment may have died before publishing this step (its
                    // action was decided but never executed): then there is nothing to compare.
                    let same = self
                        .resume
                        .last_state
                        .filter(|old| old.header.step == k)
                        .is_none_or(|old| same_state(&old, &f));
                    if !same {
                        self.ledger.report.recovery.env_resume_mismatches += 1;
                        tracing::warn!(old = ?self.resume.last_state, new = ?f, "resumed state differs");
                    }
                    self.event(
                        Some(Role::Env),
                        EventKind::EnvResumed { same },
                        format!(
                            "at step {k}, state {} the last published",
                            if same { "equals" } else { "DIFFERS from" }
                        ),
                    );
                    if let Some(rs) = self.procs.roles.get_mut(&Role::Env) {
                        if rs.awaiting_back {
                            rs.awaiting_back = false;
                            let down = rs.supervisor.on_back(rx);
                            if let (Some(i), Some(b)) = (rs.open_fault.take(), down) {
                                self.ledger.report.faults[i].back_in_loop_us =
                                    Some(b as f64 / 1_000.0);
                            }
                        }
                    }
                    if self.collect.is_some() {
                        // Already collecting this step: the agents' answers to the old,
                        // identical state stay valid.
                        continue;
                    }
                }
            }
            if k < self.step {
                // The history sample of a state we already used, or a duplicate.
                if k + 1 == self.step
                    && self
                        .resume
                        .last_state
                        .is_some_and(|s| s.header.sent_ns == f.header.sent_ns)
                {
                    continue;
                }
                self.ledger.decided_twice += 1;
                continue;
            }
            if k > self.step {
                self.ledger.report.recovery.lost_steps += k - self.step;
                self.event(
                    Some(Role::Env),
                    EventKind::StepsLost,
                    format!("state of step {k} while at step {}", self.step),
                );
                continue;
            }
            if self.collect.is_none() {
                if let Some(mut row) = self.sinks.pending.take() {
                    row.record.info = StepInfo::from_events(f.reward, f.events);
                    row.times.env_recv = f.header.received_ns;
                    row.times.next_state_sent = f.header.sent_ns;
                    self.complete(p, row)?;
                }
                if let Some(rs) = self.procs.roles.get_mut(&Role::Env) {
                    if rs.awaiting_back && self.step == 0 {
                        rs.awaiting_back = false;
                    }
                }
                let deadline_ns = match (self.step, self.spec.timing.paced_deadline_ns) {
                    (0, _) => rx + self.spec.timing.startup_timeout_ms * 1_000_000,
                    (_, Some(d)) if self.period_ns().is_some() => {
                        f.header.sent_ns.saturating_add(d)
                    }
                    _ => rx + self.spec.faults.input_timeout_ms * 1_000_000,
                };
                self.resume.last_state = Some(f);
                self.collect = Some(Collect {
                    state: f,
                    full,
                    state_rx_ns: rx,
                    deadline_ns,
                    got: [None; 3],
                    hdr: [FrameHeader::default(); 3],
                    t_in: [0; 3],
                    malformed: 0,
                });
                self.resume.stall_since = rx;
            }
        }
        Ok(())
    }

    /// Whether agent `idx` can still answer this step (a live, unstopped process).
    pub(super) fn waitable(&mut self, idx: usize) -> bool {
        let role = AGENTS[idx];
        let Some(pid) = self.procs.liveness.pid(role) else {
            return false;
        };
        let stopped = self.procs.roles.get(&role).is_some_and(|r| r.stopped);
        !(stopped && liveness::proc_state(pid) == ProcState::Stopped)
    }
}

/// Whether two state frames describe the same world (timestamps aside).
pub(super) fn same_state(a: &StateFrame, b: &StateFrame) -> bool {
    a.header.step == b.header.step
        && (a.player_x, a.player_y, a.target_x, a.target_y, a.size)
            == (b.player_x, b.player_y, b.target_x, b.target_y, b.size)
        && (a.has_invisible, a.invisible_x, a.invisible_y)
            == (b.has_invisible, b.invisible_x, b.invisible_y)
        && a.episode == b.episode
        && a.events == b.events
        && a.reward.to_bits() == b.reward.to_bits()
}
