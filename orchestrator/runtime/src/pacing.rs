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
}

impl Paced {
    /// Paced at `rate_hz`, the answers awaited as in lockstep.
    pub fn at_rate(rate_hz: f64) -> Paced {
        Paced {
            rate_hz,
            deadline_ns: None,
        }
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
    })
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

    #[test]
    fn half_a_period_by_default() {
        let p = paced_mode(1000.0, None).unwrap();
        assert_eq!(
            p,
            Paced {
                rate_hz: 1000.0,
                deadline_ns: Some(500_000)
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
