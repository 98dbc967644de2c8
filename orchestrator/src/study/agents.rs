//! Which agents a study runs with. Each role is a small enum of specifications that can be shared
//! between worker threads and turned into a fresh trait object per run; adding the real agents is
//! one variant and one match arm each. Every variant carries the label printed in every output,
//! so a stand-in is never presented as the agent it stands in for.

use copilot_env::{EnvVariant, OraclePolicy, WallBlocker};
use copilot_human::ScriptedHuman;
use copilot_shared::agent::{BlockerAgent, HumanAgent, MachineAgent};
use serde::{Deserialize, Serialize};

/// The human agent of one subject.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum HumanSpec {
    /// Stand-in: fixed-accuracy FC and BP decoders driven by the true intent (no EEG).
    Scripted { acc_fc: f64, acc_bp: f64 },
}

impl HumanSpec {
    pub fn build(&self, seed: u64) -> Box<dyn HumanAgent + Send> {
        match self {
            HumanSpec::Scripted { acc_fc, acc_bp } => {
                Box::new(ScriptedHuman::new(*acc_fc, *acc_bp, seed))
            }
        }
    }

    /// What the report calls this agent.
    pub fn kind(&self) -> &'static str {
        match self {
            HumanSpec::Scripted { .. } => {
                "scripted stand-in (fixed-accuracy FC/BP decoders, no EEG)"
            }
        }
    }

    pub fn is_stand_in(&self) -> bool {
        matches!(self, HumanSpec::Scripted { .. })
    }
}

/// The policy in the TD3 role, per environment variant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum MachineSpec {
    /// Stand-in: the shortest-path oracle towards the visible target. It is not TD3.
    Oracle,
}

impl MachineSpec {
    pub fn build(&self, _env: EnvVariant, _seed: u64) -> Box<dyn MachineAgent + Send> {
        match self {
            MachineSpec::Oracle => Box::new(OraclePolicy),
        }
    }

    pub fn kind(&self) -> &'static str {
        match self {
            MachineSpec::Oracle => {
                "oracle stand-in for the TD3 role (shortest path to the visible target; NOT TD3)"
            }
        }
    }

    /// The short name used in tables ("oracle", "td3", "dqn").
    pub fn short(&self) -> &'static str {
        match self {
            MachineSpec::Oracle => "oracle",
        }
    }

    pub fn is_stand_in(&self) -> bool {
        matches!(self, MachineSpec::Oracle)
    }
}

/// The blocker, per environment variant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum BlockerSpec {
    /// Stand-in: the exact wall rule (a move is risky iff it crosses the boundary).
    Wall,
}

impl BlockerSpec {
    pub fn build(&self, _env: EnvVariant) -> Box<dyn BlockerAgent + Send> {
        match self {
            BlockerSpec::Wall => Box::new(WallBlocker),
        }
    }

    pub fn kind(&self) -> &'static str {
        match self {
            BlockerSpec::Wall => "exact wall rule (stand-in for the learned blocker)",
        }
    }

    pub fn short(&self) -> &'static str {
        match self {
            BlockerSpec::Wall => "wall-rule",
        }
    }

    pub fn is_stand_in(&self) -> bool {
        matches!(self, BlockerSpec::Wall)
    }
}

/// The machine side of a study: one TD3-role policy and one blocker for all subjects.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MachineSide {
    pub machine: MachineSpec,
    pub blocker: BlockerSpec,
    /// How the machine side was obtained (trained now, loaded from cache, stand-in), for the
    /// provenance section.
    pub notes: Vec<String>,
}

impl MachineSide {
    pub fn stand_ins() -> MachineSide {
        MachineSide {
            machine: MachineSpec::Oracle,
            blocker: BlockerSpec::Wall,
            notes: vec![
                "TD3 role: copilot_env::OraclePolicy stand-in (the trained TD3 is not wired in this build)".into(),
                "blocker: copilot_env::WallBlocker stand-in (exact rule, not the learned net)".into(),
            ],
        }
    }
}
