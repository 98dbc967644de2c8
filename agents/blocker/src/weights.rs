//! The blocker's weight artifact (kind `BLKW`): network, threshold, configuration and summary.

use crate::config::BlockerConfig;
use crate::summary::BlockerSummary;
use crate::BlockerError;
use copilot_env::EnvVariant;
use copilot_nn::Mlp;
use copilot_protocol::artifact;
use serde::{Deserialize, Serialize};
use std::path::Path;

pub const BLOCKER_KIND: [u8; 4] = *b"BLKW";
pub const BLOCKER_VERSION: u32 = 1;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BlockerWeights {
    pub config: BlockerConfig,
    pub variant: EnvVariant,
    pub net: Mlp,
    pub threshold: f32,
    pub summary: BlockerSummary,
}

impl BlockerWeights {
    pub fn save(&self, path: &Path) -> Result<(), BlockerError> {
        Ok(artifact::save(path, BLOCKER_KIND, BLOCKER_VERSION, self)?)
    }

    pub fn load(path: &Path) -> Result<BlockerWeights, BlockerError> {
        let w: BlockerWeights = artifact::load(path, BLOCKER_KIND, BLOCKER_VERSION)?;
        if w.net.input_dim() != 8 || w.net.output_dim() != 1 {
            return Err(BlockerError::Mismatch(format!(
                "{}: the network maps {} -> {}, a blocker maps 8 -> 1",
                path.display(),
                w.net.input_dim(),
                w.net.output_dim()
            )));
        }
        if !(w.threshold > 0.0 && w.threshold < 1.0) {
            return Err(BlockerError::Mismatch(format!(
                "{}: threshold {} is not in (0, 1)",
                path.display(),
                w.threshold
            )));
        }
        Ok(w)
    }
}
