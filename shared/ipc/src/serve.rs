//! The loop of an agent process: wait for the newest input frame, answer it once, repeat until
//! SIGINT/SIGTERM. Answers carry the input's step, `answers_ns` (the input's `sent_ns`) and
//! `received_ns` (when the agent saw it), from which the orchestrator measures delivery and
//! compute latency per agent.

use super::channel::{open_node, Channel, Receiver, Sender};
use super::clock::now_ns;
use super::wait::{self, WaitOutcome, WaitStrategy};
use super::IpcError;
use copilot_protocol::frames::{FrameError, Role};
use copilot_protocol::services::{RunName, ServiceSpec};

/// How often an idle process hands its last frame to subscribers that joined late.
pub const REFRESH_NS: u64 = 10_000_000;

/// What an agent did before it stopped.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ServeStats {
    pub answered: u64,
    /// Input frames rejected by the agent's `answer` (malformed or of another run).
    pub rejected: u64,
    /// Inputs superseded by a newer one before the agent got to them.
    pub skipped: u64,
}

/// Serve `role` on `run`: read `input`, publish on `output`. `answer` maps a received frame to
/// the reply, built with the step it answers (the input's; a test agent may claim another);
/// its timestamps are filled in here or rejects it with a reason (logged,
/// counted in [`ServeStats::rejected`]; the loop goes on).
pub fn serve<I: Channel, O: Channel>(
    run: &RunName,
    role: Role,
    input: &ServiceSpec,
    output: &ServiceSpec,
    strategy: WaitStrategy,
    mut answer: impl FnMut(&I) -> Result<O, FrameError>,
) -> Result<ServeStats, IpcError> {
    let node = open_node(run, role)?;
    // Subscriber before publisher: once the orchestrator sees our publisher, we see its inputs.
    let rx = Receiver::<I>::open(&node, run, input)?;
    let tx = Sender::<O>::open(&node, run, output)?;
    let mut stats = ServeStats::default();
    let mut last: Option<(u64, u64)> = None;
    let skipped = std::cell::Cell::new(0u64);
    run_loop(
        run,
        role,
        rx.listener(),
        strategy,
        || {
            let mut newest: Option<(I, u64)> = None;
            let mut got = 0u64;
            rx.drain(|f: I| {
                let h = f.header();
                if last != Some((h.step, h.sent_ns)) {
                    got += 1;
                    newest = Some((f, now_ns()));
                }
            })?;
            skipped.set(skipped.get() + got.saturating_sub(1));
            if let Some((f, _)) = &newest {
                let h = f.header();
                last = Some((h.step, h.sent_ns));
            }
            Ok(newest)
        },
        || tx.refresh().map(|_| ()),
        |(frame, t_recv)| {
            let h = *frame.header();
            match answer(&frame) {
                Ok(mut reply) => {
                    let rh = reply.header_mut();
                    rh.answers_ns = h.sent_ns;
                    rh.received_ns = t_recv;
                    tx.send(reply)?;
                    stats.answered += 1;
                }
                Err(reason) => {
                    stats.rejected += 1;
                    tracing::warn!(role = %role, step = h.step, %reason, "input frame rejected");
                }
            }
            Ok(())
        },
    )?;
    stats.skipped = skipped.get();
    tracing::info!(role = %role, answered = stats.answered, "stopped");
    Ok(stats)
}

/// The loop of every role process: sleep on `listener` (with `strategy`) until `poll` (which
/// drains the input) has something, hand it to `answer`; on every idle period call `on_idle`
/// (hand late subscribers the last output). Returns on SIGINT/SIGTERM, or when the
/// orchestrator that started the process is gone.
pub fn run_loop<X>(
    run: &RunName,
    role: Role,
    listener: &iceoryx2::port::listener::Listener<iceoryx2::prelude::ipc::Service>,
    strategy: WaitStrategy,
    poll: impl FnMut() -> Result<Option<X>, IpcError>,
    on_idle: impl FnMut() -> Result<(), IpcError>,
    answer: impl FnMut(X) -> Result<(), IpcError>,
) -> Result<(), IpcError> {
    let mut turn = Turns {
        poll,
        on_idle,
        answer,
        newest: None,
    };
    run_loop_dyn(run, role, listener, strategy, &mut turn)
}

/// The three things [`run_loop`] does with its caller's closures, behind one trait object so
/// that the loop (and the WaitSet code in it) is compiled once, here, and not in every role's
/// crate (see [`super::channel::Channel`]).
trait Turn {
    /// Drain the input; true when a frame waits to be answered.
    fn poll(&mut self) -> Result<bool, IpcError>;
    fn on_idle(&mut self) -> Result<(), IpcError>;
    /// Answer the frame `poll` found, if any.
    fn answer(&mut self) -> Result<(), IpcError>;
}

struct Turns<X, P, I, A> {
    poll: P,
    on_idle: I,
    answer: A,
    /// The newest frame of this turn: a later poll in the same wait replaces it.
    newest: Option<X>,
}

impl<X, P, I, A> Turn for Turns<X, P, I, A>
where
    P: FnMut() -> Result<Option<X>, IpcError>,
    I: FnMut() -> Result<(), IpcError>,
    A: FnMut(X) -> Result<(), IpcError>,
{
    fn poll(&mut self) -> Result<bool, IpcError> {
        if let Some(x) = (self.poll)()? {
            self.newest = Some(x);
        }
        Ok(self.newest.is_some())
    }

    fn on_idle(&mut self) -> Result<(), IpcError> {
        (self.on_idle)()
    }

    fn answer(&mut self) -> Result<(), IpcError> {
        match self.newest.take() {
            Some(x) => (self.answer)(x),
            None => Ok(()),
        }
    }
}

fn run_loop_dyn(
    run: &RunName,
    role: Role,
    listener: &iceoryx2::port::listener::Listener<iceoryx2::prelude::ipc::Service>,
    strategy: WaitStrategy,
    turn: &mut dyn Turn,
) -> Result<(), IpcError> {
    let ws = wait::waitset()?;
    let guard = ws
        .attach_notification(listener)
        .map_err(|e| IpcError::wait("attaching the input listener to the WaitSet", e))?;
    let attached = [(&guard, listener)];
    let mut watch = super::OrchestratorWatch::new(run);
    tracing::info!(role = %role, run = %run, "serving");
    loop {
        let idle_end = now_ns().saturating_add(REFRESH_NS);
        let outcome = wait::wait_until(&ws, &attached, strategy, idle_end, || turn.poll())?;
        if outcome == WaitOutcome::Shutdown {
            tracing::info!(role = %role, "shutting down");
            return Ok(());
        }
        if outcome == WaitOutcome::Deadline {
            if watch.orphaned(now_ns()) {
                tracing::info!(role = %role, "the orchestrator is gone: shutting down");
                return Ok(());
            }
            turn.on_idle()?;
        }
        turn.answer()?;
    }
}
