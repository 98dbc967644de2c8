//! The blocker of the copilot: `beta(s, a)`, a (state + one-hot action) -> 16 -> 8 -> 1 network
//! trained with a squared error against the (normalised) failure reward, which vetoes moves
//! whose predicted risk reaches a threshold. The grid is finite, so the blocker is verified
//! exhaustively: every player cell x every move x a sample of target cells.

pub(crate) mod config;
pub(crate) mod net;
pub mod process;
pub(crate) mod summary;
pub(crate) mod train;
pub mod verify;
pub(crate) mod weights;

pub use config::BlockerConfig;
pub use net::BlockerNet;
pub use summary::{BlockerSummary, Verification};
pub use train::{train_blocker, train_blocker_with, BlockerProgress};
pub use verify::verify;
pub use weights::BlockerWeights;

use thiserror::Error;

#[derive(Debug, Error)]
pub enum BlockerError {
    #[error("invalid blocker configuration: {0}")]
    Config(String),
    #[error(transparent)]
    Env(#[from] copilot_env::config::ConfigError),
    #[error(transparent)]
    Nn(#[from] copilot_nn::NnError),
    #[error(transparent)]
    Artifact(#[from] copilot_protocol::artifact::ArtifactError),
    #[error("blocker weights do not fit: {0}")]
    Mismatch(String),
}
