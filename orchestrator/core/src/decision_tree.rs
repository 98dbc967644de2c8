//! The copilot decision tree: a pure function from one step's inputs to a decision.
//!
//! No I/O, no clock, no randomness: the in-process evaluator, the multi-process orchestrator and
//! `copilot replay` all call [`decide`], so a recorded run can be re-decided bit for bit.
//! Every choice where the paper leaves room is a field of [`TreeConfig`] and is explained in
//! docs/DESIGN.md ("Decision tree").

use crate::scheme::Scheme;
use copilot_protocol::agent::{BlockerOutput, HumanOutput, MachineOutput};
use copilot_protocol::geometry::Move;
use serde::{Deserialize, Serialize};

/// One step's inputs. `None` means the role's frame is missing this step (dead, late or
/// malformed agent); the tree then applies the per-role fallback of docs/DESIGN.md.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StepInputs {
    pub human: Option<HumanOutput>,
    pub td3: Option<MachineOutput>,
    pub blocker: Option<BlockerOutput>,
}

/// What replaces a vetoed action.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum VetoReplacement {
    /// The paper: the TD3 action `a_r`, even if the blocker flags it too.
    #[default]
    Td3,
    /// `a_r` if the blocker accepts it, else the move with the lowest risk.
    Td3ThenSafest,
}

/// What to do while the blocker is missing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum BlockerMissing {
    /// Hold still (the safe default): no move is executed without a guard.
    #[default]
    Halt,
    /// Run the scheme without the blocker; every such step is counted as unguarded.
    Unguarded,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct TreeConfig {
    pub veto_replacement: VetoReplacement,
    pub blocker_missing: BlockerMissing,
}

/// Which layer of the tree produced the executed action.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[repr(u8)]
pub enum Layer {
    /// The TD3 action by scheme (TD3, or a switching scheme while the human gives no input).
    Td3 = 0,
    /// `a_fc == a_bp`.
    Agreement = 1,
    /// The decoders disagree and `a_r` equals one of them.
    Arbitration = 2,
    /// The fused posterior `a_pp`.
    Fused = 3,
    /// The blocker vetoed the temporary action and its replacement executed.
    Veto = 4,
    /// A role was missing and its fallback decided.
    Fallback = 5,
    /// Nothing was executed (hold still).
    Halt = 6,
}

impl Layer {
    /// How many layers there are (codes 0..COUNT).
    pub const COUNT: usize = 7;

    pub fn name(self) -> &'static str {
        match self {
            Layer::Td3 => "td3",
            Layer::Agreement => "agreement",
            Layer::Arbitration => "arbitration",
            Layer::Fused => "fused",
            Layer::Veto => "veto",
            Layer::Fallback => "fallback",
            Layer::Halt => "halt",
        }
    }
    pub fn from_code(c: u8) -> Option<Layer> {
        [
            Layer::Td3,
            Layer::Agreement,
            Layer::Arbitration,
            Layer::Fused,
            Layer::Veto,
            Layer::Fallback,
            Layer::Halt,
        ]
        .get(usize::from(c))
        .copied()
    }
}

/// Whose command the executed action is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[repr(u8)]
pub enum Authority {
    /// Nobody: nothing was executed.
    None = 0,
    /// The human's decoded command alone.
    Human = 1,
    /// The TD3 agent alone.
    Td3 = 2,
    /// Both: the copilot tree executed a move that the human's decoders and TD3 agree on.
    Shared = 3,
}

impl Authority {
    pub fn name(self) -> &'static str {
        match self {
            Authority::None => "none",
            Authority::Human => "human",
            Authority::Td3 => "td3",
            Authority::Shared => "shared",
        }
    }
    pub fn from_code(c: u8) -> Option<Authority> {
        [
            Authority::None,
            Authority::Human,
            Authority::Td3,
            Authority::Shared,
        ]
        .get(usize::from(c))
        .copied()
    }
}

/// The decision for one step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Decision {
    /// The executed move; `None` holds still.
    pub executed: Option<Move>,
    pub layer: Layer,
    pub authority: Authority,
    /// The blocker vetoed the temporary final action (counted as a block).
    pub vetoed: bool,
    /// A move was executed while the blocker was missing (unguarded fallback).
    pub unguarded: bool,
}

impl Decision {
    fn new(executed: Option<Move>, layer: Layer, authority: Authority) -> Decision {
        Decision {
            executed,
            layer,
            authority,
            vetoed: false,
            unguarded: false,
        }
    }
}

/// The copilot tree without blocker (Co-NB): the temporary final action, its layer and authority.
fn copilot_tree(h: &HumanOutput, a_r: Move) -> (Move, Layer, Authority) {
    if h.a_fc == h.a_bp {
        let auth = if a_r == h.a_fc {
            Authority::Shared
        } else {
            Authority::Human
        };
        (h.a_fc, Layer::Agreement, auth)
    } else if a_r == h.a_fc || a_r == h.a_bp {
        (a_r, Layer::Arbitration, Authority::Shared)
    } else {
        let a_pp = h.a_pp();
        // a_pp can differ from both decoders and then coincide with a_r.
        let auth = if a_pp == a_r {
            Authority::Shared
        } else {
            Authority::Human
        };
        (a_pp, Layer::Fused, auth)
    }
}

/// The move with the lowest risk among the blocker's assessment: unflagged moves first, then
/// by risk (NaN last), first on ties.
fn safest(b: &BlockerOutput) -> Move {
    let key = |m: Move| {
        let r = b.risk[m.index()];
        (
            u8::from(b.is_risky(m)),
            if r.is_nan() { f32::INFINITY } else { r },
        )
    };
    let mut best = Move::Left;
    for m in Move::ALL {
        let (k, b_) = (key(m), key(best));
        if k.0 < b_.0 || (k.0 == b_.0 && k.1 < b_.1) {
            best = m;
        }
    }
    best
}

/// Guard a temporary action with the blocker: returns the decision after a possible veto.
fn guard(
    cfg: &TreeConfig,
    temp: (Move, Layer, Authority),
    a_r: Option<Move>,
    b: &BlockerOutput,
) -> Decision {
    let (m, layer, auth) = temp;
    if !b.is_risky(m) {
        return Decision::new(Some(m), layer, auth);
    }
    let replacement = match (a_r, cfg.veto_replacement) {
        (Some(r), VetoReplacement::Td3) => (r, Authority::Td3),
        (Some(r), VetoReplacement::Td3ThenSafest) if !b.is_risky(r) => (r, Authority::Td3),
        // Without a usable TD3 action the blocker's own safest move executes; it is nobody's
        // command but the guard's, recorded as the fallback layer.
        _ => (safest(b), Authority::None),
    };
    let layer = if replacement.1 == Authority::Td3 {
        Layer::Veto
    } else {
        Layer::Fallback
    };
    Decision {
        executed: Some(replacement.0),
        layer,
        authority: replacement.1,
        vetoed: true,
        unguarded: false,
    }
}

/// Whether a scheme checks a temporary action that came from `layer`.
fn scheme_guards(scheme: Scheme, layer: Layer) -> bool {
    match scheme {
        Scheme::Td3 | Scheme::EegNb | Scheme::CoNb | Scheme::EegNbSc => false,
        Scheme::EegFb | Scheme::CoFb => true,
        // TD3 has full control while the human gives no input: nothing to check then.
        Scheme::CoFbSp => layer != Layer::Td3,
        Scheme::CoPpb => layer == Layer::Fused,
    }
}

/// The scheme's temporary final action with every role present, before the blocker.
fn temporary(scheme: Scheme, h: &HumanOutput, a_r: Move) -> (Move, Layer, Authority) {
    let eeg = (h.a_pp(), Layer::Fused, Authority::Human);
    let td3 = (a_r, Layer::Td3, Authority::Td3);
    match scheme {
        Scheme::Td3 => td3,
        Scheme::EegNb | Scheme::EegFb => eeg,
        Scheme::CoNb | Scheme::CoPpb | Scheme::CoFb => copilot_tree(h, a_r),
        Scheme::CoFbSp if h.gives_input => copilot_tree(h, a_r),
        Scheme::EegNbSc if h.gives_input => eeg,
        Scheme::CoFbSp | Scheme::EegNbSc => td3,
    }
}

/// Decide one step. Pure and total: every combination of inputs gives a decision.
pub fn decide(scheme: Scheme, cfg: &TreeConfig, inp: &StepInputs) -> Decision {
    let a_r = inp.td3.map(|t| t.action);
    // The temporary action and whether it must pass the blocker.
    let (temp, guarded) = match (inp.human.as_ref(), a_r) {
        (Some(h), Some(r)) => {
            let t = temporary(scheme, h, r);
            (t, scheme_guards(scheme, t.1))
        }
        // Human missing: TD3 keeps control, the blocker still guards.
        (None, Some(r)) => ((r, Layer::Fallback, Authority::Td3), true),
        // TD3 missing: EEG with the full blocker (EEG-FB behaviour).
        (Some(h), None) => ((h.a_pp(), Layer::Fallback, Authority::Human), true),
        (None, None) => return Decision::new(None, Layer::Halt, Authority::None),
    };
    if !guarded {
        return Decision::new(Some(temp.0), temp.1, temp.2);
    }
    match inp.blocker.as_ref() {
        Some(b) if inp.human.is_none() => {
            // Replacing a vetoed a_r by a_r would be no guard: the fallback always goes safe.
            let safe = TreeConfig {
                veto_replacement: VetoReplacement::Td3ThenSafest,
                ..*cfg
            };
            guard(&safe, temp, a_r, b)
        }
        Some(b) => guard(cfg, temp, a_r, b),
        None => match cfg.blocker_missing {
            BlockerMissing::Halt => Decision::new(None, Layer::Halt, Authority::None),
            BlockerMissing::Unguarded => Decision {
                unguarded: true,
                ..Decision::new(Some(temp.0), temp.1, temp.2)
            },
        },
    }
}

#[cfg(test)]
mod tests;
