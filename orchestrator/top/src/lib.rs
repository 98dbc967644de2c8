//! `copilot top`: a live view of a running run, from the telemetry its orchestrator publishes
//! every step (`copilot/<run>/orchestrator/telemetry`, a `TelemetryFrame`, docs/PROTOCOL.md).
//!
//! Three parts, each testable alone:
//! - [`model`]: frames in, a [`Snapshot`] out (the sliding window of per-stage latencies, p50 and
//!   p99, the step rate, the roles' states); pure.
//! - [`monitor`]: the iceoryx2 subscriber; it sleeps on the service's event between frames
//!   (never spins) and finds out whether a run of that name is publishing at all.
//! - [`ui`]: the terminal UI (ratatui, crossterm backend): a render function from a snapshot to
//!   widgets, and the interactive loop that restores the terminal on every way out.
//!
//! The step loop does not know this crate: it only publishes frames.

pub mod model;
pub mod monitor;
pub mod ui;

pub use model::{Model, Snapshot, DEFAULT_WINDOW};
pub use monitor::Monitor;
pub use ui::Exit;

use thiserror::Error;

#[derive(Debug, Error)]
pub enum TopError {
    #[error(
        "no run named '{run}' is publishing: no live orchestrator node {node}, so nothing \
         publishes {service} (waited {waited_ms} ms){others}. Start it with \
         `copilot run --run {run}`, or check the name (the --run given to `copilot run`)"
    )]
    NoRun {
        run: String,
        node: String,
        service: String,
        waited_ms: u64,
        /// ", runs publishing now: a, b" or ", no run is publishing now".
        others: String,
    },
    #[error(
        "run '{run}' is up but published no telemetry on {service} within {waited_ms} ms \
         (still starting its roles, or training agents on first use?): try a longer --timeout-ms"
    )]
    NoFrames {
        run: String,
        service: String,
        waited_ms: u64,
    },
    #[error("interrupted (SIGINT/SIGTERM) before the run was found")]
    Interrupted,
    #[error(transparent)]
    Ipc(#[from] copilot_ipc::IpcError),
    #[error("the terminal: {0}")]
    Terminal(#[from] std::io::Error),
}
