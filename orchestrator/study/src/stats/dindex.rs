//! The "tree model" of the disparity d-index: an explicit probability model of the Co-FB tree,
//! the second curve beside the paper's printed equations ([`super::paper_model`]). It shares the
//! paper's inputs (calibration, `P(b = 1)`, the d grid) but not its weights: its leaves and
//! quantities have their own names so that none is mistaken for the paper's `W` or `Acc_e`.
//!
//! The model (derived and discussed in docs/STUDY.md, "d-index"):
//! - `I` is the intended move. TD3 does not see the EEG, so given `I` its action `a_r` is
//!   independent of the decoders: `a_r = I` with probability `1 - d`, otherwise one of the
//!   three other moves uniformly.
//! - The decoders' joint behaviour `(a_fc, a_bp, a_pp)` relative to `I` comes from calibration
//!   (the cells of [`CalibrationCells`]).
//! - The blocker vetoes the temporary final action with probability `beta = P(b = 1)`
//!   (measured in the Co-FB runs), independently of the leaf; the vetoed action is replaced by
//!   `a_r` (the paper's rule, [`copilot_core::decision_tree::VetoReplacement::Td3`]).
//!
//! The five leaves of the Co-FB tree and their probabilities:
//! - `leaf_agree`: `a_fc == a_bp`, executed unblocked (EEG authority);
//! - `leaf_arb_fc`: decoders disagree, `a_r == a_fc` (TD3 arbitrates);
//! - `leaf_arb_bp`: decoders disagree, `a_r == a_bp` (TD3 arbitrates);
//! - `leaf_fused`: decoders disagree, `a_r` equals neither, `a_pp` executed (EEG authority);
//! - `leaf_veto = beta`: vetoed, `a_r` executed (TD3 authority), split into `veto_eeg`, the
//!   vetoed EEG decisions of the agree and fused leaves, and `veto_arb`, the vetoed arbitrations.
//!
//! `Ath_e = leaf_agree + leaf_fused`, `Ath_r = 1 - Ath_e`, `Acc_c = sum over leaves of their
//! correct mass`.

use copilot_protocol::agent::HumanOutput;
use copilot_protocol::geometry::Move;
use serde::{Deserialize, Serialize};

/// One decoded calibration trial: the true class and the three decoded labels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct CalTrial {
    pub intent: Move,
    pub a_fc: Move,
    pub a_bp: Move,
    pub a_pp: Move,
}

impl CalTrial {
    pub fn from_output(h: &HumanOutput) -> CalTrial {
        CalTrial {
            intent: h.intent,
            a_fc: h.a_fc,
            a_bp: h.a_bp,
            a_pp: h.a_pp(),
        }
    }
}

/// The calibration quantities the model needs, as fractions of all trials unless noted.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct CalibrationCells {
    pub n_trials: usize,
    pub acc_fc: f64,
    pub acc_bp: f64,
    /// `Acc_pp`: accuracy of the fused decision, the EEG-only accuracy.
    pub acc_pp: f64,
    /// `P(a_fc = a_bp)`.
    pub p_agree: f64,
    /// `P(a_fc = I or a_bp = I)`: the paper's `Acc_e1`.
    pub acc_union: f64,
    /// `P(a_fc = I | a_fc = a_bp)`: accuracy when the decoders agree (tree model only).
    pub acc_agree: f64,
    /// `P(a_pp = I | a_fc != a_bp)`: fused accuracy when they disagree (tree model only).
    pub acc_pp_disagree: f64,
    /// `P(a_fc = a_bp = I)`.
    pub agree_correct: f64,
    /// `P(a_fc != a_bp, a_fc = I)`.
    pub dis_fc: f64,
    /// `P(a_fc != a_bp, a_bp = I)`.
    pub dis_bp: f64,
    /// `P(a_fc != a_bp, I not in {a_fc, a_bp})`.
    pub dis_none: f64,
    /// `P(a_fc != a_bp, a_fc = I, a_pp = I)`.
    pub dis_fc_pp: f64,
    pub dis_bp_pp: f64,
    pub dis_none_pp: f64,
}

impl CalibrationCells {
    pub fn from_trials(trials: &[CalTrial]) -> CalibrationCells {
        let n = trials.len();
        if n == 0 {
            return CalibrationCells::default();
        }
        let nf = n as f64;
        let frac =
            |f: &dyn Fn(&CalTrial) -> bool| trials.iter().filter(|t| f(t)).count() as f64 / nf;
        let agree = |t: &CalTrial| t.a_fc == t.a_bp;
        let p_agree = frac(&|t| agree(t));
        let agree_correct = frac(&|t| agree(t) && t.a_fc == t.intent);
        let dis_pp = frac(&|t| !agree(t) && t.a_pp == t.intent);
        CalibrationCells {
            n_trials: n,
            acc_fc: frac(&|t| t.a_fc == t.intent),
            acc_bp: frac(&|t| t.a_bp == t.intent),
            acc_pp: frac(&|t| t.a_pp == t.intent),
            p_agree,
            acc_union: frac(&|t| t.a_fc == t.intent || t.a_bp == t.intent),
            acc_agree: if p_agree > 0.0 {
                agree_correct / p_agree
            } else {
                0.0
            },
            acc_pp_disagree: if p_agree < 1.0 {
                dis_pp / (1.0 - p_agree)
            } else {
                0.0
            },
            agree_correct,
            dis_fc: frac(&|t| !agree(t) && t.a_fc == t.intent),
            dis_bp: frac(&|t| !agree(t) && t.a_bp == t.intent),
            dis_none: frac(&|t| !agree(t) && t.a_fc != t.intent && t.a_bp != t.intent),
            dis_fc_pp: frac(&|t| !agree(t) && t.a_fc == t.intent && t.a_pp == t.intent),
            dis_bp_pp: frac(&|t| !agree(t) && t.a_bp == t.intent && t.a_pp == t.intent),
            dis_none_pp: frac(&|t| {
                !agree(t) && t.a_fc != t.intent && t.a_bp != t.intent && t.a_pp == t.intent
            }),
        }
    }
}

/// The tree model evaluated at one disparity: leaf probabilities after the blocker.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TreePoint {
    pub d: f64,
    pub leaf_agree: f64,
    pub leaf_arb_fc: f64,
    pub leaf_arb_bp: f64,
    pub leaf_fused: f64,
    pub leaf_veto: f64,
    pub veto_eeg: f64,
    pub veto_arb: f64,
    pub ath_e: f64,
    pub ath_r: f64,
    /// Co-FB accuracy: probability that the executed move is the intended one.
    pub acc_c: f64,
    /// `Acc_c - Acc_pp`.
    pub delta_acc: f64,
}

/// Evaluate the tree model at disparity `d` with block rate `beta`.
pub fn evaluate(c: &CalibrationCells, d: f64, beta: f64) -> TreePoint {
    let d = d.clamp(0.0, 1.0);
    let beta = beta.clamp(0.0, 1.0);
    let third = d / 3.0;
    // Tree leaves before the blocker.
    let l1 = c.p_agree;
    let l2 = (1.0 - d) * c.dis_fc + third * (c.dis_bp + c.dis_none);
    let l3 = (1.0 - d) * c.dis_bp + third * (c.dis_fc + c.dis_none);
    let l4 = 2.0 * third * (c.dis_fc + c.dis_bp) + (1.0 - 2.0 * third) * c.dis_none;
    // Correct mass per leaf.
    let k1 = c.agree_correct;
    let k2 = (1.0 - d) * c.dis_fc;
    let k3 = (1.0 - d) * c.dis_bp;
    let k4 = 2.0 * third * (c.dis_fc_pp + c.dis_bp_pp) + (1.0 - 2.0 * third) * c.dis_none_pp;
    let keep = 1.0 - beta;
    let acc_c = keep * (k1 + k2 + k3 + k4) + beta * (1.0 - d);
    TreePoint {
        d,
        leaf_agree: keep * l1,
        leaf_arb_fc: keep * l2,
        leaf_arb_bp: keep * l3,
        leaf_fused: keep * l4,
        leaf_veto: beta,
        veto_eeg: beta * (l1 + l4),
        veto_arb: beta * (l2 + l3),
        ath_e: keep * (l1 + l4),
        ath_r: keep * (l2 + l3) + beta,
        acc_c,
        delta_acc: acc_c - c.acc_pp,
    }
}

/// The d grid of the paper: 0, 0.1, ..., 1.
pub fn d_grid() -> Vec<f64> {
    (0..=10).map(|i| f64::from(i) / 10.0).collect()
}

/// The tree model over the whole d grid.
pub fn curve(c: &CalibrationCells, beta: f64) -> Vec<TreePoint> {
    d_grid().into_iter().map(|d| evaluate(c, d, beta)).collect()
}

/// The same quantities by brute force over the trials and the four possible `a_r`, for tests.
#[cfg(test)]
fn enumerate(trials: &[CalTrial], d: f64, beta: f64) -> (f64, f64, f64) {
    let n = trials.len() as f64;
    let (mut acc, mut ath_e, mut ath_r) = (0.0, 0.0, 0.0);
    for t in trials {
        for a_r in Move::ALL {
            let w = if a_r == t.intent { 1.0 - d } else { d / 3.0 } / n;
            let (exec, eeg) = if t.a_fc == t.a_bp {
                (t.a_fc, true)
            } else if a_r == t.a_fc || a_r == t.a_bp {
                (a_r, false)
            } else {
                (t.a_pp, true)
            };
            acc += w
                * ((1.0 - beta) * f64::from(u8::from(exec == t.intent))
                    + beta * f64::from(u8::from(a_r == t.intent)));
            if eeg {
                ath_e += w * (1.0 - beta);
                ath_r += w * beta;
            } else {
                ath_r += w;
            }
        }
    }
    (acc, ath_e, ath_r)
}

#[cfg(test)]
mod tests {
    use super::*;
    use copilot_core::decision_tree::{decide, Authority, StepInputs, TreeConfig};
    use copilot_core::scheme::Scheme;
    use copilot_protocol::agent::{BlockerOutput, MachineOutput};
    use rand::Rng;

    fn random_trials(seed: u64, n: usize, acc_fc: f64, acc_bp: f64) -> Vec<HumanOutput> {
        let mut rng = copilot_protocol::seed::rng(seed);
        let mut human = copilot_human::ScriptedHuman::new(acc_fc, acc_bp, seed ^ 1);
        use copilot_protocol::agent::HumanAgent;
        use copilot_protocol::geometry::{FullState, Observation, Pos};
        (0..n)
            .map(|i| {
                let p = Pos::new(rng.random_range(0..16), rng.random_range(0..16));
                let mut t = Pos::new(rng.random_range(0..16), rng.random_range(0..16));
                if t == p {
                    t = Pos::new((p.x + 3) % 16, p.y);
                }
                human.act(
                    i as u64,
                    &FullState {
                        obs: Observation {
                            player: p,
                            target: t,
                            size: 16,
                        },
                        invisible: None,
                    },
                )
            })
            .collect()
    }

    #[test]
    fn closed_form_equals_enumeration() {
        let outs = random_trials(3, 3000, 0.6, 0.45);
        let trials: Vec<CalTrial> = outs.iter().map(CalTrial::from_output).collect();
        let c = CalibrationCells::from_trials(&trials);
        for beta in [0.0, 0.07, 0.5] {
            for d in d_grid() {
                let p = evaluate(&c, d, beta);
                let (acc, ath_e, ath_r) = enumerate(&trials, d, beta);
                assert!((p.acc_c - acc).abs() < 1e-12, "d {d} beta {beta}");
                assert!((p.ath_e - ath_e).abs() < 1e-12);
                assert!((p.ath_r - ath_r).abs() < 1e-12);
                let w = p.leaf_agree + p.leaf_arb_fc + p.leaf_arb_bp + p.leaf_fused + p.leaf_veto;
                assert!((w - 1.0).abs() < 1e-12);
                assert!((p.veto_eeg + p.veto_arb - p.leaf_veto).abs() < 1e-12);
                assert!((p.ath_e + p.ath_r - 1.0).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn model_agrees_with_the_real_decision_tree() {
        // Simulate Co-FB through `decide` with a_r drawn per the model and a blocker that vetoes
        // with probability beta; the executed accuracy must match the closed form.
        let outs = random_trials(5, 40_000, 0.7, 0.5);
        let trials: Vec<CalTrial> = outs.iter().map(CalTrial::from_output).collect();
        let c = CalibrationCells::from_trials(&trials);
        let mut rng = copilot_protocol::seed::rng(11);
        for (d, beta) in [(0.0, 0.0), (0.3, 0.1), (0.8, 0.02)] {
            let (mut correct, mut td3) = (0usize, 0usize);
            for h in &outs {
                let a_r = if rng.random_bool(1.0 - d) {
                    h.intent
                } else {
                    let others: Vec<Move> =
                        Move::ALL.into_iter().filter(|m| *m != h.intent).collect();
                    others[rng.random_range(0..3)]
                };
                let veto = rng.random_bool(beta);
                let inp = StepInputs {
                    human: Some(*h),
                    td3: Some(MachineOutput {
                        action: a_r,
                        proto: [0.0; 4],
                    }),
                    blocker: Some(BlockerOutput::from_risk(
                        [if veto { 1.0 } else { 0.0 }; 4],
                        0.5,
                    )),
                };
                let dec = decide(Scheme::CoFb, &TreeConfig::default(), &inp);
                correct += usize::from(dec.executed == Some(h.intent));
                // The tree's "shared" arbitration is the TD3's decision in the model.
                td3 += usize::from(
                    dec.vetoed
                        || matches!(dec.authority, Authority::Td3)
                        || dec.layer == copilot_core::decision_tree::Layer::Arbitration,
                );
            }
            let n = outs.len() as f64;
            let p = evaluate(&c, d, beta);
            let sd = (0.25 / n).sqrt();
            assert!(
                (correct as f64 / n - p.acc_c).abs() < 5.0 * sd,
                "d {d}: {} vs {}",
                correct as f64 / n,
                p.acc_c
            );
            assert!((td3 as f64 / n - p.ath_r).abs() < 5.0 * sd);
        }
    }

    /// A property of the tree model, not a result: its Acc_c is linear in d with a negative slope
    /// for every calibration (docs/STUDY.md), so this test checks the algebra.
    #[test]
    fn accuracy_falls_with_disparity() {
        let outs = random_trials(9, 5000, 0.55, 0.4);
        let trials: Vec<CalTrial> = outs.iter().map(CalTrial::from_output).collect();
        let c = CalibrationCells::from_trials(&trials);
        let union = trials
            .iter()
            .filter(|t| t.a_fc == t.intent || t.a_bp == t.intent)
            .count() as f64
            / trials.len() as f64;
        assert!((c.acc_union - union).abs() < 1e-12);
        assert!((c.acc_union - (c.agree_correct + c.dis_fc + c.dis_bp)).abs() < 1e-12);
        let pts = curve(&c, 0.05);
        for w in pts.windows(2) {
            assert!(w[1].acc_c < w[0].acc_c);
        }
        // At d = 0 the copilot beats the EEG alone for these decoders.
        assert!(pts[0].delta_acc > 0.0);
        assert!((pts[0].d, pts[10].d) == (0.0, 1.0));
    }
}
