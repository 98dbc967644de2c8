//! Types shared by the runtimes. The step loop over iceoryx2 is [`crate::supervised`] (the only
//! one: `copilot run`, `copilot chaos` and `copilot swap` all use it); the Unix-domain-socket
//! latency baseline ([`crate::uds`]) reports the same [`RunOutcome`].

use crate::latency::Latency;
use crate::metrics::Metrics;
use crate::recorder::RunMode;

/// Per-role deadlines for a paced run at `rate_hz`: `deadline_ns`, or half a period.
pub fn paced_mode(rate_hz: f64, deadline_ns: Option<u64>) -> Result<RunMode, String> {
    if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 100_000.0) {
        return Err(format!(
            "rate {rate_hz} Hz is out of range: give a step rate in (0, 100000] Hz"
        ));
    }
    let period = (1e9 / rate_hz).round() as u64;
    let d = deadline_ns.unwrap_or(period / 2);
    if d == 0 || d >= period {
        return Err(format!(
            "deadline {d} ns must be positive and shorter than the period ({period} ns at {rate_hz} Hz)"
        ));
    }
    Ok(RunMode::Paced {
        rate_hz,
        deadlines_ns: [d; 3],
    })
}

/// What a finished (or interrupted) run of the UDS baseline produced.
pub struct RunOutcome {
    pub steps_run: u64,
    pub metrics: Metrics,
    pub latency: Latency,
    pub misses: [u64; 3],
    pub malformed: [u64; 3],
    pub late: [u64; 3],
    pub interrupted: bool,
}
