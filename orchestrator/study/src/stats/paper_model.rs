//! Section 2.6 of the paper as printed: the weights W of the Co-FB tree, the control authorities
//! Ath_e and Ath_r and the Co-FB accuracy Acc_c as functions of the disparity d.
//!
//! Equations (2.6, in print order), with `W1e = P(a_fc ∩ a_bp)` read as the probability that the
//! two decoders agree and `Acc_e1`, `Acc_e2` over all calibration trials:
//! - `Ath_e = 1 - W4r` (printed `W_4,r`);
//! - `Ath_r = W1r + W2r + W3r + W4r`;
//! - `W1r = W1e (1 - d)`; `W2 = W2e = W2r = (1 - d)(1 - W1e)`;
//! - `W3e = d (1 - W1e)`; `W3r = W3e (1 - d)`;
//! - `W4r = P(b = 1)(W1e + W3e)`; `W5e = P(b != 1)(W1e + W3e)`;
//! - `Acc_c = ((W1e + W2e) Acc_e1 + W3e Acc_e2) P(b != 1)`;
//! - `Acc_e1 = P((a_fc = k) ∪ (a_bp = k))`, `Acc_e2 = P(a_pp = k)`, k the true label.
//!
//! The paper's model is not a probability model of the tree (its Ath_e + Ath_r is 2 at d = 0 and 1
//! at d = 1); the explicit model of the tree is [`super::dindex`] ("tree model"). docs/STUDY.md,
//! "d-index", compares the two and gives the other reading of `W1e`.

use super::dindex::CalibrationCells;
use serde::{Deserialize, Serialize};

/// How `W1e = P(a_fc ∩ a_bp)` is read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum W1Reading {
    /// `P(a_fc = a_bp)`: the decoders agree (the tree's first layer); the reading we use.
    Agree,
    /// `P(a_fc = a_bp = k)`: the decoders agree on the true label.
    AgreeCorrect,
}

/// What the paper's equations take from calibration and the runs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PaperInputs {
    pub w1e: f64,
    /// `P((a_fc = k) ∪ (a_bp = k))`.
    pub acc_e1: f64,
    /// `P(a_pp = k)`.
    pub acc_e2: f64,
    /// `P(b = 1)`.
    pub p_block: f64,
    /// `Acc_pp`, the accuracy without the copilot, for `dAcc`.
    pub acc_pp: f64,
}

impl PaperInputs {
    pub fn of(c: &CalibrationCells, p_block: f64, reading: W1Reading) -> PaperInputs {
        PaperInputs {
            w1e: match reading {
                W1Reading::Agree => c.p_agree,
                W1Reading::AgreeCorrect => c.agree_correct,
            },
            acc_e1: c.acc_union,
            acc_e2: c.acc_pp,
            p_block,
            acc_pp: c.acc_pp,
        }
    }
}

/// The paper's quantities at one disparity.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PaperPoint {
    pub d: f64,
    pub w1e: f64,
    pub w1r: f64,
    /// `W2 = W2e = W2r`.
    pub w2: f64,
    pub w3e: f64,
    pub w3r: f64,
    pub w4r: f64,
    pub w5e: f64,
    pub ath_e: f64,
    pub ath_r: f64,
    pub acc_c: f64,
    /// `Acc_c - Acc_pp`, the paper's improvement `ΔAcc`.
    pub delta_acc: f64,
}

/// The printed equations at disparity `d` (clamped to [0, 1]).
pub fn evaluate(x: &PaperInputs, d: f64) -> PaperPoint {
    let d = d.clamp(0.0, 1.0);
    let pb = x.p_block.clamp(0.0, 1.0);
    let w1e = x.w1e;
    let w1r = w1e * (1.0 - d);
    let w2 = (1.0 - d) * (1.0 - w1e);
    let w3e = d * (1.0 - w1e);
    let w3r = w3e * (1.0 - d);
    let w4r = pb * (w1e + w3e);
    let w5e = (1.0 - pb) * (w1e + w3e);
    let acc_c = ((w1e + w2) * x.acc_e1 + w3e * x.acc_e2) * (1.0 - pb);
    PaperPoint {
        d,
        w1e,
        w1r,
        w2,
        w3e,
        w3r,
        w4r,
        w5e,
        ath_e: 1.0 - w4r,
        ath_r: w1r + w2 + w3r + w4r,
        acc_c,
        delta_acc: acc_c - x.acc_pp,
    }
}

/// The equations over the d grid 0, 0.1, ..., 1.
pub fn curve(x: &PaperInputs) -> Vec<PaperPoint> {
    super::dindex::d_grid()
        .into_iter()
        .map(|d| evaluate(x, d))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) {
        assert!((a - b).abs() < 1e-12, "{a} vs {b}");
    }

    /// Calibration A: W1e 0.6, Acc_e1 0.7, Acc_e2 0.5, P(b=1) 0.1, Acc_pp 0.5.
    /// Calibration B: W1e 0.3, Acc_e1 0.45, Acc_e2 0.35, P(b=1) 0.02, Acc_pp 0.35.
    /// Every value below is worked out by hand from the printed equations.
    #[test]
    fn printed_equations_by_hand() {
        let a = PaperInputs {
            w1e: 0.6,
            acc_e1: 0.7,
            acc_e2: 0.5,
            p_block: 0.1,
            acc_pp: 0.5,
        };
        // d = 0.2: W1r = 0.48, W2 = 0.8 * 0.4 = 0.32, W3e = 0.08, W3r = 0.064,
        // W4r = 0.1 * 0.68 = 0.068, W5e = 0.612, Ath_e = 0.932, Ath_r = 0.932,
        // Acc_c = (0.92 * 0.7 + 0.08 * 0.5) * 0.9 = 0.6156.
        let p = evaluate(&a, 0.2);
        for (got, want) in [
            (p.w1r, 0.48),
            (p.w2, 0.32),
            (p.w3e, 0.08),
            (p.w3r, 0.064),
            (p.w4r, 0.068),
            (p.w5e, 0.612),
            (p.ath_e, 0.932),
            (p.ath_r, 0.932),
            (p.acc_c, 0.6156),
            (p.delta_acc, 0.1156),
        ] {
            close(got, want);
        }
        // d = 1: W1r = W2 = W3r = 0, W3e = 0.4, W4r = 0.1, Ath_e = 0.9, Ath_r = 0.1,
        // Acc_c = (0.6 * 0.7 + 0.4 * 0.5) * 0.9 = 0.558.
        let p = evaluate(&a, 1.0);
        for (got, want) in [
            (p.w1r, 0.0),
            (p.w2, 0.0),
            (p.w3e, 0.4),
            (p.w3r, 0.0),
            (p.w4r, 0.1),
            (p.ath_e, 0.9),
            (p.ath_r, 0.1),
            (p.acc_c, 0.558),
        ] {
            close(got, want);
        }
        let b = PaperInputs {
            w1e: 0.3,
            acc_e1: 0.45,
            acc_e2: 0.35,
            p_block: 0.02,
            acc_pp: 0.35,
        };
        // d = 0.2: W1r = 0.24, W2 = 0.56, W3e = 0.14, W3r = 0.112, W4r = 0.02 * 0.44 = 0.0088,
        // Ath_e = 0.9912, Ath_r = 0.9208, Acc_c = (0.86 * 0.45 + 0.14 * 0.35) * 0.98 = 0.42728.
        let p = evaluate(&b, 0.2);
        for (got, want) in [
            (p.w1r, 0.24),
            (p.w2, 0.56),
            (p.w3e, 0.14),
            (p.w3r, 0.112),
            (p.w4r, 0.0088),
            (p.ath_e, 0.9912),
            (p.ath_r, 0.9208),
            (p.acc_c, 0.42728),
        ] {
            close(got, want);
        }
        // d = 1: W3e = 0.7, W4r = 0.02, Ath_e = 0.98, Ath_r = 0.02,
        // Acc_c = (0.3 * 0.45 + 0.7 * 0.35) * 0.98 = 0.3724.
        let p = evaluate(&b, 1.0);
        for (got, want) in [
            (p.w3e, 0.7),
            (p.w4r, 0.02),
            (p.ath_e, 0.98),
            (p.ath_r, 0.02),
            (p.acc_c, 0.3724),
            (p.delta_acc, 0.0224),
        ] {
            close(got, want);
        }
    }

    #[test]
    fn inputs_from_calibration_cells() {
        let c = CalibrationCells {
            p_agree: 0.5,
            agree_correct: 0.4,
            acc_union: 0.65,
            acc_pp: 0.55,
            ..CalibrationCells::default()
        };
        let x = PaperInputs::of(&c, 0.03, W1Reading::Agree);
        assert_eq!(
            (x.w1e, x.acc_e1, x.acc_e2, x.p_block),
            (0.5, 0.65, 0.55, 0.03)
        );
        assert_eq!(PaperInputs::of(&c, 0.03, W1Reading::AgreeCorrect).w1e, 0.4);
        assert_eq!(curve(&x).len(), 11);
    }
}
