//! The disparity d-index of Section 2.6: how control authority and accuracy of the Co-FB tree
//! depend on the disparity `d` between the TD3 action and the human's intention.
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
//! The five leaves of the Co-FB tree and their weights:
//! - `W1`: `a_fc == a_bp`, executed unblocked (EEG authority);
//! - `W2`: decoders disagree, `a_r == a_fc` (TD3 arbitrates);
//! - `W3`: decoders disagree, `a_r == a_bp` (TD3 arbitrates);
//! - `W4`: decoders disagree, `a_r` equals neither, `a_pp` executed (EEG authority);
//! - `W5 = beta`: vetoed, `a_r` executed (TD3 authority), split into `W5e`, the vetoed EEG
//!   decisions of leaves 1 and 4, and `W5r`, the vetoed arbitrations of leaves 2 and 3.
//!
//! `Ath_e = W1 + W4`, `Ath_r = W2 + W3 + W5`, `Acc_c = sum_j W_j Acc_j`.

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
    /// `Acc_e1 = P(a_fc = I | a_fc = a_bp)`.
    pub acc_e1: f64,
    /// `Acc_e2 = P(a_pp = I | a_fc != a_bp)`.
    pub acc_e2: f64,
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
            acc_e1: if p_agree > 0.0 {
                agree_correct / p_agree
            } else {
                0.0
            },
            acc_e2: if p_agree < 1.0 {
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

/// The model evaluated at one disparity.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DPoint {
    pub d: f64,
    pub w1: f64,
    pub w2: f64,
    pub w3: f64,
    pub w4: f64,
    pub w5: f64,
    pub w5e: f64,
    pub w5r: f64,
    pub ath_e: f64,
    pub ath_r: f64,
    /// Co-FB accuracy: probability that the executed move is the intended one.
    pub acc_c: f64,
    /// `Acc_c - Acc_pp`.
    pub delta_acc: f64,
}

/// Evaluate the model at disparity `d` with block rate `beta`.
pub fn evaluate(c: &CalibrationCells, d: f64, beta: f64) -> DPoint {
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
    DPoint {
        d,
        w1: keep * l1,
        w2: keep * l2,
        w3: keep * l3,
        w4: keep * l4,
        w5: beta,
        w5e: beta * (l1 + l4),
        w5r: beta * (l2 + l3),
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

/// The model over the whole d grid.
pub fn curve(c: &CalibrationCells, beta: f64) -> Vec<DPoint> {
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
                let w = p.w1 + p.w2 + p.w3 + p.w4 + p.w5;
                assert!((w - 1.0).abs() < 1e-12);
                assert!((p.w5e + p.w5r - p.w5).abs() < 1e-12);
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

    #[test]
    fn accuracy_falls_with_disparity() {
        let outs = random_trials(9, 5000, 0.55, 0.4);
        let trials: Vec<CalTrial> = outs.iter().map(CalTrial::from_output).collect();
        let c = CalibrationCells::from_trials(&trials);
        let pts = curve(&c, 0.05);
        for w in pts.windows(2) {
            assert!(w[1].acc_c < w[0].acc_c);
        }
        // At d = 0 the copilot beats the EEG alone for these decoders.
        assert!(pts[0].delta_acc > 0.0);
        assert!((pts[0].d, pts[10].d) == (0.0, 1.0));
    }
}
