//! The two feature sets of Section 2.2 of the paper, computed per trial in `f64`:
//!
//! - **FC** (functional connectivity): the Pearson correlation of every channel pair `i < j`,
//!   row-major upper triangle, `N(N-1)/2` features. The diagonal is left out because its
//!   rounding noise around 1.0 is a near-constant column that breaks LDA.
//! - **BP** (band power): the periodogram of every channel with the semantics of
//!   `scipy.signal.periodogram(window='boxcar', detrend='constant', scaling='density')`, summed
//!   over the bins with `lo <= f <= hi` (both edges inclusive) times the bin width, for the bands
//!   delta 1-4, theta 4-7, alpha 8-13, beta 14-30 and gamma 30-100 Hz, `hi` capped at Nyquist.
//!   `5N` features, band-major: `[delta ch0..chN-1, theta ch0.., ...]`.
//!
//! The frequency grid is computed exactly as NumPy's `rfftfreq(n, 1/fs)` does
//! (`k * (1 / (n * (1/fs)))`) so that a bin sitting on a band edge is included or excluded
//! the same way as in the reference implementation.

use crate::trials::Trials;
use rustfft::num_complex::Complex;
use rustfft::FftPlanner;

/// The five bands of the paper, `(name, lo, hi)` in Hz.
pub const BANDS: [(&str, f64, f64); 5] = [
    ("delta", 1.0, 4.0),
    ("theta", 4.0, 7.0),
    ("alpha", 8.0, 13.0),
    ("beta", 14.0, 30.0),
    ("gamma", 30.0, 100.0),
];

/// A dense row-major matrix of features: one row per trial.
#[derive(Debug, Clone, PartialEq)]
pub struct Features {
    pub n_rows: usize,
    pub n_cols: usize,
    pub data: Vec<f64>,
}

impl Features {
    pub fn row(&self, r: usize) -> &[f64] {
        &self.data[r * self.n_cols..(r + 1) * self.n_cols]
    }

    /// Whether every value is finite (a flat channel makes its correlations NaN).
    pub fn all_finite(&self) -> bool {
        self.data.iter().all(|v| v.is_finite())
    }
}

/// Sum of `v` in `f64` with eight independent accumulators: the loop vectorises (a single
/// running sum is a serial chain of dependent adds, which dominated the feature time), and the
/// split is a partial pairwise summation, closer to NumPy's than one running sum.
fn sum_f32(v: &[f32]) -> f64 {
    let mut acc = [0.0f64; 8];
    let chunks = v.chunks_exact(8);
    let tail: f64 = chunks.remainder().iter().map(|&x| f64::from(x)).sum();
    for c in chunks {
        for (a, &x) in acc.iter_mut().zip(c) {
            *a += f64::from(x);
        }
    }
    combine8(acc) + tail
}

fn combine8(a: [f64; 8]) -> f64 {
    ((a[0] + a[4]) + (a[2] + a[6])) + ((a[1] + a[5]) + (a[3] + a[7]))
}

/// `dst = src - mean(src)` in `f64`; returns the sum of squares of `dst`.
fn center_into(src: &[f32], dst: &mut [f64]) -> f64 {
    let mean = sum_f32(src) / src.len() as f64;
    let mut acc = [0.0f64; 8];
    let mut d8 = dst.chunks_exact_mut(8);
    let mut s8 = src.chunks_exact(8);
    for (d, s) in (&mut d8).zip(&mut s8) {
        for ((a, o), &x) in acc.iter_mut().zip(d.iter_mut()).zip(s) {
            *o = f64::from(x) - mean;
            *a += *o * *o;
        }
    }
    let mut tail = 0.0;
    for (o, &x) in d8.into_remainder().iter_mut().zip(s8.remainder()) {
        *o = f64::from(x) - mean;
        tail += *o * *o;
    }
    combine8(acc) + tail
}

/// Number of FC features for `n_channels` channels.
pub fn n_fc(n_channels: usize) -> usize {
    n_channels * n_channels.saturating_sub(1) / 2
}

/// `g[i, j] = x_i . x_j` for all channel pairs of the channel-major block `x` (`n_ch` rows
/// of `s` samples), `g` row-major `n_ch x n_ch`: one GEMM `X X^T` straight on the buffer, the
/// second operand being the same memory read with swapped strides. (Splitting it into 8-row
/// blocks to skip the tiles below the diagonal measured slower: more packing, more calls.)
/// matrixmultiply is called directly because nalgebra's small-matrix fallback mishandles
/// views with a non-unit row stride.
fn gram(x: &[f64], n_ch: usize, s: usize, g: &mut [f64]) {
    assert!(x.len() >= n_ch * s && g.len() >= n_ch * n_ch);
    // SAFETY: A = x as n_ch x s (row stride s, column stride 1) and B = x^T as s x n_ch (row
    // stride 1, column stride s) read at most x[(n_ch - 1) * s + s - 1] < n_ch * s <= x.len();
    // C = g as n_ch x n_ch (row stride n_ch) writes at most g[n_ch^2 - 1]; both bounds are
    // asserted above, and C does not overlap A/B (distinct borrows).
    unsafe {
        matrixmultiply::dgemm(
            n_ch,
            s,
            n_ch,
            1.0,
            x.as_ptr(),
            s as isize,
            1,
            x.as_ptr(),
            1,
            s as isize,
            0.0,
            g.as_mut_ptr(),
            n_ch as isize,
            1,
        );
    }
}

/// FC features of every trial (see the module doc).
pub fn fc_features(trials: &Trials) -> Features {
    let (n_ch, s, n_t) = (trials.n_channels(), trials.n_samples, trials.n_trials());
    let d = n_fc(n_ch);
    let mut out = vec![0.0; n_t * d];
    let mut buf = vec![0.0; n_ch * s];
    let mut sd = vec![0.0; n_ch];
    let mut g = vec![0.0; n_ch * n_ch];
    for t in 0..n_t {
        for (c, (dst, sdc)) in buf.chunks_exact_mut(s).zip(sd.iter_mut()).enumerate() {
            *sdc = center_into(trials.channel(t, c), dst).sqrt();
        }
        // The channel cross-products as GEMMs (matrixmultiply picks AVX/FMA kernels at run
        // time) straight on the centred buffer: no transposed copy, no allocation per trial.
        gram(&buf, n_ch, s, &mut g);
        let row = &mut out[t * d..(t + 1) * d];
        let mut k = 0;
        for i in 0..n_ch {
            for j in i + 1..n_ch {
                row[k] = g[i * n_ch + j] / (sd[i] * sd[j]);
                k += 1;
            }
        }
    }
    Features {
        n_rows: n_t,
        n_cols: d,
        data: out,
    }
}

/// The periodogram frequency grid and, per band, the inclusive bin range it sums.
#[derive(Debug, Clone)]
pub struct BandPlan {
    pub n: usize,
    pub df: f64,
    /// Per band: the bin indices with `lo <= f <= min(hi, fs/2)`.
    pub bins: Vec<Vec<usize>>,
    /// `1 / (fs * n)`: the density scaling of a boxcar window.
    pub scale: f64,
}

impl BandPlan {
    pub fn new(fs: f64, n: usize) -> BandPlan {
        let val = 1.0 / (n as f64 * (1.0 / fs));
        let n_bins = n / 2 + 1;
        let freqs: Vec<f64> = (0..n_bins).map(|k| k as f64 * val).collect();
        let nyq = fs / 2.0;
        let bins = BANDS
            .iter()
            .map(|&(_, lo, hi)| {
                let hi = hi.min(nyq);
                (0..n_bins)
                    .filter(|&k| freqs[k] >= lo && freqs[k] <= hi)
                    .collect()
            })
            .collect();
        BandPlan {
            n,
            df: if n_bins > 1 { freqs[1] - freqs[0] } else { val },
            bins,
            scale: 1.0 / (fs * n as f64),
        }
    }
}

/// Number of BP features for `n_channels` channels.
pub fn n_bp(n_channels: usize) -> usize {
    BANDS.len() * n_channels
}

/// `sum_k w_k |A_k|^2` and `sum_k w_k |B_k|^2` over the bins `lo..hi` of the two real
/// channels `a` (real part) and `b` (imaginary part) packed into one complex transform `z`:
/// `A_k = (Z_k + conj Z_{n-k}) / 2`, `B_k = (Z_k - conj Z_{n-k}) / 2i`. `w_k` is the one-sided
/// doubling: 1 at DC and (even `n`) Nyquist, 2 elsewhere. Both include the `1/4`.
fn pair_band_sums(z: &[Complex<f64>], lo: usize, hi: usize) -> (f64, f64) {
    let n = z.len();
    let mag2 = |k: usize| {
        let zk = z[k];
        let zn = z[(n - k) % n];
        let (sr, di) = (zk.re + zn.re, zk.im - zn.im);
        let (dr, si) = (zk.re - zn.re, zk.im + zn.im);
        (sr * sr + di * di, dr * dr + si * si)
    };
    let (mut lo, mut hi) = (lo, hi);
    let (mut sa, mut sb) = (0.0, 0.0);
    // The unit-weight edge bins outside the loop, so the loop has neither a branch nor a
    // modulo and its four accumulators run independently.
    if lo == 0 && hi > 0 {
        let (a, b) = mag2(0);
        sa += a;
        sb += b;
        lo = 1;
    }
    if n.is_multiple_of(2) && hi == n / 2 + 1 && lo < hi {
        let (a, b) = mag2(n / 2);
        sa += a;
        sb += b;
        hi = n / 2;
    }
    let mut acc = [0.0f64; 4];
    let mut k = lo;
    while k + 1 < hi {
        let (zk0, zk1) = (z[k], z[k + 1]);
        let (zn0, zn1) = (z[n - k], z[n - k - 1]);
        let (sr0, di0, dr0, si0) = (
            zk0.re + zn0.re,
            zk0.im - zn0.im,
            zk0.re - zn0.re,
            zk0.im + zn0.im,
        );
        let (sr1, di1, dr1, si1) = (
            zk1.re + zn1.re,
            zk1.im - zn1.im,
            zk1.re - zn1.re,
            zk1.im + zn1.im,
        );
        acc[0] += sr0 * sr0 + di0 * di0;
        acc[1] += dr0 * dr0 + si0 * si0;
        acc[2] += sr1 * sr1 + di1 * di1;
        acc[3] += dr1 * dr1 + si1 * si1;
        k += 2;
    }
    if k < hi {
        let (a, b) = mag2(k);
        acc[0] += a;
        acc[1] += b;
    }
    (
        0.25 * (sa + 2.0 * (acc[0] + acc[2])),
        0.25 * (sb + 2.0 * (acc[1] + acc[3])),
    )
}

/// BP features of every trial (see the module doc).
pub fn bp_features(trials: &Trials) -> Features {
    let (n_ch, s, n_t) = (trials.n_channels(), trials.n_samples, trials.n_trials());
    let plan = BandPlan::new(trials.fs, s);
    let d = n_bp(n_ch);
    let mut out = vec![0.0; n_t * d];
    // Bins of a band are contiguous (the grid is increasing): keep them as ranges.
    let ranges: Vec<(usize, usize)> = plan
        .bins
        .iter()
        .map(|b| match (b.first(), b.last()) {
            (Some(&lo), Some(&hi)) => (lo, hi + 1),
            _ => (0, 0),
        })
        .collect();
    let fft = FftPlanner::<f64>::new().plan_fft_forward(s.max(1));
    let mut scratch = vec![Complex::new(0.0, 0.0); fft.get_inplace_scratch_len()];
    let mut z = vec![Complex::new(0.0, 0.0); s.max(1)];
    let unit = plan.scale * plan.df;
    for t in 0..n_t {
        let row = &mut out[t * d..(t + 1) * d];
        for c in (0..n_ch).step_by(2) {
            // Two real channels per complex FFT (z = a + i b), each mean-removed while it is
            // converted to f64; an odd last channel gets b = 0.
            let a = trials.channel(t, c);
            let ma = sum_f32(a) / s as f64;
            let pair = c + 1 < n_ch;
            if pair {
                let b = trials.channel(t, c + 1);
                let mb = sum_f32(b) / s as f64;
                for (zi, (&x, &y)) in z.iter_mut().zip(a.iter().zip(b)) {
                    *zi = Complex::new(f64::from(x) - ma, f64::from(y) - mb);
                }
            } else {
                for (zi, &x) in z.iter_mut().zip(a) {
                    *zi = Complex::new(f64::from(x) - ma, 0.0);
                }
            }
            fft.process_with_scratch(&mut z, &mut scratch);
            for (band, &(lo, hi)) in ranges.iter().enumerate() {
                let (sa, sb) = pair_band_sums(&z, lo, hi);
                row[band * n_ch + c] = sa * unit;
                if pair {
                    row[band * n_ch + c + 1] = sb * unit;
                }
            }
        }
    }
    Features {
        n_rows: n_t,
        n_cols: d,
        data: out,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trials(fs: f64, n_ch: usize, s: usize, f: impl Fn(usize, usize, usize) -> f32) -> Trials {
        let n_t = 3;
        let mut data = Vec::new();
        for t in 0..n_t {
            for c in 0..n_ch {
                for i in 0..s {
                    data.push(f(t, c, i));
                }
            }
        }
        Trials {
            fs,
            channels: (0..n_ch).map(|c| format!("E{c}")).collect(),
            n_samples: s,
            data,
            labels: vec![0; n_t],
        }
    }

    #[test]
    fn fc_of_scaled_and_negated_copies() {
        let tr = trials(100.0, 3, 64, |t, c, i| {
            let base = ((i * 7 + t) % 11) as f32 - 5.0;
            match c {
                0 => base,
                1 => 3.0 * base + 2.0,
                _ => -base,
            }
        });
        let f = fc_features(&tr);
        assert_eq!(f.n_cols, 3);
        for r in 0..3 {
            let row = f.row(r);
            assert!((row[0] - 1.0).abs() < 1e-12);
            assert!((row[1] + 1.0).abs() < 1e-12);
            assert!((row[2] + 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn bp_of_a_sinusoid_lands_in_its_band_with_parseval_power() {
        // A 10 Hz sinusoid of amplitude 2 has power 2 (A^2/2), all in the alpha band.
        for (n_ch, s) in [(3, 200), (2, 201)] {
            let fs = 200.0;
            let tr = trials(fs, n_ch, s, |_, c, i| {
                let t = i as f64 / fs;
                let amp = 2.0 * (c + 1) as f64;
                (amp * (2.0 * std::f64::consts::PI * 10.0 * t).sin()) as f32 + 5.0
            });
            let f = bp_features(&tr);
            assert_eq!(f.n_cols, 5 * n_ch);
            for c in 0..n_ch {
                let amp = 2.0 * (c + 1) as f64;
                let alpha = f.row(0)[2 * n_ch + c];
                // Leakage for the odd length spreads power over neighbours inside the band.
                assert!(
                    (alpha - amp * amp / 2.0).abs() < 0.05 * amp * amp,
                    "{s} {c} {alpha}"
                );
                let delta = f.row(0)[c];
                assert!(delta < 0.02 * amp * amp, "{delta}");
            }
        }
    }

    #[test]
    fn band_plan_matches_numpy_grid_and_caps_at_nyquist() {
        let p = BandPlan::new(250.0, 750);
        assert_eq!(p.df, 1.0 / (750.0 * (1.0 / 250.0)));
        // 4 Hz is bin 12 and belongs to both delta and theta (edges inclusive).
        assert_eq!(*p.bins[0].last().unwrap(), 12);
        assert_eq!(p.bins[1][0], 12);
        let p = BandPlan::new(160.0, 640);
        // Gamma stops at 80 Hz (Nyquist, bin 320, included and not doubled).
        assert_eq!(*p.bins[4].last().unwrap(), 320);
        // Nyquist counts once, every other bin twice (one-sided density).
        let mut z = vec![Complex::new(0.0, 0.0); 640];
        z[320] = Complex::new(1.0, 0.0);
        assert_eq!(pair_band_sums(&z, 300, 321), (1.0, 0.0));
        z[320] = Complex::new(0.0, 0.0);
        z[319] = Complex::new(1.0, 0.0);
        assert_eq!(pair_band_sums(&z, 300, 321), (0.5, 0.5));
    }
}
