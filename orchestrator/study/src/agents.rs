//! Which agents a study runs with. Each role is a small enum of specifications that can be shared
//! between worker threads and turned into a fresh trait object per run; adding the real agents is
//! one variant and one match arm each. Every variant carries the label printed in every output,
//! so a stand-in is never presented as the agent it stands in for.

use super::StudyError;
use copilot_blocker::{BlockerConfig, BlockerNet, BlockerSummary, BlockerWeights};
use copilot_decoder::Calibration;
use copilot_env::{EnvVariant, OraclePolicy, WallBlocker};
use copilot_human::{ReplayHuman, ScriptedHuman};
use copilot_nn::{Activation, Mlp};
use copilot_protocol::agent::{BlockerAgent, HumanAgent, MachineAgent};
use copilot_td3::{
    DqnConfig, DqnPolicy, DqnWeights, Td3Config, Td3Policy, Td3Weights, TrainSummary,
};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The human agent of one subject.
#[derive(Debug, Clone)]
pub enum HumanSpec {
    /// Stand-in: fixed-accuracy FC and BP decoders driven by the true intent (no EEG).
    Scripted { acc_fc: f64, acc_bp: f64 },
    /// The EEG human: replays the subject's out-of-fold calibration outputs.
    Replay(Arc<Calibration>),
}

impl HumanSpec {
    pub fn build(&self, seed: u64) -> Result<Box<dyn HumanAgent + Send>, StudyError> {
        match self {
            HumanSpec::Scripted { acc_fc, acc_bp } => {
                Ok(Box::new(ScriptedHuman::new(*acc_fc, *acc_bp, seed)))
            }
            HumanSpec::Replay(cal) => ReplayHuman::new(cal, seed)
                .map(|h| Box::new(h) as Box<dyn HumanAgent + Send>)
                .map_err(|e| StudyError::Unavailable(format!("replayed human: {e}"))),
        }
    }

    pub fn replay_kind() -> &'static str {
        "EEG human (copilot_human::ReplayHuman: replays the subject's 10-fold out-of-fold FC/BP decoder outputs)"
    }

    /// What the report calls this agent.
    pub fn kind(&self) -> &'static str {
        match self {
            HumanSpec::Scripted { .. } => {
                "scripted stand-in (fixed-accuracy FC/BP decoders, no EEG)"
            }
            HumanSpec::Replay(_) => HumanSpec::replay_kind(),
        }
    }

    pub fn is_stand_in(&self) -> bool {
        matches!(self, HumanSpec::Scripted { .. })
    }
}

/// The policy in the TD3 role, per environment variant.
#[derive(Debug, Clone)]
pub enum MachineSpec {
    /// Stand-in: the shortest-path oracle towards the visible target. It is not TD3.
    Oracle,
    /// The trained TD3 actor of each variant.
    Td3 {
        visible: Box<Td3Policy>,
        invisible: Box<Td3Policy>,
    },
    /// The Double-DQN control implementation of the TD3 role. It is not TD3.
    Dqn {
        visible: Box<DqnPolicy>,
        invisible: Box<DqnPolicy>,
    },
}

impl MachineSpec {
    pub fn build(&self, env: EnvVariant, _seed: u64) -> Box<dyn MachineAgent + Send> {
        let pick = |v: EnvVariant| v == EnvVariant::Visible;
        match self {
            MachineSpec::Oracle => Box::new(OraclePolicy),
            MachineSpec::Td3 { visible, invisible } => Box::new(if pick(env) {
                Td3Policy::clone(visible)
            } else {
                Td3Policy::clone(invisible)
            }),
            MachineSpec::Dqn { visible, invisible } => Box::new(if pick(env) {
                DqnPolicy::clone(visible)
            } else {
                DqnPolicy::clone(invisible)
            }),
        }
    }

    pub fn kind(&self) -> &'static str {
        match self {
            MachineSpec::Oracle => {
                "oracle stand-in for the TD3 role (shortest path to the visible target; NOT TD3)"
            }
            MachineSpec::Td3 { .. } => "TD3 (copilot_td3, trained per environment variant)",
            MachineSpec::Dqn { .. } => {
                "Double DQN control implementation in the TD3 role (copilot_td3::DqnPolicy; NOT TD3)"
            }
        }
    }

    /// The short name used in tables ("oracle", "td3", "dqn").
    pub fn short(&self) -> &'static str {
        match self {
            MachineSpec::Oracle => "oracle",
            MachineSpec::Td3 { .. } => "td3",
            MachineSpec::Dqn { .. } => "dqn",
        }
    }

    pub fn is_stand_in(&self) -> bool {
        matches!(self, MachineSpec::Oracle)
    }
}

/// The blocker, per environment variant.
#[derive(Debug, Clone)]
pub enum BlockerSpec {
    /// Stand-in: the exact wall rule (a move is risky iff it crosses the boundary).
    Wall,
    /// The learned blocker net of each variant.
    Net {
        visible: Box<BlockerNet>,
        invisible: Box<BlockerNet>,
    },
}

impl BlockerSpec {
    pub fn build(&self, env: EnvVariant) -> Box<dyn BlockerAgent + Send> {
        match self {
            BlockerSpec::Wall => Box::new(WallBlocker),
            BlockerSpec::Net { visible, invisible } => Box::new(if env == EnvVariant::Visible {
                BlockerNet::clone(visible)
            } else {
                BlockerNet::clone(invisible)
            }),
        }
    }

    pub fn kind(&self) -> &'static str {
        match self {
            BlockerSpec::Wall => "exact wall rule (stand-in for the learned blocker)",
            BlockerSpec::Net { .. } => {
                "learned blocker (copilot_blocker::BlockerNet, trained per environment variant)"
            }
        }
    }

    pub fn short(&self) -> &'static str {
        match self {
            BlockerSpec::Wall => "wall-rule",
            BlockerSpec::Net { .. } => "blocker-net",
        }
    }

    pub fn is_stand_in(&self) -> bool {
        matches!(self, BlockerSpec::Wall)
    }
}

/// The artifact file of each environment variant.
#[derive(Debug, Clone, PartialEq)]
pub struct VariantFiles {
    pub visible: PathBuf,
    pub invisible: PathBuf,
}

impl VariantFiles {
    pub fn get(&self, env: EnvVariant) -> &Path {
        match env {
            EnvVariant::Visible => &self.visible,
            EnvVariant::Invisible => &self.invisible,
        }
    }
}

/// The machine side of a study: one TD3-role policy and one blocker for all subjects.
#[derive(Debug, Clone)]
pub struct MachineSide {
    pub machine: MachineSpec,
    pub blocker: BlockerSpec,
    /// How the machine side was obtained (trained now, loaded from cache, stand-in), for the
    /// provenance section.
    pub notes: Vec<String>,
    /// The weights files the policies were loaded from (or saved to), which the multi-process
    /// runtime hands to its role processes; None for the stand-ins, which need no file.
    pub machine_files: Option<VariantFiles>,
    pub blocker_files: Option<VariantFiles>,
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
            machine_files: None,
            blocker_files: None,
        }
    }
}

/// Layer widths (input first) and the activation after each layer of a stored network.
#[derive(Debug, Clone, PartialEq)]
pub struct NetShape {
    pub sizes: Vec<usize>,
    pub activations: Vec<Activation>,
}

impl NetShape {
    pub fn of(m: &Mlp) -> NetShape {
        NetShape {
            sizes: m.sizes(),
            activations: m.layers().iter().map(|l| l.act).collect(),
        }
    }

    /// The hidden layer widths.
    pub fn hidden(&self) -> &[usize] {
        let n = self.sizes.len();
        if n < 2 {
            &[]
        } else {
            &self.sizes[1..n - 1]
        }
    }

    /// `4 -> 16 relu -> 8 relu -> 4 tanh`.
    pub fn describe(&self) -> String {
        let mut s = self
            .sizes
            .first()
            .map(|n| n.to_string())
            .unwrap_or_default();
        for (n, a) in self.sizes.iter().skip(1).zip(&self.activations) {
            let act = match a {
                Activation::Identity => "linear",
                Activation::Relu => "relu",
                Activation::Tanh => "tanh",
            };
            s.push_str(&format!(" -> {n} {act}"));
        }
        s
    }
}

/// The configuration a TD3-role network was trained with, as stored in its weights file.
#[derive(Debug, Clone, PartialEq)]
pub enum MachineConfig {
    Td3(Td3Config),
    Dqn(DqnConfig),
}

/// What one variant's TD3-role weights file says about itself.
#[derive(Debug, Clone, PartialEq)]
pub struct MachineRecord {
    pub variant: EnvVariant,
    pub file: PathBuf,
    pub config: MachineConfig,
    /// The network that acts: the TD3 actor, or the DQN's Q network.
    pub policy_net: NetShape,
    /// Each of TD3's twin critics (None for DQN).
    pub critic_net: Option<NetShape>,
    /// The training summary stored in the weights (the same whether trained now or loaded
    /// from the cache).
    pub summary: TrainSummary,
}

/// What one variant's blocker weights file says about itself.
#[derive(Debug, Clone, PartialEq)]
pub struct BlockerRecord {
    pub variant: EnvVariant,
    pub file: PathBuf,
    pub config: BlockerConfig,
    pub net: NetShape,
    pub threshold: f32,
    pub summary: BlockerSummary,
}

/// The configurations and training summaries of the machine side's networks, read back from
/// the very files the runs used (empty for the stand-ins, which have none).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MachineTraining {
    pub machine: Vec<MachineRecord>,
    pub blocker: Vec<BlockerRecord>,
}

const VARIANTS: [EnvVariant; 2] = [EnvVariant::Visible, EnvVariant::Invisible];

impl MachineSide {
    /// Read the configuration and training summary of every network from its weights file
    /// ([`MachineSide::machine_files`], [`MachineSide::blocker_files`]): the files the
    /// policies were loaded from or saved to, which the multi-process runs also load.
    pub fn training(&self) -> Result<MachineTraining, StudyError> {
        let unreadable = |p: &Path, e: &dyn std::fmt::Display| {
            StudyError::Unavailable(format!("reading back {}: {e}", p.display()))
        };
        let mut out = MachineTraining::default();
        if let Some(files) = &self.machine_files {
            for v in VARIANTS {
                let p = files.get(v);
                let rec = match &self.machine {
                    MachineSpec::Oracle => continue,
                    MachineSpec::Td3 { .. } => {
                        let w = Td3Weights::load(p).map_err(|e| unreadable(p, &e))?;
                        MachineRecord {
                            variant: v,
                            file: p.to_path_buf(),
                            policy_net: NetShape::of(&w.actor),
                            critic_net: Some(NetShape::of(&w.critic1)),
                            config: MachineConfig::Td3(w.config),
                            summary: w.summary,
                        }
                    }
                    MachineSpec::Dqn { .. } => {
                        let w = DqnWeights::load(p).map_err(|e| unreadable(p, &e))?;
                        MachineRecord {
                            variant: v,
                            file: p.to_path_buf(),
                            policy_net: NetShape::of(&w.q),
                            critic_net: None,
                            config: MachineConfig::Dqn(w.config),
                            summary: w.summary,
                        }
                    }
                };
                out.machine.push(rec);
            }
        }
        if let (Some(files), BlockerSpec::Net { .. }) = (&self.blocker_files, &self.blocker) {
            for v in VARIANTS {
                let p = files.get(v);
                let w = BlockerWeights::load(p).map_err(|e| unreadable(p, &e))?;
                out.blocker.push(BlockerRecord {
                    variant: v,
                    file: p.to_path_buf(),
                    net: NetShape::of(&w.net),
                    threshold: w.threshold,
                    config: w.config,
                    summary: w.summary,
                });
            }
        }
        Ok(out)
    }
}
