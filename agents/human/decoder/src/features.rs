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

use crate::parallel::{for_row_blocks, Threads};
use crate::Trials;
use rustfft::num_complex::Complex;
use rustfft::{Fft, FftDirection, FftPlanner};
use std::sync::Arc;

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

/// Per-thread buffers of the FC features of one trial.
struct FcScratch {
    buf: Vec<f64>,
    sd: Vec<f64>,
    g: Vec<f64>,
}

impl FcScratch {
    fn new(n_ch: usize, s: usize) -> FcScratch {
        FcScratch {
            buf: vec![0.0; n_ch * s],
            sd: vec![0.0; n_ch],
            g: vec![0.0; n_ch * n_ch],
        }
    }

    /// The `n_fc` FC features of trial `t` into `row`.
    fn row(&mut self, trials: &Trials, t: usize, row: &mut [f64]) {
        let (n_ch, s) = (trials.n_channels(), trials.n_samples);
        for (c, (dst, sdc)) in self
            .buf
            .chunks_exact_mut(s)
            .zip(self.sd.iter_mut())
            .enumerate()
        {
            *sdc = center_into(trials.channel(t, c), dst).sqrt();
        }
        // Straight on the centred buffer: no transposed copy, no allocation per trial.
        crate::gram::upper_cross_products(&self.buf, n_ch, s, &mut self.g);
        let (sd, g) = (&self.sd, &self.g);
        let mut k = 0;
        for i in 0..n_ch {
            for j in i + 1..n_ch {
                row[k] = g[i * n_ch + j] / (sd[i] * sd[j]);
                k += 1;
            }
        }
    }
}

/// FC features of every trial (see the module doc), trials split over `threads`.
pub fn fc_features(trials: &Trials, threads: Threads) -> Features {
    let (n_ch, s) = (trials.n_channels(), trials.n_samples);
    per_trial(
        trials,
        n_fc(n_ch),
        threads,
        || FcScratch::new(n_ch, s),
        FcScratch::row,
    )
}

/// Runs `row(scratch, trials, t, out_row)` for every trial, one `scratch` per thread.
fn per_trial<S>(
    trials: &Trials,
    d: usize,
    threads: Threads,
    scratch: impl Fn() -> S + Sync,
    row: impl Fn(&mut S, &Trials, usize, &mut [f64]) + Sync,
) -> Features {
    let n_t = trials.n_trials();
    let mut out = vec![0.0; n_t * d];
    if d > 0 {
        for_row_blocks(&mut out, d, threads, |first, rows| {
            let mut sc = scratch();
            for (r, out_row) in rows.chunks_exact_mut(d).enumerate() {
                row(&mut sc, trials, first + r, out_row);
            }
        });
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

/// `sum_k w_k |A_k|^2` and `sum_k w_k |B_k|^2` over the bins `lo..hi` (bin 0 excluded: see
/// the body) of the two real channels `a` (real part) and `b` (imaginary part) packed into one
/// complex transform `z`:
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
    // modulo and its four accumulators run independently. Bin 0 (0 Hz) of a mean-removed
    // signal is exactly zero, and `z` is the transform of the signal with its mean, so
    // bin 0 is skipped rather than read (no band of the paper includes it: the lowest edge is
    // 1 Hz).
    if lo == 0 && hi > 0 {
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

/// What every thread shares for the BP features: the FFT plan and the band bins.
struct BpPlan {
    fft: Arc<dyn Fft<f64>>,
    /// Per band, the half-open bin range it sums (bins of a band are contiguous: the grid
    /// is increasing).
    ranges: Vec<(usize, usize)>,
    /// Density scaling times bin width.
    unit: f64,
}

impl BpPlan {
    fn new(trials: &Trials) -> BpPlan {
        let s = trials.n_samples;
        let plan = BandPlan::new(trials.fs, s);
        let ranges = plan
            .bins
            .iter()
            .map(|b| match (b.first(), b.last()) {
                (Some(&lo), Some(&hi)) => (lo, hi + 1),
                _ => (0, 0),
            })
            .collect();
        BpPlan {
            fft: plan_fft(s.max(1), FftDirection::Forward),
            ranges,
            unit: plan.scale * plan.df,
        }
    }
}

/// A planned complex FFT of `len` points, for every crate of the human that transforms.
///
/// Not generic on purpose: rustfft's planner instantiates all of the crate's butterflies, so
/// each crate that called `FftPlanner::<f64>` itself compiled them again (a third of the human
/// crate's release build; docs/BENCHMARKS.md, "Fresh machine").
pub fn plan_fft(len: usize, direction: FftDirection) -> Arc<dyn Fft<f64>> {
    FftPlanner::<f64>::new().plan_fft(len, direction)
}

/// Per-thread buffers of the BP features of one trial.
struct BpScratch<'a> {
    plan: &'a BpPlan,
    scratch: Vec<Complex<f64>>,
    z: Vec<Complex<f64>>,
}

impl<'a> BpScratch<'a> {
    fn new(plan: &'a BpPlan) -> BpScratch<'a> {
        BpScratch {
            plan,
            scratch: vec![Complex::new(0.0, 0.0); plan.fft.get_inplace_scratch_len()],
            z: vec![Complex::new(0.0, 0.0); plan.fft.len()],
        }
    }

    /// The `n_bp` BP features of trial `t` into `row`.
    fn row(&mut self, trials: &Trials, t: usize, row: &mut [f64]) {
        let n_ch = trials.n_channels();
        let z = &mut self.z;
        for c in (0..n_ch).step_by(2) {
            // Two real channels per complex FFT (z = a + i b); an odd last channel gets
            // b = 0. The mean is not subtracted: removing it changes the 0 Hz bin alone, which
            // `pair_band_sums` takes as zero (see there), so the only difference is rounding,
            // and the pass that computed the means cost a third of BP's time.
            let a = trials.channel(t, c);
            let pair = c + 1 < n_ch;
            if pair {
                let b = trials.channel(t, c + 1);
                for (zi, (&x, &y)) in z.iter_mut().zip(a.iter().zip(b)) {
                    *zi = Complex::new(f64::from(x), f64::from(y));
                }
            } else {
                for (zi, &x) in z.iter_mut().zip(a) {
                    *zi = Complex::new(f64::from(x), 0.0);
                }
            }
            let plan = self.plan;
            plan.fft.process_with_scratch(z, &mut self.scratch);
            for (band, &(lo, hi)) in plan.ranges.iter().enumerate() {
                let (sa, sb) = pair_band_sums(z, lo, hi);
                row[band * n_ch + c] = sa * plan.unit;
                if pair {
                    row[band * n_ch + c + 1] = sb * plan.unit;
                }
            }
        }
    }
}

/// BP features of every trial (see the module doc), trials split over `threads`.
pub fn bp_features(trials: &Trials, threads: Threads) -> Features {
    let plan = BpPlan::new(trials);
    per_trial(
        trials,
        n_bp(trials.n_channels()),
        threads,
        || BpScratch::new(&plan),
        BpScratch::row,
    )
}

/// `(fc_features, bp_features)` in one pass over the samples: each trial's BP transforms bring
/// its samples into the cache and its FC features read them from there, where separate passes
/// stream the whole recording from memory twice.
pub fn fc_bp_features(trials: &Trials, threads: Threads) -> (Features, Features) {
    let (n_ch, s) = (trials.n_channels(), trials.n_samples);
    let (d_fc, d_bp) = (n_fc(n_ch), n_bp(n_ch));
    let plan = BpPlan::new(trials);
    let both = per_trial(
        trials,
        d_fc + d_bp,
        threads,
        || (FcScratch::new(n_ch, s), BpScratch::new(&plan)),
        |(fc, bp), tr, t, row| {
            let (row_fc, row_bp) = row.split_at_mut(d_fc);
            bp.row(tr, t, row_bp);
            fc.row(tr, t, row_fc);
        },
    );
    // `max(1)`: with no channels there are no columns, and `chunks_exact(0)` would panic.
    let width = (d_fc + d_bp).max(1);
    let split = |lo: usize, d: usize| Features {
        n_rows: both.n_rows,
        n_cols: d,
        data: both
            .data
            .chunks_exact(width)
            .flat_map(|r| r[lo..lo + d].iter().copied())
            .collect(),
    };
    (split(0, d_fc), split(d_fc, d_bp))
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
        let f = fc_features(&tr, Threads::ONE);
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
            let f = bp_features(&tr, Threads::ONE);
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
    fn no_channels_give_empty_feature_sets_not_a_panic() {
        let tr = trials(100.0, 0, 16, |_, _, _| 0.0);
        let (f, b) = fc_bp_features(&tr, Threads::new(2).unwrap());
        assert_eq!((f.n_rows, f.n_cols, f.data.len()), (3, 0, 0));
        assert_eq!((b.n_rows, b.n_cols, b.data.len()), (3, 0, 0));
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
