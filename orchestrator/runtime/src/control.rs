//! The control channel of a running supervised orchestrator (`copilot swap`), documented in
//! docs/PROTOCOL.md's companion section of docs/DESIGN.md ("Failure handling"):
//!
//! - `copilot/<run>/orchestrator/control` (publish-subscribe + event of the same name):
//!   [`ControlRequest`] from any client to the orchestrator;
//! - `copilot/<run>/orchestrator/control-reply`: [`ControlReply`] back, matched by `nonce`.
//!
//! Only a process of the same user that knows the run name can reach it (iceoryx2 resources
//! are the user's files); the orchestrator only accepts requests carrying the frame magic, the
//! protocol version and the run's id, and starts the new command itself.

use copilot_ipc::{now_ns, IpcError};
use copilot_protocol::frames::{Role, MAGIC, PROTOCOL_VERSION};
use copilot_protocol::services::RunName;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};
use thiserror::Error;

use crate::role_command::{RoleCommand, SwapRequest};

pub const ARGV_BYTES: usize = 2048;
pub const MESSAGE_BYTES: usize = 256;
pub const OP_SWAP: u32 = 1;

#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("CopilotControlRequestV1")]
#[repr(C)]
pub struct ControlRequest {
    pub magic: u32,
    pub version: u16,
    pub role: u8,
    pub pad0: u8,
    pub run_id: u64,
    pub nonce: u64,
    pub op: u32,
    /// Bytes of `argv` used: the command and its arguments, each NUL-terminated.
    pub argv_len: u32,
    pub argv: [u8; ARGV_BYTES],
}

#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("CopilotControlReplyV1")]
#[repr(C)]
pub struct ControlReply {
    pub magic: u32,
    pub version: u16,
    pub ok: u8,
    pub pad0: u8,
    pub run_id: u64,
    pub nonce: u64,
    pub message_len: u32,
    pub pad1: u32,
    pub message: [u8; MESSAGE_BYTES],
}

type Pub<T> = Publisher<ipc::Service, T, ()>;
type Sub<T> = Subscriber<ipc::Service, T, ()>;

fn iox(what: &str, e: impl std::error::Error + Send + Sync + 'static) -> IpcError {
    IpcError::iox(what, e)
}

/// Why the orchestrator refused a control request (its "not done" reply says this).
#[derive(Debug, Clone, PartialEq, Eq, Error)]
enum Rejected {
    #[error("unknown protocol version")]
    Version,
    #[error("request for another run")]
    OtherRun,
    #[error("unknown operation {0}")]
    Operation(u32),
    #[error("unknown role code {0}")]
    RoleCode(u8),
    #[error("empty command")]
    EmptyCommand,
}

/// Why a swap request got no "done".
#[derive(Debug, Error)]
pub enum ControlError {
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("no orchestrator serves run '{run}' (start it with `copilot chaos --control` or `copilot run --control`)")]
    NoOrchestrator { run: String },
    #[error("the command is longer than {ARGV_BYTES} bytes: shorten it (a wrapper script, fewer arguments)")]
    TooLong,
    #[error("the orchestrator refused: {0}")]
    Refused(String),
    #[error("no answer from the orchestrator within {0:?}")]
    NoAnswer(std::time::Duration),
}

struct Pair<T: std::fmt::Debug + ZeroCopySend + 'static> {
    ps: publish_subscribe::PortFactory<ipc::Service, T, ()>,
    ev: event::PortFactory<ipc::Service>,
}

fn open<T: std::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    name: &str,
) -> Result<Pair<T>, IpcError> {
    let sn = ServiceName::new(name).map_err(|e| iox(name, e))?;
    let ps = node
        .service_builder(&sn)
        .publish_subscribe::<T>()
        .subscriber_max_buffer_size(4)
        .max_publishers(4)
        .max_subscribers(4)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| iox(name, e))?;
    let ev = node
        .service_builder(&sn)
        .event()
        .open_or_create()
        .map_err(|e| iox(name, e))?;
    Ok(Pair { ps, ev })
}

fn names(run: &RunName) -> (String, String) {
    (
        format!("{}orchestrator/control", run.prefix()),
        format!("{}orchestrator/control-reply", run.prefix()),
    )
}

/// The orchestrator's end.
pub struct ControlServer {
    run_id: u64,
    listener: Listener<ipc::Service>,
    requests: Sub<ControlRequest>,
    replies: Pub<ControlReply>,
    notifier: Notifier<ipc::Service>,
    last_nonce: std::cell::Cell<u64>,
    _req: Pair<ControlRequest>,
    _rep: Pair<ControlReply>,
}

impl ControlServer {
    pub fn open(node: &Node<ipc::Service>, run: &RunName) -> Result<ControlServer, IpcError> {
        let (req_name, rep_name) = names(run);
        let req = open::<ControlRequest>(node, &req_name)?;
        let rep = open::<ControlReply>(node, &rep_name)?;
        let listener = req
            .ev
            .listener_builder()
            .create()
            .map_err(|e| iox("control listener", e))?;
        let requests = req
            .ps
            .subscriber_builder()
            .create()
            .map_err(|e| iox("control subscriber", e))?;
        let replies = rep
            .ps
            .publisher_builder()
            .create()
            .map_err(|e| iox("control reply publisher", e))?;
        let notifier = rep
            .ev
            .notifier_builder()
            .create()
            .map_err(|e| iox("control reply notifier", e))?;
        Ok(ControlServer {
            run_id: run.run_id(),
            listener,
            requests,
            replies,
            notifier,
            last_nonce: std::cell::Cell::new(0),
            _req: req,
            _rep: rep,
        })
    }

    pub fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }

    /// Valid swap requests received since the last call; invalid ones are answered with an
    /// error at once.
    pub fn poll(&self) -> Result<Vec<SwapRequest>, IpcError> {
        let mut out = Vec::new();
        loop {
            let Some(s) = self
                .requests
                .receive()
                .map_err(|e| iox("receiving control requests", e))?
            else {
                return Ok(out);
            };
            let r = *s.payload();
            self.last_nonce.set(r.nonce);
            match self.parse(&r) {
                Ok(req) => out.push(req),
                Err(why) => {
                    tracing::warn!(%why, "control request rejected");
                    self.send(r.nonce, false, &why.to_string())?;
                }
            }
        }
    }

    fn parse(&self, r: &ControlRequest) -> Result<SwapRequest, Rejected> {
        if r.magic != MAGIC || r.version != PROTOCOL_VERSION {
            return Err(Rejected::Version);
        }
        if r.run_id != self.run_id {
            return Err(Rejected::OtherRun);
        }
        if r.op != OP_SWAP {
            return Err(Rejected::Operation(r.op));
        }
        let role = Role::from_code(r.role)
            .filter(|r| *r != Role::Orchestrator)
            .ok_or(Rejected::RoleCode(r.role))?;
        let len = (r.argv_len as usize).min(ARGV_BYTES);
        let argv: Vec<String> = r.argv[..len]
            .split(|b| *b == 0)
            .filter(|s| !s.is_empty())
            .map(|s| String::from_utf8_lossy(s).into_owned())
            .collect();
        let command = RoleCommand::from_argv(&argv).ok_or(Rejected::EmptyCommand)?;
        Ok(SwapRequest { role, command })
    }

    /// Answer the last request received.
    pub fn reply(&self, message: &str) -> Result<(), IpcError> {
        self.send(self.last_nonce.get(), true, message)
    }

    fn send(&self, nonce: u64, ok: bool, message: &str) -> Result<(), IpcError> {
        let mut m = [0u8; MESSAGE_BYTES];
        let b = message.as_bytes();
        let n = b.len().min(MESSAGE_BYTES);
        m[..n].copy_from_slice(&b[..n]);
        let rep = ControlReply {
            magic: MAGIC,
            version: PROTOCOL_VERSION,
            ok: u8::from(ok),
            pad0: 0,
            run_id: self.run_id,
            nonce,
            message_len: n as u32,
            pad1: 0,
            message: m,
        };
        self.replies
            .send_copy(rep)
            .map_err(|e| iox("sending a control reply", e))?;
        self.notifier
            .notify()
            .map_err(|e| iox("notifying a control reply", e))?;
        Ok(())
    }
}

/// Ask the orchestrator of `run` to replace `role`'s process by `argv`; waits up to `timeout`
/// for the answer.
pub fn request_swap(
    run: &RunName,
    role: Role,
    argv: &[String],
    timeout: std::time::Duration,
) -> Result<String, ControlError> {
    let node_name = format!("{}swap-client", run.prefix());
    let node = NodeBuilder::new()
        .name(&NodeName::new(&node_name).map_err(|e| iox("node name", e))?)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| iox("creating the client node", e))?;
    let (req_name, rep_name) = names(run);
    let req = open::<ControlRequest>(&node, &req_name)?;
    let rep = open::<ControlReply>(&node, &rep_name)?;
    let listener = rep
        .ev
        .listener_builder()
        .create()
        .map_err(|e| iox("reply listener", e))?;
    let replies = rep
        .ps
        .subscriber_builder()
        .create()
        .map_err(|e| iox("reply subscriber", e))?;
    let publisher = req
        .ps
        .publisher_builder()
        .create()
        .map_err(|e| iox("request publisher", e))?;
    let notifier = req
        .ev
        .notifier_builder()
        .create()
        .map_err(|e| iox("request notifier", e))?;
    if req.ps.dynamic_config().number_of_subscribers() == 0 {
        return Err(ControlError::NoOrchestrator {
            run: run.to_string(),
        });
    }
    let mut buf = [0u8; ARGV_BYTES];
    let mut n = 0;
    for a in argv {
        let b = a.as_bytes();
        if n + b.len() + 1 > ARGV_BYTES {
            return Err(ControlError::TooLong);
        }
        buf[n..n + b.len()].copy_from_slice(b);
        n += b.len() + 1;
    }
    let nonce = now_ns();
    let r = ControlRequest {
        magic: MAGIC,
        version: PROTOCOL_VERSION,
        role: role as u8,
        pad0: 0,
        run_id: run.run_id(),
        nonce,
        op: OP_SWAP,
        argv_len: n as u32,
        argv: buf,
    };
    publisher
        .send_copy(r)
        .map_err(|e| iox("sending the request", e))?;
    notifier.notify().map_err(|e| iox("notifying", e))?;
    let until = now_ns() + u64::try_from(timeout.as_nanos()).unwrap_or(u64::MAX);
    loop {
        while let Some(s) = replies
            .receive()
            .map_err(|e| iox("receiving the reply", e))?
        {
            let p = *s.payload();
            if p.nonce == nonce && p.run_id == run.run_id() {
                let len = (p.message_len as usize).min(MESSAGE_BYTES);
                let msg = String::from_utf8_lossy(&p.message[..len]).into_owned();
                return if p.ok == 1 {
                    Ok(msg)
                } else {
                    Err(ControlError::Refused(msg))
                };
            }
        }
        let now = now_ns();
        if now >= until {
            return Err(ControlError::NoAnswer(timeout));
        }
        copilot_ipc::wait::listener_wait(&listener, until - now, u64::MAX)?;
    }
}
