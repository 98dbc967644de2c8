//! The loop's step timing ([`Pacing`]): the paced schedule anchored at step 0's decision and
//! kept by the late policy after a stall, the decided action kept for resends, and when the
//! environment's silence counts from. The rules are the pure functions of [`crate::pacing`];
//! this part holds the clock readings they need and counts what the late policy did.

use crate::pacing::{self, AnswerWait, CatchUp, LatePolicy, Paced, Release, RESEND_NS};
use copilot_protocol::frames::ActionFrame;

/// What the paced schedule met and did: late releases and the late policy's corrections (the
/// report's `lateness`, [`super::spec::Lateness`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(super) struct LateCounts {
    /// Releases more than half a period after their time.
    pub late_steps: u64,
    /// The latest release, against its time (ns).
    pub worst_late_ns: u64,
    /// `skip`: slots of the grid dropped.
    pub periods_skipped: u64,
    /// `anchor`: times the schedule restarted.
    pub reanchors: u64,
}

/// Step timing: the paced schedule and the resends of an unanswered action.
pub(super) struct Pacing {
    /// The step period (`None`: lockstep).
    period_ns: Option<u64>,
    /// Paced: each agent's deadline after the state was published.
    deadline_ns: Option<u64>,
    late: LatePolicy,
    /// Paced: the monotonic time of step 0's decision, the grid's origin.
    grid_ns: u64,
    /// Paced: the release time given to the last decided step (`None`: none decided yet).
    release_ns: Option<u64>,
    /// Paced: when the state of the last decided step was scheduled (0: step 0, lockstep).
    state_scheduled_ns: u64,
    counts: LateCounts,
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
            late: paced.map_or(LatePolicy::default(), |p| p.late),
            grid_ns: t0,
            release_ns: None,
            state_scheduled_ns: 0,
            counts: LateCounts::default(),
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

    /// The late policy (meaningful in a paced run only).
    pub(super) fn late_policy(&self) -> LatePolicy {
        self.late
    }

    /// What the schedule met and did so far.
    pub(super) fn late_counts(&self) -> LateCounts {
        self.counts
    }

    /// How many times an unanswered action was sent again.
    pub(super) fn resends(&self) -> u64 {
        self.resends
    }

    /// The first send of the last decided action: answers must not be older.
    pub(super) fn not_before_ns(&self) -> u64 {
        self.prev_action_ns
    }

    /// The paced release time of the action decided at `now` (0: lockstep) and what the late
    /// policy did to find it (`None`: lockstep, or the first step, which anchors the schedule).
    /// `released_ns`: when the previous step's release happened (the `sent_ns` of the state
    /// being decided).
    pub(super) fn release_at(
        &mut self,
        released_ns: Option<u64>,
        now: u64,
    ) -> (u64, Option<Release>) {
        let Some(period) = self.period_ns else {
            return (0, None);
        };
        let Some(scheduled) = self.release_ns else {
            // The first decision anchors the grid: its action is released one period later.
            self.grid_ns = now;
            self.state_scheduled_ns = 0;
            let at = pacing::release_at_ns(now, period, 0);
            self.release_ns = Some(at);
            return (at, None);
        };
        let r = pacing::next_release(self.late, period, self.grid_ns, scheduled, released_ns);
        let c = &mut self.counts;
        c.worst_late_ns = c.worst_late_ns.max(r.late_ns);
        match r.catch_up {
            CatchUp::OnTime => {}
            CatchUp::Late => c.late_steps += 1,
            CatchUp::Reanchored => {
                c.late_steps += 1;
                c.reanchors += 1;
            }
            CatchUp::Skipped { periods } => {
                c.late_steps += 1;
                c.periods_skipped = c.periods_skipped.saturating_add(periods);
            }
        }
        self.state_scheduled_ns = scheduled;
        self.release_ns = Some(r.at_ns);
        (r.at_ns, Some(r))
    }

    /// When the state of the step just decided was scheduled (0: lockstep, or the first step,
    /// which anchors the schedule).
    pub(super) fn scheduled(&self) -> u64 {
        self.state_scheduled_ns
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
        assert_eq!(p.release_at(None, 500), (0, None));
        assert_eq!(p.release_at(Some(400), 500), (0, None));
        assert_eq!(p.scheduled(), 0);
        assert_eq!(p.late_counts(), LateCounts::default());
        assert_eq!(p.env_deadline_ns(30), 30_000_000);
        // Lockstep: the answers are due the input timeout after the state arrived.
        assert_eq!(p.answer_deadline(5, 10, 20, 1_000, 30), 20 + 30_000_000);
    }

    fn paced(late: LatePolicy) -> Pacing {
        let paced = Paced {
            rate_hz: 1000.0,
            deadline_ns: Some(400_000),
            late,
        };
        Pacing::new(Some(paced), 100)
    }

    #[test]
    fn step_0s_decision_anchors_the_paced_schedule() {
        let mut p = paced(LatePolicy::Anchor);
        assert_eq!(p.period_ns(), Some(1_000_000));
        assert_eq!(p.release_at(None, 5_000), (5_000 + 1_000_000, None));
        assert_eq!(p.scheduled(), 0);
        // Released on time: one period after the previous release time.
        let (at, r) = p.release_at(Some(1_005_000), 1_500_000);
        assert_eq!(at, 5_000 + 2_000_000);
        assert_eq!(r.map(|r| r.catch_up), Some(CatchUp::OnTime));
        assert_eq!(p.scheduled(), 5_000 + 1_000_000);
        assert_eq!(p.env_deadline_ns(30), 1_000_000);
        // Paced: from the state's send time; step 0 waits for start-up.
        assert_eq!(p.answer_deadline(5, 10, 20, 1_000, 30), 400_010);
        assert_eq!(p.answer_deadline(0, 10, 20, 1_000, 30), 20 + 1_000_000_000);
        // A paced run without a deadline awaits the answers as in lockstep.
        let p = Pacing::new(Some(Paced::at_rate(1000.0)), 0);
        assert_eq!(p.answer_deadline(5, 10, 20, 1_000, 30), 20 + 30_000_000);
        assert_eq!(p.late_policy(), LatePolicy::Anchor);
    }

    #[test]
    fn a_stall_is_counted_and_corrected_by_the_policy() {
        const MS: u64 = 1_000_000;
        // Step 0 decided at 0 (release at 1 ms); step 1's release (due 2 ms) comes 2.6 ms late.
        let run = |late| {
            let mut p = paced(late);
            p.release_at(None, 0);
            p.release_at(Some(MS), MS + MS / 2);
            let second = p.release_at(Some(4 * MS + 600_000), 5 * MS).0;
            let third = p.release_at(Some(second), second + 1).0;
            (second, third, p.late_counts(), p.scheduled())
        };
        let (second, third, c, _) = run(LatePolicy::Anchor);
        assert_eq!((second, third), (5 * MS + 600_000, 6 * MS + 600_000));
        assert_eq!(
            c,
            LateCounts {
                late_steps: 1,
                worst_late_ns: 2 * MS + 600_000,
                periods_skipped: 0,
                reanchors: 1
            }
        );
        let (second, third, c, scheduled) = run(LatePolicy::Skip);
        // The slot at 5 ms is 0.4 ms after the late release: dropped with 3, 4 ms.
        assert_eq!((second, third), (6 * MS, 7 * MS));
        assert_eq!(scheduled, 6 * MS);
        assert_eq!((c.late_steps, c.periods_skipped, c.reanchors), (1, 3, 0));
        let (second, third, c, _) = run(LatePolicy::Burst);
        assert_eq!((second, third), (3 * MS, 4 * MS));
        assert_eq!((c.late_steps, c.periods_skipped, c.reanchors), (1, 0, 0));
        assert_eq!(c.worst_late_ns, 2 * MS + 600_000);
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
