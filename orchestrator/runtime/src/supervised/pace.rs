//! The loop's step timing ([`Pacing`]): the paced schedule anchored at step 0's decision, the
//! decided action kept for resends, and when the environment's silence counts from. The rules
//! are the pure functions of [`crate::pacing`]; this part holds the clock readings they need.

use crate::pacing::{self, AnswerWait, Paced, RESEND_NS};
use copilot_protocol::frames::ActionFrame;

/// Step timing: the paced schedule and the resends of an unanswered action.
pub(super) struct Pacing {
    /// The step period (`None`: lockstep).
    period_ns: Option<u64>,
    /// Paced: each agent's deadline after the state was published.
    deadline_ns: Option<u64>,
    /// Paced: the monotonic time of step 0's decision; step `s` is scheduled `s` periods later.
    anchor_ns: u64,
    /// The last decided action, re-sent while the environment does not answer it.
    last_action: Option<ActionFrame>,
    /// The last send of that action (its first send or a resend).
    last_send_ns: u64,
    resends: u64,
    /// The first send of the last decided action.
    prev_action_ns: u64,
}

impl Pacing {
    /// The timing of a run started at `t0`, paced by `paced` (lockstep: `None`).
    pub(super) fn new(paced: Option<Paced>, t0: u64) -> Pacing {
        Pacing {
            period_ns: paced.and_then(|p| p.period_ns()),
            deadline_ns: paced.and_then(|p| p.deadline_ns),
            anchor_ns: t0,
            last_action: None,
            last_send_ns: t0,
            resends: 0,
            prev_action_ns: t0,
        }
    }

    /// The step period (`None`: lockstep).
    pub(super) fn period_ns(&self) -> Option<u64> {
        self.period_ns
    }

    /// How many times an unanswered action was sent again.
    pub(super) fn resends(&self) -> u64 {
        self.resends
    }

    /// The first send of the last decided action: answers must not be older.
    pub(super) fn not_before_ns(&self) -> u64 {
        self.prev_action_ns
    }

    /// The paced release time of step `step`'s action (0: lockstep). Step 0's decision, at
    /// `now`, anchors the schedule.
    pub(super) fn release_at(&mut self, step: u64, now: u64) -> u64 {
        let Some(period) = self.period_ns else {
            return 0;
        };
        if step == 0 {
            self.anchor_ns = now;
        }
        pacing::release_at_ns(self.anchor_ns, period, step)
    }

    /// When step `step` was scheduled (0: lockstep, or step 0, which anchors the schedule).
    pub(super) fn scheduled(&self, step: u64) -> u64 {
        match self.period_ns {
            Some(period) if step > 0 => pacing::scheduled_ns(self.anchor_ns, period, step),
            _ => 0,
        }
    }

    /// The deadline of the answers to the state of `step` sent at `sent_ns`, received at
    /// `received_ns`.
    pub(super) fn answer_deadline(
        &self,
        step: u64,
        sent_ns: u64,
        received_ns: u64,
        startup_ms: u64,
        input_timeout_ms: u64,
    ) -> u64 {
        let wait = AnswerWait {
            startup_ms,
            paced_deadline_ns: self.deadline_ns,
            input_timeout_ms,
        };
        wait.deadline_ns(step, sent_ns, received_ns, self.period_ns.is_some())
    }

    /// How long the environment may be silent before a stop is looked for: the input timeout
    /// in lockstep, the period in a paced run.
    pub(super) fn env_deadline_ns(&self, input_timeout_ms: u64) -> u64 {
        self.period_ns
            .unwrap_or(input_timeout_ms.saturating_mul(1_000_000))
    }

    /// A decided action was first sent at `sent_ns`: it is re-sent while unanswered.
    pub(super) fn decided(&mut self, f: ActionFrame, sent_ns: u64) {
        self.last_action = Some(f);
        self.prev_action_ns = sent_ns;
        self.last_send_ns = sent_ns;
    }

    fn release_ns(&self) -> u64 {
        self.last_action.map_or(0, |a| a.release_at_ns)
    }

    /// From when the environment's silence counts: the last send of the action, or its release
    /// time when paced (the environment holds the next state until then).
    pub(super) fn silence_base_ns(&self) -> u64 {
        pacing::silence_base_ns(self.last_send_ns, self.release_ns())
    }

    /// From when a stop of the environment is looked for: the decided action's first send
    /// (resends do not make a stopped environment any less silent), or its release time.
    pub(super) fn stop_silence_base_ns(&self) -> u64 {
        pacing::silence_base_ns(self.prev_action_ns, self.release_ns())
    }

    /// When the unanswered action is sent again (`None`: there is none yet, at start-up).
    pub(super) fn resend_at_ns(&self) -> Option<u64> {
        pacing::resend_at_ns(self.last_action.is_some(), self.silence_base_ns())
    }

    /// The action to send again at `now`, when the environment has left it unanswered too
    /// long.
    pub(super) fn resend_due(&self, now: u64) -> Option<ActionFrame> {
        self.last_action
            .filter(|_| now.saturating_sub(self.silence_base_ns()) > RESEND_NS)
    }

    /// The action was sent again at `sent_ns`.
    pub(super) fn resent(&mut self, sent_ns: u64) {
        self.resends += 1;
        self.last_send_ns = sent_ns;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use copilot_protocol::frames::FrameHeader;

    fn action(release_at_ns: u64) -> ActionFrame {
        ActionFrame {
            header: FrameHeader::default(),
            executed: 0,
            layer: 0,
            authority: 0,
            vetoed: 0,
            unguarded: 0,
            scheme: 0,
            missing: 0,
            pad0: 0,
            release_at_ns,
        }
    }

    #[test]
    fn lockstep_has_no_schedule() {
        let mut p = Pacing::new(None, 100);
        assert_eq!(p.period_ns(), None);
        assert_eq!(p.release_at(0, 500), 0);
        assert_eq!(p.release_at(3, 500), 0);
        assert_eq!(p.scheduled(3), 0);
        assert_eq!(p.env_deadline_ns(30), 30_000_000);
        // Lockstep: the answers are due the input timeout after the state arrived.
        assert_eq!(p.answer_deadline(5, 10, 20, 1_000, 30), 20 + 30_000_000);
    }

    #[test]
    fn step_0s_decision_anchors_the_paced_schedule() {
        let paced = Paced {
            rate_hz: 1000.0,
            deadline_ns: Some(400_000),
        };
        let mut p = Pacing::new(Some(paced), 100);
        assert_eq!(p.period_ns(), Some(1_000_000));
        assert_eq!(p.release_at(0, 5_000), 5_000 + 1_000_000);
        assert_eq!(p.release_at(2, 9_999_999), 5_000 + 3_000_000);
        assert_eq!(p.scheduled(0), 0);
        assert_eq!(p.scheduled(2), 5_000 + 2_000_000);
        assert_eq!(p.env_deadline_ns(30), 1_000_000);
        // Paced: from the state's send time; step 0 waits for start-up.
        assert_eq!(p.answer_deadline(5, 10, 20, 1_000, 30), 400_010);
        assert_eq!(p.answer_deadline(0, 10, 20, 1_000, 30), 20 + 1_000_000_000);
        // A paced run without a deadline awaits the answers as in lockstep.
        let p = Pacing::new(Some(Paced::at_rate(1000.0)), 0);
        assert_eq!(p.answer_deadline(5, 10, 20, 1_000, 30), 20 + 30_000_000);
    }

    #[test]
    fn an_unanswered_action_is_resent_and_the_stop_check_counts_from_its_first_send() {
        let mut p = Pacing::new(None, 0);
        // Start-up: nothing to re-send.
        assert_eq!(p.resend_at_ns(), None);
        assert_eq!(p.resend_due(u64::MAX), None);
        p.decided(action(0), 1_000);
        assert_eq!(p.not_before_ns(), 1_000);
        assert_eq!(p.silence_base_ns(), 1_000);
        assert_eq!(p.resend_at_ns(), Some(1_000 + RESEND_NS + 1));
        assert_eq!(p.resend_due(1_000 + RESEND_NS), None);
        let a = p.resend_due(1_000 + RESEND_NS + 1).unwrap();
        p.resent(1_000 + RESEND_NS + 1);
        assert_eq!(a, action(0));
        assert_eq!(p.resends(), 1);
        assert_eq!(p.silence_base_ns(), 1_000 + RESEND_NS + 1);
        assert_eq!(p.stop_silence_base_ns(), 1_000);
        // Paced: the silence counts from the release time.
        p.decided(action(50_000_000), 2_000);
        assert_eq!(p.silence_base_ns(), 50_000_000);
        assert_eq!(p.stop_silence_base_ns(), 50_000_000);
        assert_eq!(p.resends(), 1);
    }
}
