//! Waiting for frames with a deadline. Every wait has one; by default the process sleeps on a
//! WaitSet (no busy spinning), `spin` polls (lowest latency, one core per process), `hybrid`
//! polls for a short time and then sleeps.

use super::{clock::now_ns, signals, IpcError};
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;

/// The longest single sleep: bounds how late a signal is noticed.
pub const MAX_SLICE_NS: u64 = 50_000_000;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WaitStrategy {
    /// Sleep on the WaitSet until an event or the deadline.
    Event,
    /// Poll without sleeping.
    Spin,
    /// Poll for `spin_ns`, then sleep.
    Hybrid { spin_ns: u64 },
}

impl WaitStrategy {
    pub const DEFAULT_HYBRID_SPIN_NS: u64 = 20_000;

    pub fn name(&self) -> &'static str {
        match self {
            WaitStrategy::Event => "event",
            WaitStrategy::Spin => "spin",
            WaitStrategy::Hybrid { .. } => "hybrid",
        }
    }
}

/// A `--wait` value that names no strategy.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown wait strategy '{0}': expected event, spin or hybrid")]
pub struct UnknownWaitStrategy(pub String);

impl std::str::FromStr for WaitStrategy {
    type Err = UnknownWaitStrategy;
    fn from_str(s: &str) -> Result<Self, UnknownWaitStrategy> {
        match s {
            "event" => Ok(WaitStrategy::Event),
            "spin" => Ok(WaitStrategy::Spin),
            "hybrid" => Ok(WaitStrategy::Hybrid {
                spin_ns: WaitStrategy::DEFAULT_HYBRID_SPIN_NS,
            }),
            other => Err(UnknownWaitStrategy(other.to_string())),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WaitOutcome {
    /// `ready` returned true.
    Ready,
    /// The deadline passed first.
    Deadline,
    /// SIGINT/SIGTERM arrived.
    Shutdown,
}

/// A WaitSet with iceoryx2's signal handling disabled (we handle signals ourselves).
pub fn waitset() -> Result<WaitSet<ipc::Service>, IpcError> {
    WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| IpcError::wait("creating a WaitSet", e))
}

/// One listener attached to a WaitSet.
pub type Attached<'g, 'w, 'a> = (
    &'g WaitSetGuard<'w, 'a, ipc::Service>,
    &'a Listener<ipc::Service>,
);

fn consume(listeners: &[Attached<'_, '_, '_>]) -> Result<(), IpcError> {
    for (_, l) in listeners {
        l.try_wait(|_| {})
            .map_err(|e| IpcError::wait("consuming the events of a listener", e))?;
    }
    Ok(())
}

/// Consume the pending events of `listener` (of the service `name`) without blocking.
pub(crate) fn consume_events(
    listener: &Listener<ipc::Service>,
    name: &str,
) -> Result<(), IpcError> {
    listener
        .try_wait(|_| {})
        .map(|_| ())
        .map_err(|e| IpcError::wait(format!("consuming the events of {name}"), e))
}

/// Wait until `ready()` holds, the monotonic time `deadline_ns` passes, or shutdown is
/// requested. `ready` drains the subscribers and says whether what the caller waits for is
/// complete; it is called first, so nothing already buffered waits for an event.
pub fn wait_until(
    ws: &WaitSet<ipc::Service>,
    attached: &[Attached<'_, '_, '_>],
    strategy: WaitStrategy,
    deadline_ns: u64,
    mut ready: impl FnMut() -> Result<bool, IpcError>,
) -> Result<WaitOutcome, IpcError> {
    wait_until_dyn(ws, attached, strategy, deadline_ns, &mut ready)
}

/// [`wait_until`] without its type parameter: the WaitSet code is compiled once, here, not in
/// every crate that waits (see [`super::channel::Channel`]).
fn wait_until_dyn(
    ws: &WaitSet<ipc::Service>,
    attached: &[Attached<'_, '_, '_>],
    strategy: WaitStrategy,
    deadline_ns: u64,
    ready: &mut dyn FnMut() -> Result<bool, IpcError>,
) -> Result<WaitOutcome, IpcError> {
    let start = now_ns();
    let mut polls: u32 = 0;
    loop {
        if ready()? {
            if strategy != WaitStrategy::Event {
                // Spinning never waits on the listeners; drop what they collected.
                consume(attached)?;
            }
            return Ok(WaitOutcome::Ready);
        }
        if signals::shutdown_requested() {
            return Ok(WaitOutcome::Shutdown);
        }
        let now = now_ns();
        if now >= deadline_ns {
            return Ok(WaitOutcome::Deadline);
        }
        let spinning = match strategy {
            WaitStrategy::Event => false,
            WaitStrategy::Spin => true,
            WaitStrategy::Hybrid { spin_ns } => now.saturating_sub(start) < spin_ns,
        };
        if spinning {
            polls = polls.wrapping_add(1);
            std::hint::spin_loop();
            continue;
        }
        let slice = (deadline_ns - now).min(MAX_SLICE_NS);
        let mut err: Option<IpcError> = None;
        let r = ws.wait_and_process_once_with_timeout(
            |id| {
                for (g, l) in attached {
                    if id.has_event_from(g) {
                        if let Err(e) = l.try_wait(|_| {}) {
                            err = Some(IpcError::wait("consuming the events of a listener", e));
                        }
                    }
                }
                CallbackProgression::Continue
            },
            std::time::Duration::from_nanos(slice),
        );
        if let Some(e) = err {
            return Err(e);
        }
        match r {
            Ok(WaitSetRunResult::TerminationRequest) => return Ok(WaitOutcome::Shutdown),
            Ok(_) => {}
            Err(e) => return Err(IpcError::wait("waiting on the WaitSet", e)),
        }
    }
}

/// The shortest single listener wait. iceoryx2's socket-based `timed_wait` takes its timeout in
/// whole microseconds and reads 0 as "no timeout": a sub-microsecond remainder would block the
/// caller for good (it hung a conformance run under load). 10 us is well below any deadline.
pub const MIN_SLICE_NS: u64 = 10_000;

/// Waits on `listener` until an event or `remaining_ns` (clamped to `MIN_SLICE_NS..=max_ns`),
/// consuming what arrived. Every direct listener wait goes through here.
pub fn listener_wait(
    listener: &Listener<ipc::Service>,
    remaining_ns: u64,
    max_ns: u64,
) -> Result<(), IpcError> {
    let slice = remaining_ns.clamp(MIN_SLICE_NS, max_ns.max(MIN_SLICE_NS));
    listener
        .timed_wait(|_| {}, std::time::Duration::from_nanos(slice))
        .map(|_| ())
        .map_err(|e| IpcError::wait("waiting on a listener", e))
}
