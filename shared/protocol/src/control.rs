//! The control channel's messages (`copilot swap`; docs/DESIGN.md, "Failure handling"): a
//! request from any client to the orchestrator of a run, and its reply, matched by `nonce`.
//! Not step frames: they have no frame header and travel on services of their own
//! (`copilot/<run>/orchestrator/control` and `.../control-reply`).

use iceoryx2::prelude::ZeroCopySend;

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
