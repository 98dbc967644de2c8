//! The step loop's timing rules, as pure functions of the clock readings they need: the per-role
//! deadlines of a run paced at a fixed rate, the paced schedule, how long an agent's answer is
//! awaited, how long the environment may stay silent, and when an unanswered action is sent
//! again. The loop (`supervised`) only reads the clock and applies them.

use copilot_runfile::recorder::RunMode;
use thiserror::Error;

/// Why a paced mode cannot be built from the rate and deadline given.
#[derive(Debug, Error, PartialEq)]
pub enum PacingError {
    #[error("rate {0} Hz is out of range: the step rate must be positive and at most 100000 Hz")]
    Rate(f64),
    #[error("deadline {deadline_ns} ns must be positive and shorter than the period ({period_ns} ns at {rate_hz} Hz)")]
    Deadline {
        deadline_ns: u64,
        period_ns: u64,
        rate_hz: f64,
    },
}

/// A step rate every pacing command accepts: a number in (0, 100000] Hz.
pub fn check_rate(rate_hz: f64) -> Result<f64, PacingError> {
    if rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 100_000.0 {
        Ok(rate_hz)
    } else {
        Err(PacingError::Rate(rate_hz))
    }
}

/// How a paced run is clocked: its step rate and the agents' deadline (a run without one is
/// lockstep). The one pacing type of the loop ([`crate::supervised::RunTiming::paced`]); the
/// run file's [`RunMode`] is derived from it ([`run_mode`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Paced {
    pub rate_hz: f64,
    /// Each agent's deadline after the state was published (`None`: the fault config's
    /// `input_timeout_ms` after the orchestrator saw the state, as in lockstep).
    pub deadline_ns: Option<u64>,
    /// What the schedule does after a late release.
    pub late: LatePolicy,
}

impl Paced {
    /// Paced at `rate_hz`, the answers awaited as in lockstep, re-anchored after a stall.
    pub fn at_rate(rate_hz: f64) -> Paced {
        Paced {
            rate_hz,
            deadline_ns: None,
            late: LatePolicy::default(),
        }
    }

    /// The same pacing with another late policy.
    pub fn with_late(self, late: LatePolicy) -> Paced {
        Paced { late, ..self }
    }

    /// The step period (`None`: a rate that is not a positive number, run as lockstep).
    pub fn period_ns(&self) -> Option<u64> {
        period_ns(Some(self.rate_hz))
    }
}

/// A paced run at `rate_hz` whose agents' deadline is `deadline_ns`, or half a period.
pub fn paced_mode(rate_hz: f64, deadline_ns: Option<u64>) -> Result<Paced, PacingError> {
    let rate_hz = check_rate(rate_hz)?;
    let period = (1e9 / rate_hz).round() as u64;
    let d = deadline_ns.unwrap_or(period / 2);
    if d == 0 || d >= period {
        return Err(PacingError::Deadline {
            deadline_ns: d,
            period_ns: period,
            rate_hz,
        });
    }
    Ok(Paced {
        rate_hz,
        deadline_ns: Some(d),
        late: LatePolicy::default(),
    })
}

/// What a paced run does after a late release (`--late`): re-anchor its schedule (the default),
/// skip the missed periods of its grid, or replay them as fast as the loop goes (the behaviour
/// before the policy existed, kept for comparison).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LatePolicy {
    /// The schedule restarts at the late release: the next step is released one period later.
    #[default]
    Anchor,
    /// The grid of step 0 is kept; the slots the late release missed are dropped.
    Skip,
    /// Nothing changes: every missed period is released as soon as the loop gets to it.
    Burst,
}

impl LatePolicy {
    pub const ALL: [LatePolicy; 3] = [LatePolicy::Anchor, LatePolicy::Skip, LatePolicy::Burst];

    /// The word of `--late`, the reports and JSON.
    pub fn name(self) -> &'static str {
        match self {
            LatePolicy::Anchor => "anchor",
            LatePolicy::Skip => "skip",
            LatePolicy::Burst => "burst",
        }
    }
}

impl std::str::FromStr for LatePolicy {
    type Err = String;

    fn from_str(s: &str) -> Result<LatePolicy, String> {
        LatePolicy::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| format!("'{s}' is not a late policy: choose anchor, skip or burst"))
    }
}

/// How late a release may be and still count as on time: half a period. A release later than
/// that is nearer the next slot of the grid than its own (a missed period, not jitter).
pub fn late_after_ns(period_ns: u64) -> u64 {
    period_ns / 2
}

/// The shortest distance the catch-up rule keeps between two releases: the period less the
/// tolerance ([`late_after_ns`]), i.e. half a period (rounded up).
pub fn min_release_gap_ns(period_ns: u64) -> u64 {
    period_ns - late_after_ns(period_ns)
}

/// What the catch-up rule did with one step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CatchUp {
    /// The previous release was on time (or not known): the schedule goes on.
    OnTime,
    /// The previous release was late; `burst` changes nothing.
    Late,
    /// The previous release was late: the schedule restarts from it (`anchor`).
    Reanchored,
    /// The previous release was late: `periods` slots of the grid are dropped (`skip`).
    Skipped { periods: u64 },
}

/// The release time of the step being decided and what the rule did to find it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Release {
    pub at_ns: u64,
    /// How late the previous step's release was (0: on time or early).
    pub late_ns: u64,
    pub catch_up: CatchUp,
}

/// The paced schedule's rule for one step, as a pure function of the clock readings it needs.
///
/// `grid_ns` is step 0's decision (the grid's origin, slot `k` at `grid_ns + k * period_ns`),
/// `scheduled_ns` the release time given to the previous step, `released_ns` when that release
/// happened (the `sent_ns` of the state it produced; `None`: not known). The previous release is
/// late when it came more than [`late_after_ns`] after its time; then `anchor` releases this step
/// one period after the late release, `skip` at the first slot of the grid at least
/// [`min_release_gap_ns`] after it, `burst` one period after the previous time as always.
///
/// What it guarantees, given only that a step is never released before its time: under
/// `anchor` and `skip` two successive releases are at least [`min_release_gap_ns`] apart
/// (under `anchor` a full period after a late one), so a stall is never replayed at more than
/// one step per period; under `skip` every release time is a slot of the grid, each slot taken
/// at most once.
pub fn next_release(
    policy: LatePolicy,
    period_ns: u64,
    grid_ns: u64,
    scheduled_ns: u64,
    released_ns: Option<u64>,
) -> Release {
    let nominal = scheduled_ns.saturating_add(period_ns);
    let late_ns = released_ns.map_or(0, |r| r.saturating_sub(scheduled_ns));
    let on_time = |catch_up| Release {
        at_ns: nominal,
        late_ns,
        catch_up,
    };
    let Some(released) = released_ns.filter(|_| late_ns > late_after_ns(period_ns)) else {
        return on_time(CatchUp::OnTime);
    };
    match policy {
        LatePolicy::Burst => on_time(CatchUp::Late),
        LatePolicy::Anchor => Release {
            at_ns: released.saturating_add(period_ns),
            late_ns,
            catch_up: CatchUp::Reanchored,
        },
        LatePolicy::Skip => {
            let at_ns = next_slot_ns(
                grid_ns,
                period_ns,
                released.saturating_add(min_release_gap_ns(period_ns)),
            );
            Release {
                at_ns,
                late_ns,
                catch_up: CatchUp::Skipped {
                    periods: at_ns.saturating_sub(nominal) / period_ns.max(1),
                },
            }
        }
    }
}

/// The first slot of the grid (`grid_ns + k * period_ns`) at or after `not_before_ns`.
pub fn next_slot_ns(grid_ns: u64, period_ns: u64, not_before_ns: u64) -> u64 {
    let p = period_ns.max(1);
    let since = not_before_ns.saturating_sub(grid_ns);
    grid_ns.saturating_add(since.div_ceil(p).saturating_mul(p))
}

/// How the run file records the pacing: lockstep, or the rate and every agent's deadline
/// (`default_deadline_ns` where the pacing has none).
pub fn run_mode(paced: Option<Paced>, default_deadline_ns: u64) -> RunMode {
    match paced {
        None => RunMode::Lockstep,
        Some(p) => RunMode::Paced {
            rate_hz: p.rate_hz,
            deadlines_ns: [p.deadline_ns.unwrap_or(default_deadline_ns); 3],
        },
    }
}

/// How long the environment may take to answer an action before it is sent again.
pub const RESEND_NS: u64 = 20_000_000;

/// The period of a step rate (`None`: lockstep, or a rate that is not a positive number).
pub fn period_ns(rate_hz: Option<f64>) -> Option<u64> {
    rate_hz
        .filter(|hz| hz.is_finite() && *hz > 0.0)
        .map(|hz| (1e9 / hz).round() as u64)
}

/// When step `step` is scheduled in a paced run anchored at `anchor_ns` (step 0's decision).
pub fn scheduled_ns(anchor_ns: u64, period_ns: u64, step: u64) -> u64 {
    anchor_ns.saturating_add(period_ns.saturating_mul(step))
}

/// When the environment executes step `step`'s action in a paced run: at the next step's
/// scheduled time, so that every step lasts one period whatever the agents' answer times.
pub fn release_at_ns(anchor_ns: u64, period_ns: u64, step: u64) -> u64 {
    scheduled_ns(anchor_ns, period_ns, step.saturating_add(1))
}

/// How long the agents' answers to one state are awaited.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AnswerWait {
    /// Step 0 waits this long: the agents may still be starting.
    pub startup_ms: u64,
    /// Paced runs: the answers are due this long after the state was sent.
    pub paced_deadline_ns: Option<u64>,
    /// Lockstep (or paced without a deadline): this long after the state arrived.
    pub input_timeout_ms: u64,
}

impl AnswerWait {
    /// The deadline of the answers to the state of `step` sent at `sent_ns` and received at
    /// `received_ns`; `paced`: the run has a step rate.
    pub fn deadline_ns(&self, step: u64, sent_ns: u64, received_ns: u64, paced: bool) -> u64 {
        match (step, self.paced_deadline_ns) {
            (0, _) => received_ns.saturating_add(self.startup_ms.saturating_mul(1_000_000)),
            (_, Some(d)) if paced => sent_ns.saturating_add(d),
            _ => received_ns.saturating_add(self.input_timeout_ms.saturating_mul(1_000_000)),
        }
    }
}

/// How long a live environment may stay silent at `step`: at least the start-up time at step
/// 0 (it may still be loading).
pub fn env_timeout_ns(step: u64, startup_ms: u64, env_timeout_ms: u64) -> u64 {
    let ms = if step == 0 {
        startup_ms.max(env_timeout_ms)
    } else {
        env_timeout_ms
    };
    ms.saturating_mul(1_000_000)
}

/// From when the environment's silence counts: the last send of the action, or its release
/// time when it is paced (the environment holds the next state until then).
pub fn silence_base_ns(last_send_ns: u64, release_at_ns: u64) -> u64 {
    last_send_ns.max(release_at_ns)
}

/// When the unanswered action is sent again (`None`: there is no action yet, at start-up).
pub fn resend_at_ns(has_action: bool, silence_base_ns: u64) -> Option<u64> {
    has_action.then(|| silence_base_ns.saturating_add(RESEND_NS + 1))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn half_a_period_by_default() {
        let p = paced_mode(1000.0, None).unwrap();
        assert_eq!(
            p,
            Paced {
                rate_hz: 1000.0,
                deadline_ns: Some(500_000),
                late: LatePolicy::Anchor,
            }
        );
        assert_eq!(p.period_ns(), Some(1_000_000));
        assert_eq!(
            run_mode(Some(p), 7),
            RunMode::Paced {
                rate_hz: 1000.0,
                deadlines_ns: [500_000; 3]
            }
        );
    }

    #[test]
    fn the_run_file_records_the_default_deadline_where_the_pacing_has_none() {
        assert_eq!(run_mode(None, 7), RunMode::Lockstep);
        assert_eq!(
            run_mode(Some(Paced::at_rate(400.0)), 30_000_000),
            RunMode::Paced {
                rate_hz: 400.0,
                deadlines_ns: [30_000_000; 3]
            }
        );
        assert_eq!(Paced::at_rate(400.0).period_ns(), Some(2_500_000));
        assert_eq!(Paced::at_rate(0.0).period_ns(), None);
    }

    #[test]
    fn rejects_rates_and_deadlines_out_of_range() {
        for r in [0.0, -1.0, f64::NAN, f64::INFINITY, 100_001.0] {
            assert!(
                matches!(paced_mode(r, None), Err(PacingError::Rate(_))),
                "{r}"
            );
        }
        assert!(matches!(
            paced_mode(1000.0, Some(0)),
            Err(PacingError::Deadline { .. })
        ));
        assert!(matches!(
            paced_mode(1000.0, Some(1_000_000)),
            Err(PacingError::Deadline { .. })
        ));
        assert!(paced_mode(1000.0, Some(999_999)).is_ok());
    }

    #[test]
    fn the_paced_schedule_releases_each_action_at_the_next_steps_time() {
        assert_eq!(period_ns(Some(1000.0)), Some(1_000_000));
        assert_eq!(period_ns(Some(3.0)), Some(333_333_333));
        for bad in [
            None,
            Some(0.0),
            Some(-5.0),
            Some(f64::NAN),
            Some(f64::INFINITY),
        ] {
            assert_eq!(period_ns(bad), None, "{bad:?}");
        }
        assert_eq!(scheduled_ns(100, 10, 0), 100);
        assert_eq!(scheduled_ns(100, 10, 3), 130);
        assert_eq!(release_at_ns(100, 10, 3), scheduled_ns(100, 10, 4));
        assert_eq!(release_at_ns(u64::MAX - 5, 10, 3), u64::MAX);
    }

    #[test]
    fn late_policies_parse_by_name() {
        for p in LatePolicy::ALL {
            assert_eq!(p.name().parse::<LatePolicy>(), Ok(p));
        }
        assert_eq!(LatePolicy::default(), LatePolicy::Anchor);
        let e = "replay".parse::<LatePolicy>().unwrap_err();
        assert!(e.contains("anchor, skip or burst"), "{e}");
        assert_eq!(Paced::at_rate(5.0).late, LatePolicy::Anchor);
        assert_eq!(
            Paced::at_rate(5.0).with_late(LatePolicy::Skip).late,
            LatePolicy::Skip
        );
    }

    #[test]
    fn a_release_up_to_half_a_period_late_is_on_time() {
        // Period 1000 on a grid from 0; the previous step was due at 5000.
        assert_eq!(late_after_ns(1000), 500);
        assert_eq!(min_release_gap_ns(1000), 500);
        assert_eq!(min_release_gap_ns(1001), 501);
        for policy in LatePolicy::ALL {
            for released in [None, Some(4_000), Some(5_000), Some(5_500)] {
                let r = next_release(policy, 1000, 0, 5_000, released);
                assert_eq!(r.at_ns, 6_000, "{policy:?} {released:?}");
                assert_eq!(r.catch_up, CatchUp::OnTime);
            }
            assert_eq!(
                next_release(policy, 1000, 0, 5_000, Some(5_500)).late_ns,
                500
            );
            assert_eq!(next_release(policy, 1000, 0, 5_000, Some(4_000)).late_ns, 0);
        }
    }

    #[test]
    fn after_a_late_release_anchor_restarts_skip_drops_slots_burst_replays() {
        // Released 3.7 periods late (at 8700 instead of 5000).
        let r = next_release(LatePolicy::Anchor, 1000, 0, 5_000, Some(8_700));
        assert_eq!(
            r,
            Release {
                at_ns: 9_700,
                late_ns: 3_700,
                catch_up: CatchUp::Reanchored
            }
        );
        // The slot at 9000 is 300 after the late release (less than half a period): the
        // next is 10000; slots 6000..9000 (4 of them) are dropped.
        let r = next_release(LatePolicy::Skip, 1000, 0, 5_000, Some(8_700));
        assert_eq!(r.at_ns, 10_000);
        assert_eq!(r.catch_up, CatchUp::Skipped { periods: 4 });
        // 3.4 periods late: the slot at 9000 is 600 away, kept.
        let r = next_release(LatePolicy::Skip, 1000, 0, 5_000, Some(8_400));
        assert_eq!(r.at_ns, 9_000);
        assert_eq!(r.catch_up, CatchUp::Skipped { periods: 3 });
        // Just over the tolerance: one slot dropped.
        let r = next_release(LatePolicy::Skip, 1000, 0, 5_000, Some(5_501));
        assert_eq!(r.at_ns, 7_000);
        assert_eq!(r.catch_up, CatchUp::Skipped { periods: 1 });
        // The grid keeps its origin (not 0 here).
        let r = next_release(LatePolicy::Skip, 1000, 123, 5_123, Some(8_523));
        assert_eq!(r.at_ns, 9_123);
        let r = next_release(LatePolicy::Skip, 1000, 123, 5_123, Some(8_823));
        assert_eq!(r.at_ns, 10_123);
        // Burst: the old schedule, the late release only noted.
        let r = next_release(LatePolicy::Burst, 1000, 0, 5_000, Some(8_700));
        assert_eq!(r.at_ns, 6_000);
        assert_eq!(r.catch_up, CatchUp::Late);
        assert_eq!(r.late_ns, 3_700);
    }

    #[test]
    fn the_next_slot_is_at_or_after_the_time_and_saturates() {
        assert_eq!(next_slot_ns(100, 10, 100), 100);
        assert_eq!(next_slot_ns(100, 10, 101), 110);
        assert_eq!(next_slot_ns(100, 10, 50), 100);
        assert_eq!(next_slot_ns(0, 10, u64::MAX), u64::MAX);
        let r = next_release(LatePolicy::Anchor, 10, 0, u64::MAX - 5, Some(u64::MAX));
        assert_eq!(r.at_ns, u64::MAX);
    }

    /// A paced loop under `policy`: the previous release at `released`, then the loop takes
    /// `delays[i]` to be ready for the next (a stall is a long one); nothing is released
    /// before its time. Returns (rule's answer, previous release, this release) per step.
    fn simulate(
        policy: LatePolicy,
        period: u64,
        grid: u64,
        delays: &[u64],
    ) -> Vec<(Release, u64, u64, u64)> {
        let mut scheduled = grid + period;
        let mut released = scheduled.max(grid + delays[0]);
        let mut out = Vec::new();
        for d in &delays[1..] {
            let r = next_release(policy, period, grid, scheduled, Some(released));
            let e = r.at_ns.max(released + d);
            out.push((r, scheduled, released, e));
            scheduled = r.at_ns;
            released = e;
        }
        out
    }

    fn stalls(period: u64) -> impl Strategy<Value = Vec<u64>> {
        prop::collection::vec(
            prop_oneof![
                8 => 0..period,
                2 => period..3 * period,
                1 => 0..60 * period,
            ],
            2..300,
        )
    }

    proptest! {
        #[test]
        fn after_any_stall_anchor_and_skip_release_at_most_one_step_per_period(
            (period, delays) in (1_000u64..50_000_000).prop_flat_map(|p| (Just(p), stalls(p))),
            grid in 0u64..1_000_000_000_000,
        ) {
            let gap = min_release_gap_ns(period);
            for policy in LatePolicy::ALL {
                for (r, scheduled, prev, e) in simulate(policy, period, grid, &delays) {
                    let late = prev - scheduled.min(prev) > late_after_ns(period);
                    prop_assert_eq!(late, r.catch_up != CatchUp::OnTime);
                    if policy == LatePolicy::Burst {
                        prop_assert_eq!(r.at_ns, scheduled + period);
                        continue;
                    }
                    prop_assert!(e - prev >= gap, "{policy:?}: {} < {gap}", e - prev);
                    if late && policy == LatePolicy::Anchor {
                        prop_assert!(e - prev >= period, "anchor after a late release");
                    }
                    if policy == LatePolicy::Skip {
                        prop_assert_eq!((r.at_ns - grid) % period, 0, "off the grid");
                        prop_assert!(r.at_ns > scheduled, "a slot taken twice");
                        if let CatchUp::Skipped { periods } = r.catch_up {
                            prop_assert!(periods >= 1);
                            prop_assert_eq!(r.at_ns, scheduled + (periods + 1) * period);
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn answers_are_awaited_for_start_up_then_the_deadline_or_the_input_timeout() {
        let w = AnswerWait {
            startup_ms: 5_000,
            paced_deadline_ns: Some(400_000),
            input_timeout_ms: 30,
        };
        // Step 0: start-up, paced or not.
        assert_eq!(w.deadline_ns(0, 10, 20, true), 20 + 5_000_000_000);
        // Paced: from the state's send time.
        assert_eq!(w.deadline_ns(7, 1_000, 1_500, true), 401_000);
        // Lockstep: from its arrival.
        assert_eq!(w.deadline_ns(7, 1_000, 1_500, false), 1_500 + 30_000_000);
        let lockstep = AnswerWait {
            paced_deadline_ns: None,
            ..w
        };
        assert_eq!(
            lockstep.deadline_ns(7, 1_000, 1_500, true),
            1_500 + 30_000_000
        );
        let huge = AnswerWait {
            input_timeout_ms: u64::MAX,
            ..lockstep
        };
        assert_eq!(huge.deadline_ns(7, 0, 1, false), u64::MAX);
    }

    #[test]
    fn the_environment_may_be_silent_longer_at_start_up() {
        assert_eq!(env_timeout_ns(0, 5_000, 200), 5_000_000_000);
        assert_eq!(env_timeout_ns(0, 100, 200), 200_000_000);
        assert_eq!(env_timeout_ns(1, 5_000, 200), 200_000_000);
    }

    #[test]
    fn an_unanswered_action_is_resent_after_its_release() {
        assert_eq!(silence_base_ns(50, 0), 50);
        assert_eq!(silence_base_ns(50, 900), 900);
        assert_eq!(resend_at_ns(false, 900), None);
        assert_eq!(resend_at_ns(true, 900), Some(900 + RESEND_NS + 1));
    }
}
