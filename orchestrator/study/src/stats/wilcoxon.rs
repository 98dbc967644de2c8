//! The Wilcoxon signed-rank test, matching `scipy.stats.wilcoxon(x, y)` with its default options
//! in SciPy 1.17.1 (pinned in scripts/requirements.txt): `zero_method="wilcox"`,
//! `correction=False`, `alternative="two-sided"`, `method="auto"`.
//!
//! The branches, read from `scipy/stats/_wilcoxon.py` of that release:
//! - `d = x - y`; zero differences are dropped from the ranking ("wilcox"), but the choice of
//!   method below looks at the full length `n` and at whether any zero occurred.
//! - The statistic reported is `min(r_plus, r_minus)`; ranks are average ranks of `|d|`.
//! - `n > 50`: normal approximation. Otherwise, without ties (among the non-zero `|d|`) and
//!   without zeros: the exact null distribution of `r_plus` (`2 * min(sf, cdf)`). With ties or
//!   zeros and `n <= 13`: SciPy's permutation test, which for `2^n <= 9999` enumerates every sign
//!   flip of `d` (so it is exact and deterministic) and returns `2 * min(#{T <= t}, #{T >= t}) /
//!   2^n`; we count the same sign flips with a subset-sum recursion. With ties or zeros and
//!   `13 < n <= 50`: normal approximation.
//! - Normal approximation: `z = (r_plus - m) / se`, `m = c(c+1)/4`,
//!   `se = sqrt((c(c+1)(2c+1) - sum(t^3 - t)/2) / 24)` over the `c` non-zero differences and the
//!   tie-group sizes `t`; `p = 2 * Phi(-|z|)`; no continuity correction. All-zero `d` gives
//!   `se = 0` and a NaN p-value, as in SciPy.
//! - Empty input gives NaN statistic and p-value; a single zero difference is an error in SciPy
//!   (the permutation test needs two observations) and here.

use super::special::ndtr;
use super::StatsError;
use serde::{Deserialize, Serialize};

/// How the p-value was computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// The exact null distribution (no ties, no zeros, n <= 50).
    Exact,
    /// Every sign flip enumerated (ties or zeros, n <= 13).
    Permutation,
    /// The normal approximation with tie correction.
    Asymptotic,
    /// Empty input: nothing to test.
    None,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WilcoxonResult {
    /// `min(r_plus, r_minus)`, SciPy's two-sided `statistic`.
    pub statistic: f64,
    pub pvalue: f64,
    pub method: Method,
    /// Number of pairs.
    pub n: usize,
    /// Pairs with a zero difference.
    pub n_zero: usize,
    /// Whether the non-zero `|d|` contain ties.
    pub has_ties: bool,
    pub r_plus: f64,
    pub r_minus: f64,
}

/// The paired test of `x` against `y`.
pub fn wilcoxon(x: &[f64], y: &[f64]) -> Result<WilcoxonResult, StatsError> {
    if x.len() != y.len() {
        return Err(StatsError::LengthMismatch {
            what: "wilcoxon",
            x: x.len(),
            y: y.len(),
        });
    }
    let d: Vec<f64> = x.iter().zip(y).map(|(a, b)| a - b).collect();
    wilcoxon_diffs(&d)
}

/// The one-sample test of the differences `d`.
pub fn wilcoxon_diffs(d: &[f64]) -> Result<WilcoxonResult, StatsError> {
    if let Some(i) = d.iter().position(|v| !v.is_finite()) {
        return Err(StatsError::NonFinite {
            what: "wilcoxon",
            index: i,
        });
    }
    let n = d.len();
    if n == 0 {
        return Ok(WilcoxonResult {
            statistic: f64::NAN,
            pvalue: f64::NAN,
            method: Method::None,
            n,
            n_zero: 0,
            has_ties: false,
            r_plus: f64::NAN,
            r_minus: f64::NAN,
        });
    }
    let n_zero = d.iter().filter(|v| **v == 0.0).count();
    let nonzero: Vec<f64> = d.iter().copied().filter(|v| *v != 0.0).collect();
    let c = nonzero.len();
    let (ranks2, ties) = doubled_average_ranks(&nonzero);
    let has_ties = ties.iter().any(|t| *t > 1);
    let mut rp2: u64 = 0;
    let mut rm2: u64 = 0;
    for (v, r) in nonzero.iter().zip(&ranks2) {
        if *v > 0.0 {
            rp2 += r;
        } else {
            rm2 += r;
        }
    }
    let r_plus = rp2 as f64 / 2.0;
    let r_minus = rm2 as f64 / 2.0;

    let method = if n > 50 {
        Method::Asymptotic
    } else if !has_ties && n_zero == 0 {
        Method::Exact
    } else if n <= 13 {
        Method::Permutation
    } else {
        Method::Asymptotic
    };
    let pvalue = match method {
        Method::Exact => exact_p(c, rp2 / 2),
        Method::Permutation => {
            if n < 2 {
                return Err(StatsError::TooFew {
                    what: "wilcoxon (permutation branch: a single zero difference)",
                    n,
                    need: 2,
                });
            }
            permutation_p(&ranks2, rp2)
        }
        Method::Asymptotic => {
            let cf = c as f64;
            let mn = cf * (cf + 1.0) * 0.25;
            let tie: f64 = ties.iter().map(|t| (*t as f64).powi(3) - *t as f64).sum();
            let se = ((cf * (cf + 1.0) * (2.0 * cf + 1.0) - tie / 2.0) / 24.0).sqrt();
            let z = (r_plus - mn) / se;
            2.0 * ndtr(-z.abs())
        }
        Method::None => f64::NAN,
    };
    Ok(WilcoxonResult {
        statistic: r_plus.min(r_minus),
        pvalue,
        method,
        n,
        n_zero,
        has_ties,
        r_plus,
        r_minus,
    })
}

/// Twice the average rank of each `|v|` (an integer, so sums stay exact) and the tie-group sizes.
fn doubled_average_ranks(v: &[f64]) -> (Vec<u64>, Vec<usize>) {
    let mut order: Vec<usize> = (0..v.len()).collect();
    order.sort_by(|a, b| v[*a].abs().total_cmp(&v[*b].abs()));
    let mut ranks = vec![0u64; v.len()];
    let mut ties = Vec::new();
    let mut i = 0;
    while i < order.len() {
        let mut j = i + 1;
        while j < order.len() && v[order[j]].abs() == v[order[i]].abs() {
            j += 1;
        }
        // Ranks i+1..=j averaged, doubled: (i + 1 + j).
        for k in &order[i..j] {
            ranks[*k] = (i + 1 + j) as u64;
        }
        ties.push(j - i);
        i = j;
    }
    (ranks, ties)
}

/// Number of sign patterns of ranks `1..=n` for every value of `r_plus` (index = r_plus).
fn signed_rank_counts(n: usize) -> Vec<u64> {
    let max = n * (n + 1) / 2;
    let mut c = vec![0u64; max + 1];
    c[0] = 1;
    for k in 1..=n {
        for s in (k..=k * (k + 1) / 2).rev() {
            c[s] += c[s - k];
        }
    }
    c
}

/// `2 * min(sf(t), cdf(t))` of the exact null distribution with `n` ranks, clipped to 1.
fn exact_p(n: usize, t: u64) -> f64 {
    let counts = signed_rank_counts(n);
    let total = 2f64.powi(i32::try_from(n).unwrap_or(i32::MAX));
    let t = usize::try_from(t).unwrap_or(usize::MAX).min(counts.len());
    let cdf: u64 = counts[..(t + 1).min(counts.len())].iter().sum();
    let sf: u64 = counts[t.min(counts.len())..].iter().sum();
    (2.0 * (cdf.min(sf) as f64) / total).min(1.0)
}

/// The enumerated sign-flip p-value: the null distribution of `2 * r_plus` over all `2^n`
/// flips; flipping a zero changes nothing, so each pattern of the non-zero entries counts
/// `2^n_zero` times, which cancels in the ratio.
fn permutation_p(ranks2: &[u64], observed2: u64) -> f64 {
    let max: u64 = ranks2.iter().sum();
    let len = usize::try_from(max).unwrap_or(0) + 1;
    let mut c = vec![0u64; len];
    c[0] = 1;
    for r in ranks2 {
        let r = usize::try_from(*r).unwrap_or(0);
        for s in (r..len).rev() {
            c[s] += c[s - r];
        }
    }
    let total: u64 = c.iter().sum();
    let obs = usize::try_from(observed2).unwrap_or(0).min(len - 1);
    let less: u64 = c[..=obs].iter().sum();
    let greater: u64 = c[obs..].iter().sum();
    (2.0 * less.min(greater) as f64 / total as f64).min(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_distribution_counts_sum_to_two_to_the_n() {
        for n in 0..=50usize {
            let c = signed_rank_counts(n);
            let s: u64 = c.iter().sum();
            assert_eq!(s, 1u64 << n);
            // Symmetric about n(n+1)/4.
            let m = c.len() - 1;
            for k in 0..=m {
                assert_eq!(c[k], c[m - k]);
            }
        }
    }

    #[test]
    fn textbook_cases() {
        // n = 1, d = 1: p = 1 (SciPy 1.17.1).
        let r = wilcoxon_diffs(&[1.0]).unwrap();
        assert_eq!((r.statistic, r.pvalue, r.method), (0.0, 1.0, Method::Exact));
        // n = 5 all positive, no ties: p = 2 / 32.
        let r = wilcoxon_diffs(&[1.0, 2.0, 3.0, 4.0, 5.0]).unwrap();
        assert_eq!(r.statistic, 0.0);
        assert!((r.pvalue - 0.0625).abs() < 1e-15);
        // Three equal positive differences: permutation, 2 * 1/8.
        let r = wilcoxon_diffs(&[1.0, 1.0, 1.0]).unwrap();
        assert_eq!(r.method, Method::Permutation);
        assert!((r.pvalue - 0.25).abs() < 1e-15);
        // All zeros and n <= 13: every flip gives T = 0, p = 1.
        let r = wilcoxon_diffs(&[0.0, 0.0, 0.0]).unwrap();
        assert_eq!(r.pvalue, 1.0);
        // All zeros and n > 13: the normal approximation has se = 0.
        let r = wilcoxon_diffs(&[0.0; 20]).unwrap();
        assert!(r.pvalue.is_nan());
        assert_eq!(r.method, Method::Asymptotic);
        // A single zero is an error in SciPy too.
        assert!(wilcoxon_diffs(&[0.0]).is_err());
        // Empty: NaN, no error.
        assert!(wilcoxon_diffs(&[]).unwrap().pvalue.is_nan());
    }

    #[test]
    fn bad_input_is_an_error() {
        assert!(matches!(
            wilcoxon(&[1.0, 2.0], &[1.0]),
            Err(StatsError::LengthMismatch { .. })
        ));
        assert!(matches!(
            wilcoxon(&[1.0, f64::NAN], &[0.0, 0.0]),
            Err(StatsError::NonFinite { index: 1, .. })
        ));
    }

    #[test]
    fn swapping_x_and_y_keeps_the_p_value() {
        let x = [3.0, 5.0, 1.0, 8.0, 8.0, 2.0, 7.0, 4.0];
        let y = [1.0, 5.0, 2.0, 3.0, 6.0, 2.0, 1.0, 0.0];
        let a = wilcoxon(&x, &y).unwrap();
        let b = wilcoxon(&y, &x).unwrap();
        assert_eq!(a.pvalue, b.pvalue);
        assert_eq!(a.statistic, b.statistic);
        assert_eq!(a.r_plus, b.r_minus);
    }
}
