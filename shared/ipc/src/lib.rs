//! iceoryx2 plumbing every copilot process uses: nodes named after the run and role, a
//! publish-subscribe service paired with an event service of the same name ([`Sender`],
//! [`Receiver`]), waiting with a deadline and a strategy ([`wait`]), signal handling
//! ([`signals`]), the monotonic clock ([`clock`]) and the loop of an agent process ([`serve`]).
//!
//! Call [`init`] before anything else: it silences iceoryx2's default warnings (before its first
//! call), tightens the timer slack so that timed waits wake on time, and installs the
//! SIGINT/SIGTERM handler. iceoryx2's own signal handling is disabled everywhere
//! (`SignalHandlingMode::Disabled`): its handler would swallow signals once the process stops
//! polling.

pub mod block;
pub mod channel;
pub mod clock;
pub mod memory;
pub mod nodes;
pub mod orphan;
pub(crate) mod process;
pub mod serve;
pub mod signals;
pub mod wait;

pub use channel::{open_node, Receiver, Sender};
pub use clock::now_ns;
pub use orphan::OrchestratorWatch;
pub use process::{init_role_process, RoleArgs};
pub use wait::{WaitOutcome, WaitStrategy};

use thiserror::Error;

#[derive(Debug, Error)]
pub enum IpcError {
    #[error("{what}: {detail}")]
    Iceoryx { what: String, detail: String },
    #[error("invalid name '{name}': {detail}")]
    Name { name: String, detail: String },
}

impl IpcError {
    pub fn iox(what: impl Into<String>, e: impl std::fmt::Debug) -> IpcError {
        IpcError::Iceoryx {
            what: what.into(),
            detail: format!("{e:?}"),
        }
    }
}

/// Process-wide setup; idempotent.
pub fn init() {
    // Unless the user asks for more via IOX2_LOG_LEVEL, only errors: without a config file every
    // process would otherwise warn that none was loaded.
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    clock::tighten_timer_slack();
    signals::install();
}
