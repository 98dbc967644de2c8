//! What training and the exhaustive verification reported ([`BlockerSummary`],
//! [`Verification`]): plain data, saved inside the weights file. Kept apart from the code that
//! produces it so that the weights, the network and the verifier do not import one another in a
//! circle.

use copilot_env::EnvVariant;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BlockerSummary {
    pub variant: EnvVariant,
    pub seed: u64,
    pub updates: u64,
    pub replay_transitions: u64,
    /// Replay transitions that failed (the rare class the labelled pairs make up for).
    pub replay_fails: u64,
    pub labelled_pairs: u64,
    pub labelled_risky: u64,
    pub final_loss: f32,
    pub train_seconds: f64,
    pub verification: Verification,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Verification {
    pub threshold: f32,
    pub cases: u64,
    /// Risky moves vetoed / not vetoed.
    pub true_blocks: u64,
    pub missed: u64,
    /// Safe moves vetoed / allowed.
    pub false_blocks: u64,
    pub allowed: u64,
    /// `true_blocks / (true_blocks + missed)`: must be 1.
    pub recall: f64,
    /// `false_blocks / (false_blocks + allowed)`.
    pub false_block_rate: f64,
    /// Lowest predicted risk of a risky move and highest of a safe one: the margin around the
    /// threshold.
    pub min_risky: f32,
    pub max_safe: f32,
}
