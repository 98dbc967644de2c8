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

/// Copy trial `t` into `buf` as `f64` with each channel's mean removed; returns the
/// sum of squares of each channel.
fn centered_trial(trials: &Trials, t: usize, buf: &mut [f64], ss: &mut [f64]) {
    let s = trials.n_samples;
    for c in 0..trials.n_channels() {
        let src = trials.channel(t, c);
        let dst = &mut buf[c * s..(c + 1) * s];
        let mut sum = 0.0;
        for (d, &v) in dst.iter_mut().zip(src) {
            *d = f64::from(v);
            sum += *d;
        }
        let mean = sum / s as f64;
        let mut q = 0.0;
        for d in dst.iter_mut() {
            *d -= mean;
            q += *d * *d;
        }
        ss[c] = q;
    }
}

/// Number of FC features for `n_channels` channels.
pub fn n_fc(n_channels: usize) -> usize {
    n_channels * n_channels.saturating_sub(1) / 2
}

/// FC features of every trial (see the module doc).
pub fn fc_features(trials: &Trials) -> Features {
    let (n_ch, s, n_t) = (trials.n_channels(), trials.n_samples, trials.n_trials());
    let d = n_fc(n_ch);
    let mut out = vec![0.0; n_t * d];
    let mut buf = vec![0.0; n_ch * s];
    let mut ss = vec![0.0; n_ch];
    let mut sd = vec![0.0; n_ch];
    for t in 0..n_t {
        centered_trial(trials, t, &mut buf, &mut ss);
        for (o, q) in sd.iter_mut().zip(&ss) {
            *o = q.sqrt();
        }
        // The channel cross-products as one small GEMM (matrixmultiply picks AVX/FMA
        // kernels at run time), rather than C(C-1)/2 separate dot products.
        let x = nalgebra::DMatrixView::from_slice(&buf, s, n_ch);
        let g = x.transpose() * x;
        let row = &mut out[t * d..(t + 1) * d];
        let mut k = 0;
        for i in 0..n_ch {
            for j in i + 1..n_ch {
                row[k] = g[(i, j)] / (sd[i] * sd[j]);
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

    /// One-sided density of bin `k` from `|X_k|^2`: every bin but DC and (for even `n`)
    /// Nyquist is doubled, as scipy does.
    fn density(&self, k: usize, mag2: f64) -> f64 {
        let doubled = k > 0 && !(self.n.is_multiple_of(2) && k == self.n / 2);
        mag2 * self.scale * if doubled { 2.0 } else { 1.0 }
    }
}

/// Number of BP features for `n_channels` channels.
pub fn n_bp(n_channels: usize) -> usize {
    BANDS.len() * n_channels
}

/// BP features of every trial (see the module doc).
pub fn bp_features(trials: &Trials) -> Features {
    let (n_ch, s, n_t) = (trials.n_channels(), trials.n_samples, trials.n_trials());
    let plan = BandPlan::new(trials.fs, s);
    let d = n_bp(n_ch);
    let mut out = vec![0.0; n_t * d];
    let fft = FftPlanner::<f64>::new().plan_fft_forward(s.max(1));
    let mut scratch = vec![Complex::new(0.0, 0.0); fft.get_inplace_scratch_len()];
    let mut buf = vec![0.0; n_ch * s];
    let mut ss = vec![0.0; n_ch];
    let mut z = vec![Complex::new(0.0, 0.0); s];
    // |X_k|^2 of the two channels packed into one complex transform.
    let mut pa = vec![0.0; s / 2 + 1];
    let mut pb = vec![0.0; s / 2 + 1];
    for t in 0..n_t {
        centered_trial(trials, t, &mut buf, &mut ss);
        let row = &mut out[t * d..(t + 1) * d];
        let mut c = 0;
        while c < n_ch {
            // Two real channels per complex FFT: z = a + i b, then
            // A_k = (Z_k + conj Z_{n-k}) / 2 and B_k = (Z_k - conj Z_{n-k}) / 2i.
            let a = &buf[c * s..(c + 1) * s];
            let pair = c + 1 < n_ch;
            for (i, zi) in z.iter_mut().enumerate() {
                let b = if pair { buf[(c + 1) * s + i] } else { 0.0 };
                *zi = Complex::new(a[i], b);
            }
            fft.process_with_scratch(&mut z, &mut scratch);
            for k in 0..pa.len() {
                let zk = z[k];
                let zn = z[(s - k) % s].conj();
                let ak = (zk + zn) * 0.5;
                let bk = (zk - zn) * Complex::new(0.0, -0.5);
                pa[k] = plan.density(k, ak.norm_sqr());
                pb[k] = plan.density(k, bk.norm_sqr());
            }
            for (band, bins) in plan.bins.iter().enumerate() {
                let sa: f64 = bins.iter().map(|&k| pa[k]).sum();
                row[band * n_ch + c] = sa * plan.df;
                if pair {
                    let sb: f64 = bins.iter().map(|&k| pb[k]).sum();
                    row[band * n_ch + c + 1] = sb * plan.df;
                }
            }
            c += 2;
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
        assert_eq!(p.density(320, 1.0), p.scale);
        assert_eq!(p.density(319, 1.0), 2.0 * p.scale);
    }
}
