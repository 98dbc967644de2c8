//! Study sessions: `copilot session PROTOCOL.toml` runs every block of a protocol file
//! ([`protocol`]) in the participant's counterbalanced order ([`latin`]) and records each block's
//! run in one session folder with an index ([`folder`]), so that a session cut short (a crash,
//! SIGKILL, Ctrl-C) resumes at its next unfinished block and ends with every block recorded
//! exactly once. Each block is one run built by the one run plan ([`crate::session`]).

pub mod folder;
pub mod latin;
pub mod protocol;

pub use folder::{BlockFound, SessionFolder, SessionIndex, INDEX_FILE};
pub use protocol::{Block, Order, Pause, Protocol};

use std::path::PathBuf;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum SessionFileError {
    #[error("protocol file {}: cannot read: {detail}", path.display())]
    Read { path: PathBuf, detail: String },
    #[error("protocol file {}: {detail}", path.display())]
    Toml { path: PathBuf, detail: String },
    #[error("protocol file {}, line {line}: {detail}", path.display())]
    Value {
        path: PathBuf,
        line: usize,
        detail: String,
    },
    #[error("protocol file {}: no [[block]] table: a session runs at least one block (config/session.example.toml shows one)", path.display())]
    NoBlocks { path: PathBuf },
    #[error("session index {}: {detail}", path.display())]
    Index { path: PathBuf, detail: String },
    #[error("session folder {}: {detail}; give the session another name in the protocol file, or run the protocol it was started with", dir.display())]
    Changed { dir: PathBuf, detail: String },
    #[error("block {block} of the session is being recorded by pid {pid} (run {run}): wait for it to end, or stop it")]
    Live {
        block: String,
        run: String,
        pid: i32,
    },
    #[error("block {block} (run {run}): processes of its unfinished run are still alive after 10 s (pids {pids:?}): stop them (kill PID), then run the session again")]
    Leftover {
        block: String,
        run: String,
        pids: Vec<i32>,
    },
    #[error("{}: {detail}", path.display())]
    Io { path: PathBuf, detail: String },
}
