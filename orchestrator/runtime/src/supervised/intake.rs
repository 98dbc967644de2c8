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
                let first = self.collect.as_ref().is_some_and(|c| c.got[0].is_none());
                self.store(0, Answer::Human(v), f.header);
                if let (true, Some(c)) = (first, self.collect.as_mut()) {
                    c.human_source_ns = f.source_ns;
                }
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

    /// Take the environment's states: the one of the current step, or the states of a
    /// restarted environment.
    pub(super) fn drain_state(&mut self, p: &Ports<'_>) -> Result<(), RunError> {
        // Only the newest snapshot is ever used: keep that one, check only it.
        let mut newest = None;
        p.snapshot.drain(|f| newest = Some(f))?;
        if let Some(f) = newest {
            match f.snapshot(self.run_id) {
                // A snapshot can only be of a step the run has reached.
                Ok(s) if s.step <= self.resume.executed.len() => self.resume.snapshot = Some(s),
                Ok(_) => self.reject(Role::Env, Reason::WrongStep, f.header.step),
                Err(e) => self.reject(Role::Env, e.into(), f.header.step),
            }
        }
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
            match forward_route(k, self.resume.forward_sent, self.resume.executed.len()) {
                None => {}
                Some(FastForward::Skip) => continue,
                Some(FastForward::Send) => {
                    // Fast-forward: the restarted environment re-executes step k as decided.
                    let code = self.resume.executed.get(k)?.ok_or_else(|| {
                        RunError::Stalled(format!("the move log has no step {k}"))
                    })?;
                    self.send_forwarded(p, k, code, (&f, rx))?;
                    self.resume.forward_sent = Some(k + 1);
                    self.ledger.report.recovery.env_forwarded_steps += 1;
                    continue;
                }
                Some(FastForward::Reached) => {
                    self.resume.forward_sent = None;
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
            let last = self.resume.last_state.map(|s| s.header.sent_ns);
            match classify_state(k, self.step, last, f.header.sent_ns) {
                StateRoute::Repeat => continue,
                StateRoute::Twice => {
                    self.ledger.decided_twice += 1;
                    continue;
                }
                StateRoute::Ahead(n) => {
                    self.ledger.report.recovery.lost_steps += n;
                    self.event(
                        Some(Role::Env),
                        EventKind::StepsLost,
                        format!("state of step {k} while at step {}", self.step),
                    );
                    continue;
                }
                StateRoute::Current => {}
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
                let wait = AnswerWait {
                    startup_ms: self.spec.timing.startup_timeout_ms,
                    paced_deadline_ns: self.spec.timing.paced_deadline_ns,
                    input_timeout_ms: self.spec.faults.input_timeout_ms,
                };
                let paced = self.period_ns().is_some();
                let deadline_ns = wait.deadline_ns(self.step, f.header.sent_ns, rx, paced);
                self.resume.last_state = Some(f);
                self.collect = Some(Collect {
                    state: f,
                    full,
                    state_rx_ns: rx,
                    deadline_ns,
                    got: [None; 3],
                    hdr: [FrameHeader::default(); 3],
                    human_source_ns: 0,
                    t_in: [0; 3],
                    malformed: 0,
                    held: false,
                });
                self.resume.stall_since = rx;
            }
        }
        Ok(())
    }

    /// Whether agent `idx` can still answer this step: it sent nothing malformed for it (a
    /// malformed answer counts as missing at once, whatever the policy: the agent's answer to
    /// this state is that frame, and waiting would not change it), and it is a live, unstopped
    /// process or a role the loop waits for (restart-and-wait).
    pub(super) fn waitable(&mut self, idx: usize) -> bool {
        let role = AGENTS[idx];
        if self
            .collect
            .as_ref()
            .is_some_and(|c| c.malformed & (1 << idx) != 0)
        {
            return false;
        }
        if self.waits_for(role) {
            return true;
        }
        let Some(pid) = self.procs.liveness.pid(role) else {
            return false;
        };
        let stopped = self.procs.roles.get(&role).is_some_and(|r| r.stopped);
        !(stopped && liveness::proc_state(pid) == ProcState::Stopped)
    }
}

/// What a state frame of step `k` is while a restarted environment is fast-forwarded
/// (`forward_sent`: the next step whose logged action is still to send; `logged`: how many
/// steps the move log holds, the step it is fast-forwarded to).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum FastForward {
    /// A fast-forwarded step whose action has not been sent: send it.
    Send,
    /// A fast-forwarded step whose action was sent already (its history sample): ignore it.
    Skip,
    /// The environment has reached the run's current step: compare, then use the state.
    Reached,
}

pub(super) fn forward_route(k: u64, forward_sent: Option<u64>, logged: u64) -> Option<FastForward> {
    let sent = forward_sent?;
    match k.cmp(&logged) {
        std::cmp::Ordering::Less if k >= sent => Some(FastForward::Send),
        std::cmp::Ordering::Less => Some(FastForward::Skip),
        std::cmp::Ordering::Equal => Some(FastForward::Reached),
        std::cmp::Ordering::Greater => None,
    }
}

/// What a state of step `k` is to the loop at `step`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum StateRoute {
    /// The history sample of the state the last step used (same send time): ignore it.
    Repeat,
    /// A second state of a step already decided: the environment executed a step twice.
    Twice,
    /// A state this many steps ahead: those steps were lost.
    Ahead(u64),
    /// The state of the current step.
    Current,
}

/// `last_sent_ns`: the send time of the last state the loop used.
pub(super) fn classify_state(
    k: u64,
    step: u64,
    last_sent_ns: Option<u64>,
    sent_ns: u64,
) -> StateRoute {
    if k < step {
        if k + 1 == step && last_sent_ns == Some(sent_ns) {
            return StateRoute::Repeat;
        }
        return StateRoute::Twice;
    }
    if k > step {
        return StateRoute::Ahead(k - step);
    }
    StateRoute::Current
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

#[cfg(test)]
mod tests {
    use super::*;
    use copilot_protocol::geometry::{Observation, Pos};

    #[test]
    fn a_restarted_environment_is_fast_forwarded_up_to_the_logged_steps() {
        // No fast-forward in progress: nothing to say.
        assert_eq!(forward_route(3, None, 5), None);
        // Steps 0..5 logged, 2 already sent: 2, 3, 4 are sent, 0 and 1 are repeats.
        assert_eq!(forward_route(0, Some(2), 5), Some(FastForward::Skip));
        assert_eq!(forward_route(1, Some(2), 5), Some(FastForward::Skip));
        assert_eq!(forward_route(2, Some(2), 5), Some(FastForward::Send));
        assert_eq!(forward_route(4, Some(2), 5), Some(FastForward::Send));
        // Step 5 is the run's current step: reached.
        assert_eq!(forward_route(5, Some(5), 5), Some(FastForward::Reached));
        assert_eq!(forward_route(6, Some(5), 5), None);
    }

    #[test]
    fn states_are_current_repeated_twice_or_ahead() {
        assert_eq!(classify_state(4, 4, Some(9), 11), StateRoute::Current);
        // The history sample of the state step 3 used.
        assert_eq!(classify_state(3, 4, Some(9), 9), StateRoute::Repeat);
        // Another state of step 3: executed twice.
        assert_eq!(classify_state(3, 4, Some(9), 10), StateRoute::Twice);
        assert_eq!(classify_state(1, 4, Some(9), 9), StateRoute::Twice);
        assert_eq!(classify_state(7, 4, None, 1), StateRoute::Ahead(3));
    }

    #[test]
    fn the_same_world_whatever_the_clocks() {
        let full = FullState {
            obs: Observation {
                player: Pos::new(1, 2),
                target: Pos::new(3, 4),
                size: 16,
            },
            invisible: None,
        };
        let a = StateFrame::new(7, 5, &full, 1.0, 0, 2);
        let mut b = a;
        b.header.sent_ns = 99;
        b.header.received_ns = 98;
        assert!(same_state(&a, &b));
        let mut c = a;
        c.reward = f32::from_bits(a.reward.to_bits() + 1);
        assert!(!same_state(&a, &c));
        let mut d = a;
        d.player_x += 1;
        assert!(!same_state(&a, &d));
        let moved = StateFrame::new(7, 6, &full, 1.0, 0, 2);
        assert!(!same_state(&a, &moved));
    }
}
