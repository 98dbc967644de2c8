//! Weight artifacts: the networks, the configuration that trained them and the training
//! summary, in the shared artifact envelope (kinds `TD3W` and `DQNW`).

use crate::config::{DqnConfig, Td3Config};
use crate::training::TrainSummary;
use crate::Td3Error;
use copilot_env::EnvVariant;
use copilot_nn::Mlp;
use copilot_protocol::artifact;
use serde::{Deserialize, Serialize};
use std::path::Path;

pub const TD3_KIND: [u8; 4] = *b"TD3W";
pub const DQN_KIND: [u8; 4] = *b"DQNW";
/// 2: the config gained `actor_gradient` and `state` (version-1 files no longer load).
pub const WEIGHTS_VERSION: u32 = 2;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Td3Weights {
    pub config: Td3Config,
    pub variant: EnvVariant,
    pub actor: Mlp,
    pub critic1: Mlp,
    pub critic2: Mlp,
    pub summary: TrainSummary,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DqnWeights {
    pub config: DqnConfig,
    pub variant: EnvVariant,
    pub q: Mlp,
    pub summary: TrainSummary,
}

fn net(m: &Mlp, what: &str, inputs: usize, outputs: usize, path: &Path) -> Result<(), Td3Error> {
    if m.input_dim() != inputs || m.output_dim() != outputs {
        return Err(Td3Error::Mismatch(format!(
            "{}: {what} maps {} -> {}, expected {inputs} -> {outputs}; the file does not belong to this agent",
            path.display(),
            m.input_dim(),
            m.output_dim()
        )));
    }
    Ok(())
}

impl Td3Weights {
    pub fn save(&self, path: &Path) -> Result<(), Td3Error> {
        Ok(artifact::save(path, TD3_KIND, WEIGHTS_VERSION, self)?)
    }

    /// Load and check that the networks fit the configured action mapping.
    pub fn load(path: &Path) -> Result<Td3Weights, Td3Error> {
        let w: Td3Weights = artifact::load(path, TD3_KIND, WEIGHTS_VERSION)?;
        w.check(path)?;
        Ok(w)
    }

    pub fn check(&self, path: &Path) -> Result<(), Td3Error> {
        let ad = self.config.mapping.dim();
        net(&self.actor, "actor", 4, ad, path)?;
        net(&self.critic1, "critic 1", 4 + ad, 1, path)?;
        net(&self.critic2, "critic 2", 4 + ad, 1, path)?;
        if self.summary.agent != "td3" {
            return Err(Td3Error::Mismatch(format!(
                "{}: the summary names agent '{}', not td3",
                path.display(),
                self.summary.agent
            )));
        }
        Ok(())
    }
}

impl DqnWeights {
    pub fn save(&self, path: &Path) -> Result<(), Td3Error> {
        Ok(artifact::save(path, DQN_KIND, WEIGHTS_VERSION, self)?)
    }

    pub fn load(path: &Path) -> Result<DqnWeights, Td3Error> {
        let w: DqnWeights = artifact::load(path, DQN_KIND, WEIGHTS_VERSION)?;
        w.check(path)?;
        Ok(w)
    }

    pub fn check(&self, path: &Path) -> Result<(), Td3Error> {
        net(&self.q, "Q-network", 4, 4, path)?;
        if self.summary.agent != "dqn" {
            return Err(Td3Error::Mismatch(format!(
                "{}: the summary names agent '{}', not dqn",
                path.display(),
                self.summary.agent
            )));
        }
        Ok(())
    }
}
