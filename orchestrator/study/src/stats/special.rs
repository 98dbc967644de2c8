//! The special functions the tests need, in plain f64: log-gamma, the complementary error
//! function, the standard normal tail and the regularized incomplete beta function.
//!
//! Each is written for accuracy near machine precision over the range the study uses (the
//! SciPy cross-check demands 1e-9 relative on p-values), not for speed.

use std::f64::consts::PI;

/// Lanczos coefficients for g = 7, n = 9 (relative error below 1e-15 for positive arguments).
const LANCZOS_G: f64 = 7.0;
const LANCZOS: [f64; 9] = [
    0.999_999_999_999_809_9,
    676.520_368_121_885_1,
    -1_259.139_216_722_402_8,
    771.323_428_777_653_1,
    -176.615_029_162_140_6,
    12.507_343_278_686_905,
    -0.138_571_095_265_720_12,
    9.984_369_578_019_572e-6,
    1.505_632_735_149_311_6e-7,
];

/// `ln Γ(z)` for `z > 0` (NaN otherwise).
pub fn ln_gamma(z: f64) -> f64 {
    if z.is_nan() || z <= 0.0 {
        return f64::NAN;
    }
    if z < 0.5 {
        // Γ(z) = Γ(z + 1) / z keeps the Lanczos sum in its accurate range.
        return ln_gamma(z + 1.0) - z.ln();
    }
    let z = z - 1.0;
    let mut x = LANCZOS[0];
    for (i, c) in LANCZOS.iter().enumerate().skip(1) {
        x += c / (z + i as f64);
    }
    let t = z + LANCZOS_G + 0.5;
    0.5 * (2.0 * PI).ln() + (z + 0.5) * t.ln() - t + x.ln()
}

/// The complementary error function `erfc(x) = 1 - erf(x)`, accurate in relative terms in the
/// upper tail (where p-values live).
pub fn erfc(x: f64) -> f64 {
    if x.is_nan() {
        return f64::NAN;
    }
    if x < 0.0 {
        return 2.0 - erfc(-x);
    }
    if x < 2.5 {
        1.0 - erf_series(x)
    } else {
        erfc_continued_fraction(x)
    }
}

/// `erf(x) = 2/sqrt(pi) exp(-x^2) sum_n 2^n x^(2n+1) / (1*3*...*(2n+1))`: every term is
/// positive, so there is no cancellation for moderate `x`.
fn erf_series(x: f64) -> f64 {
    let x2 = 2.0 * x * x;
    let mut term = x;
    let mut sum = x;
    let mut n = 0.0;
    while term > 1e-17 * sum {
        n += 1.0;
        term *= x2 / (2.0 * n + 1.0);
        sum += term;
        if n > 500.0 {
            break;
        }
    }
    2.0 / PI.sqrt() * (-x * x).exp() * sum
}

/// `erfc(x) = exp(-x^2)/sqrt(pi) * 1/(x + (1/2)/(x + 1/(x + (3/2)/(x + ...))))`, evaluated with
/// the modified Lentz algorithm; converges fast for `x >= 2.5`.
fn erfc_continued_fraction(x: f64) -> f64 {
    const TINY: f64 = 1e-300;
    let mut f = x;
    let mut c = x;
    let mut d = 0.0;
    for k in 1..2000 {
        let a = k as f64 / 2.0;
        d = x + a * d;
        if d.abs() < TINY {
            d = TINY;
        }
        c = x + a / c;
        if c.abs() < TINY {
            c = TINY;
        }
        d = 1.0 / d;
        let delta = c * d;
        f *= delta;
        if (delta - 1.0).abs() < 1e-16 {
            break;
        }
    }
    (-x * x).exp() / PI.sqrt() / f
}

/// The standard normal CDF, SciPy's `special.ndtr`.
pub fn ndtr(z: f64) -> f64 {
    0.5 * erfc(-z / std::f64::consts::SQRT_2)
}

/// The regularized incomplete beta function `I_x(a, b)` for `a, b > 0`, `0 <= x <= 1`.
pub fn betainc(a: f64, b: f64, x: f64) -> f64 {
    if !(a > 0.0 && b > 0.0) || x.is_nan() || !(0.0..=1.0).contains(&x) {
        return f64::NAN;
    }
    if x == 0.0 {
        return 0.0;
    }
    if x == 1.0 {
        return 1.0;
    }
    let ln_front = ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * x.ln() + b * (-x).ln_1p();
    let front = ln_front.exp();
    // The continued fraction converges fast only below the mean; use the symmetry
    // I_x(a, b) = 1 - I_{1-x}(b, a) above it.
    if x < (a + 1.0) / (a + b + 2.0) {
        front * beta_cf(a, b, x) / a
    } else {
        1.0 - front * beta_cf(b, a, 1.0 - x) / b
    }
}

/// The continued fraction of the incomplete beta function (modified Lentz).
fn beta_cf(a: f64, b: f64, x: f64) -> f64 {
    const TINY: f64 = 1e-300;
    let qab = a + b;
    let qap = a + 1.0;
    let qam = a - 1.0;
    let mut c = 1.0;
    let mut d = 1.0 - qab * x / qap;
    if d.abs() < TINY {
        d = TINY;
    }
    d = 1.0 / d;
    let mut h = d;
    for m in 1..10_000 {
        let m = m as f64;
        let m2 = 2.0 * m;
        let aa = m * (b - m) * x / ((qam + m2) * (a + m2));
        d = 1.0 + aa * d;
        if d.abs() < TINY {
            d = TINY;
        }
        c = 1.0 + aa / c;
        if c.abs() < TINY {
            c = TINY;
        }
        d = 1.0 / d;
        h *= d * c;
        let aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2));
        d = 1.0 + aa * d;
        if d.abs() < TINY {
            d = TINY;
        }
        c = 1.0 + aa / c;
        if c.abs() < TINY {
            c = TINY;
        }
        d = 1.0 / d;
        let delta = d * c;
        h *= delta;
        if (delta - 1.0).abs() < 1e-16 {
            break;
        }
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rel(a: f64, b: f64) -> f64 {
        ((a - b) / b).abs()
    }

    #[test]
    fn ln_gamma_at_known_points() {
        assert!(ln_gamma(1.0).abs() < 1e-15);
        assert!(ln_gamma(2.0).abs() < 1e-15);
        assert!(rel(ln_gamma(0.5), 0.5 * PI.ln()) < 1e-14);
        // ln(10!) = ln(3628800)
        assert!(rel(ln_gamma(11.0), 3_628_800f64.ln()) < 1e-14);
        assert!(rel(ln_gamma(0.1), 2.252_712_651_734_206) < 1e-13);
        assert!(ln_gamma(0.0).is_nan() && ln_gamma(-1.0).is_nan());
    }

    #[test]
    fn erfc_against_reference_values() {
        // Values from the closed forms / tables (Abramowitz & Stegun 7.1).
        assert!(rel(erfc(0.5), 0.479_500_122_186_953_5) < 1e-14);
        assert!(rel(erfc(1.0), 0.157_299_207_050_285_13) < 1e-14);
        assert!(rel(erfc(2.0), 0.004_677_734_981_047_266) < 1e-13);
        assert!(rel(erfc(3.0), 2.209_049_699_858_544e-5) < 1e-13);
        assert!(rel(erfc(5.0), 1.537_459_794_428_034_8e-12) < 1e-12);
        assert!(rel(erfc(-1.0), 2.0 - 0.157_299_207_050_285_13) < 1e-15);
        assert_eq!(erfc(0.0), 1.0);
        // Continuity across the switch between series and continued fraction.
        let lo = erfc(2.5 - 1e-12);
        let hi = erfc(2.5);
        assert!(rel(lo, hi) < 1e-10, "{lo} {hi}");
    }

    #[test]
    fn ndtr_is_symmetric_and_has_the_right_quantiles() {
        assert!((ndtr(0.0) - 0.5).abs() < 1e-16);
        assert!(rel(ndtr(-1.959_963_984_540_054), 0.025) < 1e-12);
        for z in [-3.0, -1.0, 0.3, 2.0] {
            assert!((ndtr(z) + ndtr(-z) - 1.0).abs() < 1e-15);
        }
    }

    #[test]
    fn betainc_special_cases() {
        // I_x(1, 1) = x; I_x(a, 1) = x^a; I_x(1, b) = 1 - (1-x)^b.
        for x in [0.01, 0.3, 0.5, 0.9] {
            assert!(rel(betainc(1.0, 1.0, x), x) < 1e-14);
            assert!(rel(betainc(2.5, 1.0, x), x.powf(2.5)) < 1e-13);
            assert!(rel(betainc(1.0, 3.0, x), 1.0 - (1.0 - x).powi(3)) < 1e-13);
            // Symmetry.
            assert!((betainc(2.0, 3.5, x) + betainc(3.5, 2.0, 1.0 - x) - 1.0).abs() < 1e-14);
        }
        // I_{1/2}(a, a) = 1/2.
        assert!((betainc(4.5, 4.5, 0.5) - 0.5).abs() < 1e-14);
        assert_eq!(betainc(2.0, 2.0, 0.0), 0.0);
        assert_eq!(betainc(2.0, 2.0, 1.0), 1.0);
        assert!(betainc(2.0, 2.0, 1.5).is_nan());
        assert!(betainc(0.0, 2.0, 0.5).is_nan());
    }
}
