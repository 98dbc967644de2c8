//! The two directions of a bridge, each on its own thread with its own iceoryx2 node (iceoryx2
//! ports of `ipc::Service` cannot move between threads).
//!
//! - **Out** (iceoryx2 -> Zenoh): sleeps on the listeners of every outbound service (one
//!   WaitSet), drains each subscriber and puts every frame's bytes, unchanged, on the service's
//!   Zenoh key (reliable, blocking on congestion, express: no batching).
//! - **In** (Zenoh -> iceoryx2): Zenoh's callbacks hand each sample to a channel; the thread
//!   sleeps on it, checks the sample is a whole frame of this run and service (size, magic,
//!   version, run, sender, kind; the fields are the receiver's to check, as for a local
//!   frame), moves the timestamps into this host's clock when the peer's differs, and
//!   publishes it with [`Sender::forward`] (its `sent_ns` untouched).

use crate::clock;
use crate::routes::{Direction, FrameType, Route};
use copilot_ipc::channel::IpcNode;
use copilot_ipc::wait::{self, WaitOutcome, WaitStrategy};
use copilot_ipc::{now_ns, Channel, IpcError, Receiver, Sender};
use copilot_protocol::frames::{
    frame_bytes, frame_from_bytes, ActionFrame, BlockerFrame, Frame, FrameError, HumanFrame,
    ObservationFrame, SnapshotFrame, StateFrame, Td3Frame,
};
use copilot_protocol::services::RunName;
use serde::Serialize;
use std::sync::atomic::{AtomicBool, AtomicI64, Ordering};
use std::sync::Arc;
use zenoh::qos::CongestionControl;
use zenoh::Wait;

#[derive(Debug, thiserror::Error)]
pub enum ForwardError {
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("Zenoh: {what}: {detail}")]
    Zenoh { what: String, detail: String },
}

pub(crate) fn zerr(what: impl Into<String>) -> impl FnOnce(zenoh::Error) -> ForwardError {
    let what = what.into();
    move |e| ForwardError::Zenoh {
        what,
        detail: e.to_string(),
    }
}

/// What one direction of one service did.
#[derive(Debug, Clone, Default, Serialize, PartialEq, Eq)]
pub struct RouteStats {
    pub service: String,
    pub direction: &'static str,
    pub forwarded: u64,
    /// Samples that were not a frame of this service and run (dropped here, by reason).
    pub dropped: u64,
    pub last_drop: Option<String>,
}

/// How the In direction treats the peer's timestamps: `None` while unknown or equal (same
/// kernel: bytes unchanged), else the peer's clock minus ours.
#[derive(Debug, Default)]
pub struct ClockShift {
    known: AtomicBool,
    offset: AtomicI64,
}

impl ClockShift {
    pub fn set(&self, offset: Option<i64>) {
        self.offset.store(offset.unwrap_or(0), Ordering::Release);
        self.known.store(offset.is_some(), Ordering::Release);
    }

    fn get(&self) -> Option<i64> {
        self.known
            .load(Ordering::Acquire)
            .then(|| self.offset.load(Ordering::Acquire))
    }
}

/// Why an imported sample is not published.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ImportError {
    #[error("{got} bytes where a {want}-byte frame belongs")]
    Size { got: usize, want: usize },
    #[error(transparent)]
    Frame(#[from] FrameError),
}

/// Checks an imported sample and makes it the frame to publish: exactly one frame of `T`, of
/// this run, from the sender and of the kind `T` is published by.
pub fn import<T: Frame>(bytes: &[u8], run_id: u64, shift: Option<i64>) -> Result<T, ImportError> {
    let mut f: T = frame_from_bytes(bytes).ok_or(ImportError::Size {
        got: bytes.len(),
        want: std::mem::size_of::<T>(),
    })?;
    f.header().check(run_id, T::SENDER, T::KIND)?;
    if let Some(off) = shift {
        clock::translate(f.header_mut(), off);
    }
    Ok(f)
}

trait OutPort {
    fn listener(&self) -> &iceoryx2::port::listener::Listener<iceoryx2::prelude::ipc::Service>;
    /// Put every buffered frame on Zenoh.
    fn pump(&self) -> Result<(), ForwardError>;
    fn stats(&self) -> RouteStats;
}

struct Out<T: Channel> {
    rx: Receiver<T>,
    publisher: zenoh::pubsub::Publisher<'static>,
    service: String,
    forwarded: std::cell::Cell<u64>,
}

impl<T: Channel> OutPort for Out<T> {
    fn listener(&self) -> &iceoryx2::port::listener::Listener<iceoryx2::prelude::ipc::Service> {
        self.rx.listener()
    }

    fn pump(&self) -> Result<(), ForwardError> {
        let mut put: Result<(), ForwardError> = Ok(());
        let n = self.rx.drain(|f| {
            if put.is_ok() {
                put = self
                    .publisher
                    .put(frame_bytes(&f).to_vec())
                    .wait()
                    .map_err(zerr(format!("putting on {}", self.service)));
            }
        })?;
        self.forwarded.set(self.forwarded.get() + n as u64);
        put
    }

    fn stats(&self) -> RouteStats {
        RouteStats {
            service: self.service.clone(),
            direction: "out",
            forwarded: self.forwarded.get(),
            ..RouteStats::default()
        }
    }
}

fn out_port(
    node: &IpcNode,
    run: &RunName,
    session: &zenoh::Session,
    route: &Route,
) -> Result<Box<dyn OutPort>, ForwardError> {
    fn make<T: Channel>(
        node: &IpcNode,
        run: &RunName,
        session: &zenoh::Session,
        route: &Route,
    ) -> Result<Box<dyn OutPort>, ForwardError> {
        let key = crate::routes::key(run, &route.spec);
        let rx = Receiver::<T>::open(node, run, &route.spec)?;
        let publisher = session
            .declare_publisher(key.clone())
            .congestion_control(CongestionControl::Block)
            .express(true)
            .wait()
            .map_err(zerr(format!("declaring the publisher of {key}")))?;
        Ok(Box::new(Out {
            rx,
            publisher,
            service: key,
            forwarded: std::cell::Cell::new(0),
        }))
    }
    match route.frame {
        FrameType::State => make::<StateFrame>(node, run, session, route),
        FrameType::Observation => make::<ObservationFrame>(node, run, session, route),
        FrameType::Human => make::<HumanFrame>(node, run, session, route),
        FrameType::Td3 => make::<Td3Frame>(node, run, session, route),
        FrameType::Blocker => make::<BlockerFrame>(node, run, session, route),
        FrameType::Action => make::<ActionFrame>(node, run, session, route),
        FrameType::Snapshot => make::<SnapshotFrame>(node, run, session, route),
    }
}

/// The Out direction until `stop` (or SIGINT/SIGTERM): returns its per-service counts.
pub fn run_out(
    node: &IpcNode,
    run: &RunName,
    session: &zenoh::Session,
    routes: &[Route],
    stop: &AtomicBool,
) -> Result<Vec<RouteStats>, ForwardError> {
    let ports = routes
        .iter()
        .filter(|r| r.direction == Direction::Out)
        .map(|r| out_port(node, run, session, r))
        .collect::<Result<Vec<_>, _>>()?;
    if ports.is_empty() {
        return Ok(Vec::new());
    }
    let ws = wait::waitset()?;
    let guards = ports
        .iter()
        .map(|p| {
            ws.attach_notification(p.listener())
                .map_err(|e| IpcError::iox("attaching a listener", e))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let attached: Vec<_> = guards
        .iter()
        .zip(&ports)
        .map(|(g, p)| (g, p.listener()))
        .collect();
    let mut failed: Option<ForwardError> = None;
    while !stop.load(Ordering::Acquire) {
        // Every wake-up drains every port (one event may stand for several samples); the
        // wait returns at the deadline, on shutdown, or on a failed put.
        let outcome = wait::wait_until(
            &ws,
            &attached,
            WaitStrategy::Event,
            now_ns().saturating_add(10_000_000),
            || {
                for p in &ports {
                    if let Err(e) = p.pump() {
                        failed = Some(e);
                        return Ok(true);
                    }
                }
                Ok(false)
            },
        )?;
        if let Some(e) = failed.take() {
            return Err(e);
        }
        if outcome == WaitOutcome::Shutdown {
            break;
        }
    }
    Ok(ports.iter().map(|p| p.stats()).collect())
}

trait InPort {
    /// Check and publish one sample; `Err` names why it was dropped.
    fn publish(&mut self, bytes: &[u8], shift: Option<i64>) -> Result<(), ForwardError>;
    /// Hand late subscribers the last frame (on idle).
    fn refresh(&self) -> Result<(), ForwardError>;
    fn stats(&self) -> &RouteStats;
}

struct In<T: Channel> {
    tx: Sender<T>,
    run_id: u64,
    stats: RouteStats,
}

impl<T: Channel> InPort for In<T> {
    fn publish(&mut self, bytes: &[u8], shift: Option<i64>) -> Result<(), ForwardError> {
        match import::<T>(bytes, self.run_id, shift) {
            Ok(f) => {
                self.tx.forward(f)?;
                self.stats.forwarded += 1;
            }
            Err(why) => {
                tracing::warn!(service = %self.stats.service, %why, "sample dropped");
                self.stats.dropped += 1;
                self.stats.last_drop = Some(why.to_string());
            }
        }
        Ok(())
    }

    fn refresh(&self) -> Result<(), ForwardError> {
        self.tx.refresh()?;
        Ok(())
    }

    fn stats(&self) -> &RouteStats {
        &self.stats
    }
}

fn in_port(node: &IpcNode, run: &RunName, route: &Route) -> Result<Box<dyn InPort>, ForwardError> {
    fn make<T: Channel>(
        node: &IpcNode,
        run: &RunName,
        route: &Route,
    ) -> Result<Box<dyn InPort>, ForwardError> {
        Ok(Box::new(In {
            tx: Sender::<T>::open(node, run, &route.spec)?,
            run_id: run.run_id(),
            stats: RouteStats {
                service: crate::routes::key(run, &route.spec),
                direction: "in",
                ..RouteStats::default()
            },
        }))
    }
    match route.frame {
        FrameType::State => make::<StateFrame>(node, run, route),
        FrameType::Observation => make::<ObservationFrame>(node, run, route),
        FrameType::Human => make::<HumanFrame>(node, run, route),
        FrameType::Td3 => make::<Td3Frame>(node, run, route),
        FrameType::Blocker => make::<BlockerFrame>(node, run, route),
        FrameType::Action => make::<ActionFrame>(node, run, route),
        FrameType::Snapshot => make::<SnapshotFrame>(node, run, route),
    }
}

/// The In direction's iceoryx2 side, opened before the Zenoh subscribers declare themselves.
pub struct Inbound {
    ports: Vec<Box<dyn InPort>>,
}

impl Inbound {
    pub fn open(node: &IpcNode, run: &RunName, routes: &[Route]) -> Result<Inbound, ForwardError> {
        let ports = routes
            .iter()
            .filter(|r| r.direction == Direction::In)
            .map(|r| in_port(node, run, r))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Inbound { ports })
    }

    pub fn len(&self) -> usize {
        self.ports.len()
    }

    pub fn is_empty(&self) -> bool {
        self.ports.is_empty()
    }

    /// Publish samples from `rx` (port index, bytes) until `stop()` says so or SIGINT/SIGTERM;
    /// `on_idle` runs at least every 10 ms.
    pub fn run(
        &mut self,
        rx: &std::sync::mpsc::Receiver<(usize, Vec<u8>)>,
        shift: &Arc<ClockShift>,
        mut stop: impl FnMut() -> bool,
    ) -> Result<Vec<RouteStats>, ForwardError> {
        use std::sync::mpsc::RecvTimeoutError;
        let idle = std::time::Duration::from_millis(10);
        loop {
            if copilot_ipc::signals::shutdown_requested() || stop() {
                break;
            }
            match rx.recv_timeout(idle) {
                Ok((i, bytes)) => {
                    if let Some(p) = self.ports.get_mut(i) {
                        p.publish(&bytes, shift.get())?;
                    }
                }
                Err(RecvTimeoutError::Timeout) => {
                    for p in &self.ports {
                        p.refresh()?;
                    }
                }
                Err(RecvTimeoutError::Disconnected) => break,
            }
        }
        Ok(self.ports.iter().map(|p| p.stats().clone()).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use copilot_protocol::agent::MachineOutput;
    use copilot_protocol::geometry::Move;

    fn td3(run_id: u64) -> Td3Frame {
        let mut f = Td3Frame::new(
            run_id,
            7,
            &MachineOutput {
                action: Move::Up,
                proto: [0.1, 0.2, 0.3, 0.4],
            },
        );
        f.header.sent_ns = 5_000;
        f.header.answers_ns = 4_000;
        f.header.received_ns = 4_500;
        f
    }

    #[test]
    fn an_imported_frame_is_the_exported_bytes() {
        let f = td3(42);
        let back: Td3Frame = import(frame_bytes(&f), 42, None).unwrap();
        assert_eq!(frame_bytes(&back), frame_bytes(&f));
    }

    #[test]
    fn samples_that_are_not_this_services_frames_are_refused() {
        let f = td3(42);
        let bytes = frame_bytes(&f);
        assert!(import::<Td3Frame>(&bytes[1..], 42, None)
            .unwrap_err()
            .to_string()
            .contains("bytes where a"));
        assert!(import::<Td3Frame>(bytes, 43, None).is_err(), "another run");
        // A TD3 frame's bytes on the blocker's key: wrong size or wrong sender, never published.
        assert!(import::<BlockerFrame>(bytes, 42, None).is_err());
        let mut bad = bytes.to_vec();
        bad[0] ^= 0xff;
        assert!(import::<Td3Frame>(&bad, 42, None).is_err(), "bad magic");
    }

    #[test]
    fn another_hosts_times_move_into_this_clock() {
        let f = td3(42);
        let back: Td3Frame = import(frame_bytes(&f), 42, Some(1_000)).unwrap();
        assert_eq!(
            (
                back.header.sent_ns,
                back.header.answers_ns,
                back.header.received_ns
            ),
            (4_000, 3_000, 3_500)
        );
        assert_eq!(back.action, f.action);
    }
}
