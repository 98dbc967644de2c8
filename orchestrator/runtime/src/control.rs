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

use copilot_ipc::channel::{open_named_node, IpcNode};
use copilot_ipc::message::{MessageReceiver, MessageSender};
use copilot_ipc::{now_ns, IpcError};
use copilot_protocol::frames::{Role, MAGIC, PROTOCOL_VERSION};
use copilot_protocol::services::RunName;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::ipc;
use thiserror::Error;

use crate::role_command::{RoleCommand, SwapRequest};

pub use copilot_protocol::control::{
    ControlReply, ControlRequest, ARGV_BYTES, MESSAGE_BYTES, OP_SWAP,
};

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

fn names(run: &RunName) -> (String, String) {
    (
        format!("{}orchestrator/control", run.prefix()),
        format!("{}orchestrator/control-reply", run.prefix()),
    )
}

/// The orchestrator's end.
pub struct ControlServer {
    run_id: u64,
    requests: MessageReceiver<ControlRequest>,
    replies: MessageSender<ControlReply>,
    last_nonce: std::cell::Cell<u64>,
}

impl ControlServer {
    pub fn open(node: &IpcNode, run: &RunName) -> Result<ControlServer, IpcError> {
        let (req_name, rep_name) = names(run);
        Ok(ControlServer {
            run_id: run.run_id(),
            requests: MessageReceiver::open(node, &req_name)?,
            replies: MessageSender::open(node, &rep_name)?,
            last_nonce: std::cell::Cell::new(0),
        })
    }

    pub fn listener(&self) -> &Listener<ipc::Service> {
        self.requests.listener()
    }

    /// Valid swap requests received since the last call; invalid ones are answered with an
    /// error at once.
    pub fn poll(&self) -> Result<Vec<SwapRequest>, IpcError> {
        let mut out = Vec::new();
        loop {
            let Some(r) = self.requests.receive()? else {
                return Ok(out);
            };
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
        self.replies.send(rep)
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
    let node = open_named_node(&format!("{}swap-client", run.prefix()))?;
    let (req_name, rep_name) = names(run);
    let replies = MessageReceiver::<ControlReply>::open(&node, &rep_name)?;
    let requests = MessageSender::<ControlRequest>::open(&node, &req_name)?;
    if requests.subscribers() == 0 {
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
    requests.send(r)?;
    let until = now_ns() + u64::try_from(timeout.as_nanos()).unwrap_or(u64::MAX);
    loop {
        while let Some(p) = replies.receive()? {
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
        copilot_ipc::wait::listener_wait(replies.listener(), until - now, u64::MAX)?;
    }
}
