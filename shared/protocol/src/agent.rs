//! What each role answers for one step. These are the in-process forms of the human, TD3 and
//! blocker frames; the decision tree consumes exactly these, whether they arrived over shared
//! memory or from an in-process agent.

use crate::geometry::{FullState, Move, Observation};
use serde::{Deserialize, Serialize};

/// The human agent's decoded command for one step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HumanOutput {
    /// Decoded by the functional-connectivity LDA.
    pub a_fc: Move,
    /// Decoded by the band-power LDA.
    pub a_bp: Move,
    /// Posterior of the FC classifier, indexed by [`Move::index`].
    pub p_fc: [f32; 4],
    /// Posterior of the band-power classifier.
    pub p_bp: [f32; 4],
    /// Whether the human is actively giving input this step (an invisible target is present);
    /// only the switching schemes (Co-FB-SP, EEG-NB-SC) read it.
    pub gives_input: bool,
    /// The direction the human intended. For metrics only: no scheme may read it.
    pub intent: Move,
}

impl HumanOutput {
    /// The fused posterior: the average of the FC and BP posteriors.
    pub fn p_fused(&self) -> [f32; 4] {
        let mut p = [0.0; 4];
        for (i, v) in p.iter_mut().enumerate() {
            *v = 0.5 * (self.p_fc[i] + self.p_bp[i]);
        }
        p
    }

    /// `a_pp`: the argmax of the fused posterior.
    pub fn a_pp(&self) -> Move {
        Move::argmax(&self.p_fused())
    }
}

/// The TD3 (or any machine policy's) answer: the executed discrete move and the continuous
/// proto-action it came from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MachineOutput {
    pub action: Move,
    pub proto: [f32; 4],
}

/// The blocker's answer: a failure risk per move of the current observation and which of them it
/// vetoes (risk at or above its threshold).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BlockerOutput {
    pub risk: [f32; 4],
    pub risky: [bool; 4],
}

impl BlockerOutput {
    pub fn from_risk(risk: [f32; 4], threshold: f32) -> BlockerOutput {
        let mut risky = [false; 4];
        for (r, v) in risky.iter_mut().zip(risk) {
            // NaN risk is treated as risky: an unusable guard must not wave a move through.
            *r = v.is_nan() || v >= threshold;
        }
        BlockerOutput { risk, risky }
    }

    /// A blocker that flags nothing.
    pub fn none() -> BlockerOutput {
        BlockerOutput {
            risk: [0.0; 4],
            risky: [false; 4],
        }
    }

    pub fn is_risky(&self, m: Move) -> bool {
        self.risky[m.index()]
    }
}

/// A human agent: sees the full state (including the invisible target).
///
/// Contract: the answer depends only on the agent's seed, the step index and the state, never
/// on how many states it has answered before. A restarted process (or one that saw a state
/// twice, as a restarted environment's fast-forward republishes them) then gives the answers
/// the first one would have given, so a run with faults can equal the fault-free run.
pub trait HumanAgent {
    fn act(&mut self, step: u64, state: &FullState) -> HumanOutput;
}

/// A machine policy in the TD3 role: sees only the observation.
pub trait MachineAgent {
    fn act(&mut self, obs: &Observation) -> MachineOutput;
    /// A short name for reports (e.g. `td3`, `dqn`, `oracle`); never present one as another.
    fn name(&self) -> &str;
}

/// A blocker: sees only the observation.
pub trait BlockerAgent {
    fn assess(&mut self, obs: &Observation) -> BlockerOutput;
    fn name(&self) -> &str;
}
