//! Step pacing: the per-role deadlines of a run paced at a fixed rate, as a pure function of
//! the rate and the deadline asked for.

use copilot_runfile::recorder::RunMode;
use thiserror::Error;

/// Why a paced mode cannot be built from the rate and deadline given.
#[derive(Debug, Error, PartialEq)]
pub enum PacingError {
    #[error("rate {0} Hz is out of range: give a step rate in (0, 100000] Hz")]
    Rate(f64),
    #[error("deadline {deadline_ns} ns must be positive and shorter than the period ({period_ns} ns at {rate_hz} Hz)")]
    Deadline {
        deadline_ns: u64,
        period_ns: u64,
        rate_hz: f64,
    },
}

/// Per-role deadlines for a paced run at `rate_hz`: `deadline_ns`, or half a period.
pub fn paced_mode(rate_hz: f64, deadline_ns: Option<u64>) -> Result<RunMode, PacingError> {
    if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 100_000.0) {
        return Err(PacingError::Rate(rate_hz));
    }
    let period = (1e9 / rate_hz).round() as u64;
    let d = deadline_ns.unwrap_or(period / 2);
    if d == 0 || d >= period {
        return Err(PacingError::Deadline {
            deadline_ns: d,
            period_ns: period,
            rate_hz,
        });
    }
    Ok(RunMode::Paced {
        rate_hz,
        deadlines_ns: [d; 3],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_a_period_by_default() {
        assert_eq!(
            paced_mode(1000.0, None),
            Ok(RunMode::Paced {
                rate_hz: 1000.0,
                deadlines_ns: [500_000; 3]
            })
        );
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
}
