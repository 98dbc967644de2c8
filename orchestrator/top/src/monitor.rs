//! The telemetry subscriber: finds the run's orchestrator, subscribes to its telemetry service
//! and hands every checked frame to the [`Model`]. Between frames it sleeps on the service's
//! event (the project's listener wait, sliced so that signals are seen), never spinning.

use crate::model::Model;
use crate::TopError;
use copilot_ipc::{nodes, now_ns, signals, wait, IpcError, Receiver};
use copilot_protocol::frames::{Role, TelemetryFrame};
use copilot_protocol::services::{self, RunName};
use iceoryx2::prelude::*;
use std::time::Duration;

/// How often a missing run is looked for again.
const LOOK_AGAIN: Duration = Duration::from_millis(100);

/// A subscription to one run's telemetry.
pub struct Monitor {
    run: RunName,
    run_id: u64,
    receiver: Receiver<TelemetryFrame>,
    _node: Node<ipc::Service>,
}

/// Whether the run's orchestrator node is alive (the node registry, ~0.5 ms: not per frame).
fn orchestrator_alive(run: &RunName) -> Result<bool, IpcError> {
    let name = run.node_name(Role::Orchestrator);
    Ok(nodes::list(&run.prefix())?
        .iter()
        .any(|n| n.alive && n.name == name))
}

/// The runs whose orchestrator is alive now, by name.
pub fn live_runs() -> Result<Vec<String>, IpcError> {
    let suffix = format!("/{}", Role::Orchestrator.name());
    let mut runs: Vec<String> = nodes::list("copilot/")?
        .into_iter()
        .filter(|n| n.alive)
        .filter_map(|n| {
            n.name
                .strip_prefix("copilot/")
                .and_then(|r| r.strip_suffix(suffix.as_str()))
                .map(str::to_string)
        })
        .collect();
    runs.sort();
    runs.dedup();
    Ok(runs)
}

/// This process's node: outside every run's `copilot/<run>/` prefix, so that it is never taken
/// for one of the run's roles (nor cleaned up with them).
fn open_node(run: &RunName) -> Result<Node<ipc::Service>, IpcError> {
    let name = format!("copilot-top/{}/{}", run, std::process::id());
    copilot_ipc::open_named_node(&name)
}

impl Monitor {
    /// Wait (sleeping, up to `timeout`) until the run's orchestrator is alive, then subscribe.
    /// A run that does not come up is [`TopError::NoRun`], saying which runs are publishing.
    pub fn attach(run: &RunName, timeout: Duration) -> Result<Monitor, TopError> {
        let start = std::time::Instant::now();
        loop {
            if orchestrator_alive(run)? {
                break;
            }
            if signals::shutdown_requested() {
                return Err(TopError::Interrupted);
            }
            let waited = start.elapsed();
            if waited >= timeout {
                let others = match live_runs()? {
                    r if r.is_empty() => ", and no run is publishing now".to_string(),
                    r => format!("; runs publishing now: {}", r.join(", ")),
                };
                return Err(TopError::NoRun {
                    run: run.to_string(),
                    node: run.node_name(Role::Orchestrator),
                    service: run.service(&services::TELEMETRY),
                    waited_ms: u64::try_from(waited.as_millis()).unwrap_or(u64::MAX),
                    others,
                });
            }
            std::thread::sleep(LOOK_AGAIN.min(timeout - waited));
        }
        let node = open_node(run)?;
        let receiver = Receiver::<TelemetryFrame>::open(&node, run, &services::TELEMETRY)?;
        tracing::debug!(service = receiver.name(), "subscribed");
        Ok(Monitor {
            run: run.clone(),
            run_id: run.run_id(),
            receiver,
            _node: node,
        })
    }

    /// The telemetry service's name.
    pub fn service(&self) -> &str {
        self.receiver.name()
    }

    /// Hand every buffered frame to the model; when there is none, first sleep on the event for
    /// up to `max_wait_ns` (at most [`wait::MAX_SLICE_NS`] at a time). Returns the frames taken.
    pub fn poll(&self, model: &mut Model, max_wait_ns: u64) -> Result<usize, TopError> {
        let n = self.drain(model)?;
        if n > 0 || max_wait_ns == 0 {
            return Ok(n);
        }
        wait::listener_wait(self.receiver.listener(), max_wait_ns, wait::MAX_SLICE_NS)?;
        self.drain(model)
    }

    fn drain(&self, model: &mut Model) -> Result<usize, TopError> {
        let mut taken = 0;
        let run_id = self.run_id;
        self.receiver.drain(|f| match f.check(run_id) {
            Ok(()) => taken += usize::from(model.push(&f)),
            Err(e) => {
                tracing::debug!(error = %e, "telemetry frame rejected");
                model.reject();
            }
        })?;
        Ok(taken)
    }

    /// Wait for the first frame until `timeout` (from now) passes.
    pub fn first_frame(&self, model: &mut Model, timeout: Duration) -> Result<(), TopError> {
        let until = now_ns().saturating_add(u64::try_from(timeout.as_nanos()).unwrap_or(u64::MAX));
        let start = now_ns();
        while model.last().is_none() {
            if signals::shutdown_requested() {
                return Err(TopError::Interrupted);
            }
            let now = now_ns();
            if now >= until {
                return Err(TopError::NoFrames {
                    run: self.run.to_string(),
                    service: self.service().to_string(),
                    waited_ms: now.saturating_sub(start) / 1_000_000,
                });
            }
            self.poll(model, until - now)?;
        }
        Ok(())
    }

    /// Whether the run is still publishing: a publisher is connected and its orchestrator
    /// node is alive (a killed orchestrator's publisher stays until it is cleaned up).
    pub fn publishing(&self) -> Result<bool, TopError> {
        Ok(self.receiver.publishers() > 0 && orchestrator_alive(&self.run)?)
    }

    /// Take frames for `span` (sleeping between them), e.g. to sample a step rate.
    pub fn sample(&self, model: &mut Model, span: Duration) -> Result<(), TopError> {
        let until = now_ns().saturating_add(u64::try_from(span.as_nanos()).unwrap_or(u64::MAX));
        loop {
            let now = now_ns();
            if now >= until || signals::shutdown_requested() || model.finished() {
                return Ok(());
            }
            self.poll(model, until - now)?;
        }
    }
}
