//! The one error type of every dataset reader. Each variant names the file.

use std::path::PathBuf;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum IoError {
    #[error("{path}: cannot read: {source}")]
    Open {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: truncated: {detail}; the file is incomplete, download it again")]
    Truncated { path: PathBuf, detail: String },
    #[error("{path}: not a valid {format} file: {detail}")]
    Format {
        path: PathBuf,
        format: &'static str,
        detail: String,
    },
    #[error("{path}: unsupported {format} version {found:?}; this reader accepts {accepted}")]
    Version {
        path: PathBuf,
        format: &'static str,
        found: String,
        accepted: &'static str,
    },
    #[error("{path}: channel {channel:?}, sample {sample}: non-finite value {value}; the recording is corrupt or was exported with gaps")]
    NonFinite {
        path: PathBuf,
        channel: String,
        sample: usize,
        value: f64,
    },
    #[error("{path}: {detail}")]
    Channels { path: PathBuf, detail: String },
    #[error("{path}: inconsistent content: {detail}")]
    Inconsistent { path: PathBuf, detail: String },
    #[error("{path}: {detail}")]
    NotFound { path: PathBuf, detail: String },
    #[error("{path}: {detail}")]
    Config { path: PathBuf, detail: String },
}

impl IoError {
    /// The file the error is about.
    pub fn path(&self) -> &std::path::Path {
        match self {
            IoError::Open { path, .. }
            | IoError::Truncated { path, .. }
            | IoError::Format { path, .. }
            | IoError::Version { path, .. }
            | IoError::NonFinite { path, .. }
            | IoError::Channels { path, .. }
            | IoError::Inconsistent { path, .. }
            | IoError::NotFound { path, .. }
            | IoError::Config { path, .. } => path,
        }
    }
}
