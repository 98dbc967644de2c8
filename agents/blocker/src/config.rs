//! Hyper-parameters of the blocker (the `[blocker]` table of config/td3.toml).

use crate::BlockerError;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BlockerConfig {
    pub hidden: Vec<usize>,
    pub lr: f32,
    pub batch_size: usize,
    /// Gradient steps.
    pub updates: u64,
    /// Steps of uniformly random moves whose transitions form the replay part of the data.
    pub replay_steps: u64,
    /// Labelled `(state, action)` pairs drawn with the player on a border cell for this
    /// fraction of them, so the rare risky actions are well represented.
    pub labelled_pairs: usize,
    pub border_fraction: f32,
    /// Fraction of each batch drawn from the labelled pairs (the rest from the replay).
    pub labelled_fraction: f32,
    /// A move is vetoed when its predicted risk is at least this (labels are 0 and 1).
    pub threshold: f32,
    /// Target cells sampled per player cell in the exhaustive verification.
    pub verify_targets: u32,
}

impl Default for BlockerConfig {
    fn default() -> Self {
        BlockerConfig {
            hidden: vec![16, 8],
            lr: 1e-3,
            batch_size: 256,
            updates: 20_000,
            replay_steps: 50_000,
            labelled_pairs: 50_000,
            border_fraction: 0.5,
            labelled_fraction: 0.5,
            threshold: 0.3,
            verify_targets: 32,
        }
    }
}

impl BlockerConfig {
    pub fn validate(&self) -> Result<(), BlockerError> {
        let bad = |f: &str, why: &str| Err(BlockerError::Config(format!("blocker.{f}: {why}")));
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return bad(
                "hidden",
                "give one or more positive layer widths, e.g. [16, 8]",
            );
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return bad("lr", "must be a positive number");
        }
        if self.batch_size == 0 || self.updates == 0 {
            return bad("batch_size/updates", "must be at least 1");
        }
        if self.replay_steps == 0 && self.labelled_fraction < 1.0 {
            return bad("replay_steps", "is 0, so labelled_fraction must be 1");
        }
        if self.labelled_pairs == 0 && self.labelled_fraction > 0.0 {
            return bad("labelled_pairs", "is 0, so labelled_fraction must be 0");
        }
        for (f, v) in [
            ("border_fraction", self.border_fraction),
            ("labelled_fraction", self.labelled_fraction),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return bad(f, "must lie in [0, 1]");
            }
        }
        if !(self.threshold > 0.0 && self.threshold < 1.0) {
            return bad("threshold", "must lie strictly between 0 and 1");
        }
        if self.verify_targets == 0 {
            return bad("verify_targets", "must be at least 1");
        }
        Ok(())
    }
}
