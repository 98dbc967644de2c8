//! The statistics of the study: the Wilcoxon signed-rank test and Pearson's correlation as
//! SciPy computes them, the special functions behind them, descriptive summaries, and the
//! disparity d-index model of the Co-FB tree.

pub mod dindex;
pub mod paper_model;
pub mod pearson;
pub mod special;
pub mod wilcoxon;

#[cfg(test)]
mod scipy_check;

pub use pearson::pearsonr;
pub use wilcoxon::wilcoxon;

use serde::{Deserialize, Serialize};
use thiserror::Error;

#[derive(Debug, Error, PartialEq)]
pub enum StatsError {
    #[error("{what}: x has {x} values but y has {y}; the samples must be paired")]
    LengthMismatch {
        what: &'static str,
        x: usize,
        y: usize,
    },
    #[error("{what}: value {index} is NaN or infinite")]
    NonFinite { what: &'static str, index: usize },
    #[error("{what}: {n} observations, at least {need} are needed")]
    TooFew {
        what: &'static str,
        n: usize,
        need: usize,
    },
}

/// Mean and sample standard deviation (ddof = 1) of a set of values.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub n: usize,
    pub mean: f64,
    /// Sample standard deviation (n - 1 in the denominator); NaN (JSON null) for fewer than two
    /// values, where it is undefined.
    pub sd: f64,
    pub min: f64,
    pub max: f64,
}

impl Summary {
    /// "mean +- sd" for tables, "mean +- n/a (n = 1)" where the SD is undefined.
    pub fn pm(&self) -> String {
        if !self.mean.is_finite() {
            "n/a".into()
        } else if self.sd.is_finite() {
            format!("{:.2} +- {:.2}", self.mean, self.sd)
        } else {
            format!("{:.2} +- n/a (n = {})", self.mean, self.n)
        }
    }

    /// The SD for prose: "n/a (n = 1)" where it is undefined.
    pub fn sd_text(&self) -> String {
        if self.sd.is_finite() {
            format!("{:.2}", self.sd)
        } else {
            format!("n/a (n = {})", self.n)
        }
    }

    pub fn of(v: &[f64]) -> Summary {
        let n = v.len();
        if n == 0 {
            return Summary {
                n,
                mean: f64::NAN,
                sd: f64::NAN,
                min: f64::NAN,
                max: f64::NAN,
            };
        }
        let mean = v.iter().sum::<f64>() / n as f64;
        let sd = if n > 1 {
            (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
        } else {
            f64::NAN
        };
        Summary {
            n,
            mean,
            sd,
            min: v.iter().copied().fold(f64::INFINITY, f64::min),
            max: v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summary_of_known_values() {
        let s = Summary::of(&[2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0]);
        assert_eq!(s.mean, 5.0);
        assert!((s.sd - (32.0f64 / 7.0).sqrt()).abs() < 1e-15);
        assert_eq!((s.min, s.max), (2.0, 9.0));
        assert!(Summary::of(&[3.0]).sd.is_nan());
        assert!(Summary::of(&[]).mean.is_nan());
    }
}
