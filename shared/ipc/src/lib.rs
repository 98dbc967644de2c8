//! iceoryx2 plumbing every copilot process uses: nodes named after the run and role, a
//! publish-subscribe service paired with an event service of the same name ([`Sender`],
//! [`Receiver`]), waiting with a deadline and a strategy ([`wait`]), signal handling
//! ([`signals`]), the monotonic clock ([`clock`]) and the loop of an agent process ([`serve`]).
//!
//! Every node and registry query uses the per-user iceoryx2 root and prefix of [`namespace`]
//! (through [`node_builder`] and [`nodes`]), so runs of different users never meet.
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
pub mod message;
pub mod namespace;
pub mod nodes;
pub mod orphan;
pub(crate) mod process;
pub mod serve;
pub mod signals;
pub mod wait;

pub use channel::{node_builder, open_named_node, open_node, Channel, Origin, Receiver, Sender};
pub use clock::now_ns;
pub use orphan::OrchestratorWatch;
pub use process::{init_logging, init_role_process, RoleArgs};
pub use wait::{WaitOutcome, WaitStrategy};

use thiserror::Error;

/// The iceoryx2 error under an [`IpcError`] (every iceoryx2 0.10 error type implements
/// `std::error::Error`); `{:#}` of an `anyhow::Error` shows it after the operation.
pub type IceoryxError = Box<dyn std::error::Error + Send + Sync + 'static>;

/// What failed, where (the service or node when known), and the iceoryx2 error as its source.
/// The message names the operation only: print the chain (`{:#}` of an `anyhow::Error`, or
/// walk [`std::error::Error::source`]) to see iceoryx2's reason as well.
#[derive(Debug, Error)]
pub enum IpcError {
    /// The per-user iceoryx2 namespace cannot be set up ([`namespace`]).
    #[error(transparent)]
    Namespace(#[from] namespace::NamespaceError),
    #[error(
        "invalid iceoryx2 name '{name}' (non-empty ASCII without NUL: at most 255 bytes for a \
         service, 128 for a node; shorten the run name)"
    )]
    Name {
        name: String,
        #[source]
        source: IceoryxError,
    },
    #[error(
        "creating the iceoryx2 node {name} (check that the user's iceoryx2 root \
         /tmp/copilot-iox2-u<euid>/ and /dev/shm are writable by this user)"
    )]
    Node {
        name: String,
        #[source]
        source: IceoryxError,
    },
    #[error(
        "opening the {kind} service {name} (every process of a run must be the same build: \
         frame types, protocol version and limits)"
    )]
    Service {
        kind: &'static str,
        name: String,
        #[source]
        source: IceoryxError,
    },
    #[error(
        "creating the {port} on {service} (if its limit is reached, a process of an earlier \
         run may still be attached: stop it, or pick another --run)"
    )]
    Port {
        port: &'static str,
        service: String,
        #[source]
        source: IceoryxError,
    },
    #[error("loaning {what} on {service}")]
    Loan {
        what: String,
        service: String,
        #[source]
        source: IceoryxError,
    },
    #[error("sending on {service}")]
    Send {
        service: String,
        #[source]
        source: IceoryxError,
    },
    #[error("notifying the listeners of {service}")]
    Notify {
        service: String,
        #[source]
        source: IceoryxError,
    },
    #[error("updating the connections of {service}")]
    UpdateConnections {
        service: String,
        #[source]
        source: IceoryxError,
    },
    #[error("receiving on {service}")]
    Receive {
        service: String,
        #[source]
        source: IceoryxError,
    },
    /// Creating a WaitSet, attaching to it, waiting on it or on a listener, consuming events.
    #[error("{what}")]
    Wait {
        what: String,
        #[source]
        source: IceoryxError,
    },
    /// Reading the node or service registry.
    #[error("{what}")]
    Registry {
        what: &'static str,
        #[source]
        source: IceoryxError,
    },
    /// Another iceoryx2 operation (see [`IpcError::iox`]).
    #[error("{what}")]
    Other {
        what: String,
        #[source]
        source: IceoryxError,
    },
}

impl IpcError {
    /// An iceoryx2 operation outside this crate's ports (a caller's own WaitSet or
    /// request-response port): `what` says what failed and where, `e` is kept as the source.
    pub fn iox(
        what: impl Into<String>,
        e: impl std::error::Error + Send + Sync + 'static,
    ) -> IpcError {
        IpcError::Other {
            what: what.into(),
            source: Box::new(e),
        }
    }

    /// A node or service name iceoryx2 refused.
    pub fn name(name: &str, e: impl std::error::Error + Send + Sync + 'static) -> IpcError {
        IpcError::Name {
            name: name.to_string(),
            source: Box::new(e),
        }
    }

    pub(crate) fn wait(
        what: impl Into<String>,
        e: impl std::error::Error + Send + Sync + 'static,
    ) -> IpcError {
        IpcError::Wait {
            what: what.into(),
            source: Box::new(e),
        }
    }
}

/// Process-wide setup; idempotent.
pub fn init() {
    quiet_iceoryx2();
    clock::tighten_timer_slack();
    signals::install();
}

/// iceoryx2 logs only errors unless the user asks for more via IOX2_LOG_LEVEL: without a
/// config file every process would otherwise warn that none was loaded. For a command that only
/// reads the node registry (`copilot runs`), without the rest of [`init`] (its signal handlers).
pub fn quiet_iceoryx2() {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_iceoryx2_failure_says_what_failed_and_keeps_iceoryx2s_reason_as_its_source() {
        let long = "n".repeat(300);
        let Err(e) = channel::open_named_node(&long) else {
            panic!("a 300-byte node name must be refused");
        };
        assert!(matches!(e, IpcError::Name { .. }), "{e:?}");
        assert!(e
            .to_string()
            .starts_with(&format!("invalid iceoryx2 name '{long}'")));
        let source = std::error::Error::source(&e).map(|s| s.to_string());
        assert_eq!(
            source.as_deref(),
            Some("SemanticStringError::ExceedsMaximumLength")
        );
    }

    #[test]
    fn iox_keeps_its_source() {
        let e = IpcError::iox(
            "attaching a pidfd",
            iceoryx2::waitset::WaitSetAttachmentError::AlreadyAttached,
        );
        assert_eq!(e.to_string(), "attaching a pidfd");
        assert!(std::error::Error::source(&e).is_some());
    }
}
