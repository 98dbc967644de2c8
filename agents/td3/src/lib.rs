//! The machine agent of the copilot: TD3 with a discrete-move mapping, and the Double-DQN
//! control implementation of the same role, trained on the grid of `copilot-env` with the
//! shared MLP/Adam code. See docs/TD3.md for what it takes to make TD3 reach targets here.

pub mod config;
pub(crate) mod dqn;
pub(crate) mod eval;
pub(crate) mod policy;
pub mod process;
pub(crate) mod replay_buffer;
pub mod sweep;
pub(crate) mod td3;
pub(crate) mod training;
pub(crate) mod weights;

#[cfg(test)]
mod tests;

pub use config::{ActionMapping, ActorGradient, DqnConfig, StateEncoding, Td3Config};
pub use dqn::{train_dqn, train_dqn_with};
pub use eval::{compare_with_oracle, Comparison, EvalStats};
pub use policy::{DqnPolicy, Td3Policy};
pub use td3::{bench_updates, train_td3, train_td3_with};
pub use training::{training_seed, CurvePoint, Progress, TrainSummary};
pub use weights::{DqnWeights, Td3Weights};

use thiserror::Error;

#[derive(Debug, Error)]
pub enum Td3Error {
    #[error("invalid agent configuration: {0}")]
    Config(String),
    #[error(transparent)]
    Env(#[from] copilot_env::config::ConfigError),
    #[error(transparent)]
    Nn(#[from] copilot_nn::NnError),
    #[error(transparent)]
    Artifact(#[from] copilot_protocol::artifact::ArtifactError),
    #[error("weights do not fit: {0}")]
    Mismatch(String),
}
