//! Pearson's correlation with its two-sided p-value, matching `scipy.stats.pearsonr(x, y)`
//! (SciPy 1.17.1, default options).
//!
//! Under the null hypothesis `t = r sqrt(df / (1 - r^2))` with `df = n - 2` follows Student's
//! t distribution, whose two-sided tail is the regularized incomplete beta function
//! `p = I_{df/(df+t^2)}(df/2, 1/2) = I_{1-r^2}(df/2, 1/2)`. SciPy writes the same law as a beta
//! distribution of `r` on (-1, 1) with `a = b = n/2 - 1`, i.e. `p = 2 I_{(1-|r|)/2}(a, a)`; we
//! evaluate that form because `(1 - |r|)/2` is exact where `1 - r^2` would cancel near `|r| = 1`.
//! Constant input gives NaN `r` and `p` (SciPy warns and does the same); `n = 2` gives
//! `r = +-1`, `p = 1`.

use super::special::betainc;
use super::StatsError;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PearsonResult {
    pub r: f64,
    pub pvalue: f64,
    pub n: usize,
}

pub fn pearsonr(x: &[f64], y: &[f64]) -> Result<PearsonResult, StatsError> {
    if x.len() != y.len() {
        return Err(StatsError::LengthMismatch {
            what: "pearsonr",
            x: x.len(),
            y: y.len(),
        });
    }
    let n = x.len();
    if n < 2 {
        return Err(StatsError::TooFew {
            what: "pearsonr",
            n,
            need: 2,
        });
    }
    for v in [x, y] {
        if let Some(i) = v.iter().position(|a| !a.is_finite()) {
            return Err(StatsError::NonFinite {
                what: "pearsonr",
                index: i,
            });
        }
    }
    let constant = |v: &[f64]| v.iter().all(|a| *a == v[0]);
    if constant(x) || constant(y) {
        return Ok(PearsonResult {
            r: f64::NAN,
            pvalue: f64::NAN,
            n,
        });
    }
    let nf = n as f64;
    let mx = x.iter().sum::<f64>() / nf;
    let my = y.iter().sum::<f64>() / nf;
    let xm: Vec<f64> = x.iter().map(|a| a - mx).collect();
    let ym: Vec<f64> = y.iter().map(|a| a - my).collect();
    // Scale before squaring, as SciPy does, so huge values cannot overflow.
    let norm = |v: &[f64]| {
        let m = v.iter().fold(0.0f64, |a, b| a.max(b.abs()));
        m * v.iter().map(|a| (a / m).powi(2)).sum::<f64>().sqrt()
    };
    let (nx, ny) = (norm(&xm), norm(&ym));
    let r: f64 = xm
        .iter()
        .zip(&ym)
        .map(|(a, b)| (a / nx) * (b / ny))
        .sum::<f64>()
        .clamp(-1.0, 1.0);
    if n == 2 {
        return Ok(PearsonResult {
            r: r.round(),
            pvalue: 1.0,
            n,
        });
    }
    let a = nf / 2.0 - 1.0;
    let pvalue = (2.0 * betainc(a, a, (1.0 - r.abs()) / 2.0)).min(1.0);
    Ok(PearsonResult { r, pvalue, n })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn perfect_and_null_correlations() {
        let x = [1.0, 2.0, 3.0, 4.0, 5.0];
        let r = pearsonr(&x, &[2.0, 4.0, 6.0, 8.0, 10.0]).unwrap();
        assert!((r.r - 1.0).abs() < 1e-15);
        assert!(r.pvalue < 1e-10);
        let r = pearsonr(&x, &[5.0, 4.0, 3.0, 2.0, 1.0]).unwrap();
        assert!((r.r + 1.0).abs() < 1e-15);
        // A symmetric pattern has r = 0 exactly and p = 1.
        let r = pearsonr(&[-2.0, -1.0, 0.0, 1.0, 2.0], &[4.0, 1.0, 0.0, 1.0, 4.0]).unwrap();
        assert!(r.r.abs() < 1e-15);
        assert!((r.pvalue - 1.0).abs() < 1e-12);
    }

    #[test]
    fn p_value_agrees_with_the_t_form() {
        // p = I_{1-r^2}(df/2, 1/2): the Student-t tail, computed the other way.
        let x = [0.3, 1.2, 2.9, 3.1, 4.4, 5.0, 7.7, 8.1];
        let y = [1.0, 0.7, 2.5, 4.2, 3.3, 6.1, 5.9, 9.0];
        let res = pearsonr(&x, &y).unwrap();
        let df = (x.len() - 2) as f64;
        let t_form = betainc(df / 2.0, 0.5, 1.0 - res.r * res.r);
        assert!(((res.pvalue - t_form) / t_form).abs() < 1e-10);
    }

    #[test]
    fn degenerate_inputs() {
        assert!(pearsonr(&[1.0, 1.0, 1.0], &[1.0, 2.0, 3.0])
            .unwrap()
            .r
            .is_nan());
        let r = pearsonr(&[1.0, 2.0], &[3.0, 1.0]).unwrap();
        assert_eq!((r.r, r.pvalue), (-1.0, 1.0));
        assert!(pearsonr(&[1.0], &[1.0]).is_err());
        assert!(pearsonr(&[1.0, 2.0], &[1.0]).is_err());
        assert!(pearsonr(&[1.0, f64::INFINITY], &[1.0, 2.0]).is_err());
    }
}
