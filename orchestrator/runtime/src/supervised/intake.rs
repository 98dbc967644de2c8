//! Frame intake: the environment's states and the agents' answers taken off their ports and
//! validated (rejections counted by reason and sender: rejection.rs), and the resume check of a
//! restarted environment.

use super::rejection::{self, SenderPid};
use super::resume::FastForward;
use super::spec::RunError;
use super::{Answer, Collect, Ports, StepLoop, AGENTS};
use crate::liveness::ProcState;
use copilot_env::StepInfo;
use copilot_ipc::{now_ns, Channel, Origin, Receiver};
use copilot_protocol::frames::{FrameError, FrameHeader, Role, StateFrame};
use copilot_protocol::validate::{check_timing, Expect, Reason, Timing};
use copilot_runfile::recorder::EventKind;

/// The orchestrator's verdict on the stamps of an answer taken at `now_ns` while collecting
/// `step`, whose previous action was first sent at `prev_action_ns` (the run's start at step
/// 0): the one rule, [`check_timing`], with `prev` as the orchestrator knows it. Public so that
/// the conformance suite's tests can hold it to the same verdicts.
pub fn answer_timing(
    h: &FrameHeader,
    step: u64,
    prev_action_ns: u64,
    now_ns: u64,
) -> Result<Timing, Reason> {
    let expect = Expect {
        step,
        not_before_ns: prev_action_ns,
        now_ns,
    };
    check_timing(h, &expect)
}

impl StepLoop {
    /// The process that published `origin` on `rx` (looked up once per publisher).
    fn sender_of<F: Channel>(&mut self, origin: Origin, rx: &Receiver<F>) -> SenderPid {
        self.senders.pid(origin, |o| rx.sender_pid(o))
    }

    /// A frame that is never used: counted by reason and sender, in the run file's next
    /// `rejected` event. Only the agent's own answer to this step (its process, this run, this
    /// step) makes the agent missing at once; any other frame (another run's, another step's,
    /// another process's) leaves the wait for the real answer as it was.
    pub(super) fn reject<F: Channel>(
        &mut self,
        role: Role,
        r: Reason,
        h: &FrameHeader,
        origin: Origin,
        rx: &Receiver<F>,
    ) {
        let sender = self.sender_of(origin, rx);
        self.ledger.rejected(role, r, sender);
        self.rejections.add(role, r, sender, h.step);
        let Some(i) = role.agent_index() else {
            return;
        };
        if !rejection::own_answer(sender, self.procs.pid(role), h, self.run_id, self.step) {
            return;
        }
        let Some(c) = self.collect.as_mut() else {
            return;
        };
        if c.malformed & (1 << i) != 0 {
            return;
        }
        c.malformed |= 1 << i;
        tracing::warn!(role = %role, step = self.step, reason = %r, "malformed answer treated as missing");
        self.event(
            Some(role),
            EventKind::Malformed { reason: r },
            format!("{}: its answer to step {}", r.name(), h.step),
        );
    }

    /// The rejections summed since the last call, as events (one per role, reason and sender):
    /// written once per step, so that a flood of foreign frames is not a flood of events.
    pub(super) fn flush_rejections(&mut self) {
        if self.rejections.is_empty() {
            return;
        }
        for r in self.rejections.take() {
            tracing::warn!(role = %r.role, step = self.step, reason = %r.reason, sender = ?r.sender, frames = r.frames, "frames rejected");
            self.event(
                Some(r.role),
                EventKind::Rejected {
                    reason: r.reason,
                    sender: r.sender.unwrap_or(0),
                    frames: r.frames,
                },
                r.detail(),
            );
        }
    }

    pub(super) fn take<F: Channel, T>(
        &mut self,
        role: Role,
        (f, origin): (&F, Origin),
        rx: &Receiver<F>,
        parse: impl Fn(&F, u64) -> Result<T, FrameError>,
    ) -> Option<T> {
        let v = match parse(f, self.run_id) {
            Ok(v) => v,
            Err(e) => {
                self.reject(role, e.into(), f.header(), origin, rx);
                return None;
            }
        };
        match answer_timing(f.header(), self.step, self.pacing.not_before_ns(), now_ns()) {
            Ok(Timing::Current) => Some(v),
            Ok(Timing::Late) => {
                // An old frame of another process is no late answer of the agent's (an agent
                // started by someone else has no known process: its frames are its own).
                let own = match self.procs.pid(role) {
                    None => true,
                    Some(pid) => self
                        .sender_of(origin, rx)
                        .is_some_and(|s| i64::from(s) == i64::from(pid)),
                };
                if own {
                    // Late or not, the process is in its loop.
                    self.procs.seen(role);
                }
                if self.ledger.late(role, f.header().step, self.step, own) {
                    self.event(
                        Some(role),
                        EventKind::Late,
                        format!("answer to step {}", f.header().step),
                    );
                }
                None
            }
            Err(r) => {
                self.reject(role, r, f.header(), origin, rx);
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
        if let Some(back) = self.procs.answered(role, now) {
            self.back_in_loop(role, back);
        }
    }

    pub(super) fn drain_agents(&mut self, p: &Ports<'_>) -> Result<(), RunError> {
        let mut hs = std::mem::take(&mut self.bufs.human);
        p.human.drain_from(|f, o| hs.push((f, o)))?;
        for (f, o) in hs.drain(..) {
            if let Some(v) = self.take(Role::Human, (&f, o), p.human, |f, id| f.output(id)) {
                let first = self.collect.as_ref().is_some_and(|c| c.got[0].is_none());
                self.store(0, Answer::Human(v), f.header);
                if let (true, Some(c)) = (first, self.collect.as_mut()) {
                    c.human_source_ns = f.source_ns;
                }
            }
        }
        self.bufs.human = hs;
        let mut ts = std::mem::take(&mut self.bufs.td3);
        p.td3.drain_from(|f, o| ts.push((f, o)))?;
        for (f, o) in ts.drain(..) {
            if let Some(v) = self.take(Role::Td3, (&f, o), p.td3, |f, id| f.output(id)) {
                self.store(1, Answer::Td3(v), f.header);
            }
        }
        self.bufs.td3 = ts;
        let mut bs = std::mem::take(&mut self.bufs.blocker);
        p.blocker.drain_from(|f, o| bs.push((f, o)))?;
        for (f, o) in bs.drain(..) {
            if let Some(v) = self.take(Role::Blocker, (&f, o), p.blocker, |f, id| f.output(id)) {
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
        p.snapshot.drain_from(|f, o| newest = Some((f, o)))?;
        if let Some((f, o)) = newest {
            match f.snapshot(self.run_id) {
                // A snapshot can only be of a step the run has reached.
                Ok(s) => {
                    if !self.resume.snapshot(s) {
                        self.reject(Role::Env, Reason::WrongStep, &f.header, o, p.snapshot);
                    }
                }
                Err(e) => self.reject(Role::Env, e.into(), &f.header, o, p.snapshot),
            }
        }
        let mut frames = std::mem::take(&mut self.bufs.state);
        p.state.drain_from(|f, o| frames.push((f, now_ns(), o)))?;
        let r = self.take_states(p, &frames);
        frames.clear();
        self.bufs.state = frames;
        r
    }

    pub(super) fn take_states(
        &mut self,
        p: &Ports<'_>,
        frames: &[(StateFrame, u64, Origin)],
    ) -> Result<(), RunError> {
        for &(f, rx, origin) in frames {
            let full = match f.full_state(self.run_id) {
                Ok(full) => full,
                Err(e) => {
                    self.reject(Role::Env, Reason::from(e), &f.header, origin, p.state);
                    continue;
                }
            };
            let k = f.header.step;
            match self.resume.route(k) {
                None => {}
                Some(FastForward::Skip) => continue,
                Some(FastForward::Send) => {
                    // Fast-forward: the restarted environment re-executes step k as decided.
                    let code = self.resume.move_of(k)?.ok_or_else(|| {
                        RunError::Stalled(format!("the move log has no step {k}"))
                    })?;
                    self.send_forwarded(p, k, code, (&f, rx))?;
                    self.resume.forwarded(k);
                    self.ledger.env_forwarded();
                    continue;
                }
                Some(FastForward::Reached) => {
                    let same = self.resume.reached(&f);
                    if !same {
                        self.ledger.env_resume_mismatch();
                        tracing::warn!(old = ?self.resume.last_state(), new = ?f, "resumed state differs");
                    }
                    self.event(
                        Some(Role::Env),
                        EventKind::EnvResumed { same },
                        format!(
                            "at step {k}, state {} the last published",
                            if same { "equals" } else { "DIFFERS from" }
                        ),
                    );
                    if let Some(back) = self.procs.env_reached(rx) {
                        if let (Some(i), Some(b)) = (back.fault, back.after_ns) {
                            self.ledger.back_in_loop(i, b);
                        }
                    }
                    if self.collect.is_some() {
                        // Already collecting this step: the agents' answers to the old,
                        // identical state stay valid.
                        continue;
                    }
                }
            }
            let last = self.resume.last_state().map(|s| s.header.sent_ns);
            match classify_state(k, self.step, last, f.header.sent_ns) {
                StateRoute::Repeat => continue,
                StateRoute::Twice => {
                    self.ledger.decided_twice();
                    continue;
                }
                StateRoute::Ahead(n) => {
                    self.ledger.lost_steps(n);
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
                if let Some(mut row) = self.sinks.take_pending() {
                    row.record.info = StepInfo::from_events(f.reward, f.events);
                    row.times.env_recv = f.header.received_ns;
                    row.times.next_state_sent = f.header.sent_ns;
                    self.complete(p, row)?;
                }
                if self.step == 0 {
                    self.procs.env_started();
                }
                let deadline_ns = self.pacing.answer_deadline(
                    self.step,
                    f.header.sent_ns,
                    rx,
                    self.spec.timing.startup_timeout_ms,
                    self.spec.faults.input_timeout_ms,
                );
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
                    given_up: 0,
                });
                self.resume.use_state(f, rx);
            }
        }
        Ok(())
    }

    /// Whether agent `idx` can still answer this step: its own answer to it was not rejected (a
    /// malformed answer of the agent's process counts as missing at once, whatever the policy:
    /// the agent's answer to this state is that frame, and waiting would not change it; a
    /// rejected frame of anyone else changes nothing), and it is a live, unstopped
    /// process or a role the loop waits for (restart-and-wait).
    pub(super) fn waitable(&mut self, idx: usize) -> bool {
        let role = AGENTS[idx];
        if self
            .collect
            .as_ref()
            .is_some_and(|c| (c.malformed | c.given_up) & (1 << idx) != 0)
        {
            return false;
        }
        if self.waits_for(role) {
            return true;
        }
        if self.procs.pid(role).is_none() {
            return false;
        }
        // The process's state is only read for a role known to be stopped.
        !(self.procs.is_stopped(role) && self.procs.proc_state(role) == Some(ProcState::Stopped))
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
