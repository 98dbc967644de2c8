//! Synthetic motor-imagery EEG: the embedded default dataset (no files needed).
//!
//! # Model
//!
//! One cortical source sits under every electrode. Per trial, each source is a stationary
//! Gaussian process synthesised in the frequency domain (random complex coefficients times the
//! square root of its power spectrum, then an inverse FFT), with the spectrum
//!
//! - `1/f^alpha` background (per-subject exponent),
//! - a mu rhythm (8-13 Hz, per-subject peak frequency) strongest along the central line,
//!   plus an occipital alpha rhythm that no class modulates,
//! - a beta rhythm (per-subject peak in 18-24 Hz) over the central areas.
//!
//! **Event-related desynchronisation**: the imagined movement lowers the mu and beta
//! amplitudes of the sources near its focus by the subject's effect depth (Gaussian spatial
//! fall-off): left hand at C4 and right hand at C3 (contralateral), feet at Cz. Left and right
//! foot (the Kaya set's legs) are only 0.06 apart either side of Cz, so they are barely
//! separable by band power. BCI-IV-2a's tongue class desynchronises both lateral areas (C5/C6).
//!
//! **Class-dependent coupling**: each class also couples a few source pairs (e.g. left hand:
//! C4 with the frontal and parietal electrodes of the same side). Coupled sources share part of
//! their random coefficients, which raises their correlation without changing their power, so
//! functional connectivity carries information that band power does not (and vice versa).
//!
//! **Volume conduction**: electrode signals are Gaussian-distance mixtures of the sources
//! (per-subject spread), plus white sensor noise whose level sets the subject's SNR.
//!
//! **Per-subject draws**: a quality `q` in `[0, 1]` scales the effect depth, the coupling
//! weight, the SNR and the share of trials where the subject lapses (no imagery effect at all).
//! For the subjects `1..=n_subjects` of a preset, `q` is drawn stratified (a seeded permutation
//! gives each subject one of `n` equal sub-intervals, a uniform draw places it inside) so every
//! seed yields the spread of skill real cohorts show; other subject numbers draw `q` uniformly.
//! Mu and beta frequencies, the background exponent and the mixing spread are drawn
//! independently per subject.
//!
//! # Presets
//!
//! - [`Preset::Kaya`]: 12 subjects, the paper's 19 channels, 200 Hz, 1 s trials, 150 trials per
//!   class; `q` spans the whole range, so fused accuracies run from near chance to above 90%.
//! - [`Preset::Bci2a`]: 9 subjects, the 22 channels of BCI IV 2a, 250 Hz, 3 s trials
//!   (750 samples), 72 trials per class; `q` stays low, for a fused accuracy around 30-35%.
//!
//! Classes are the move indices (see [`crate::replay`] for the mapping): Kaya left hand,
//! right hand, left leg, right leg; BCI 2a left hand, right hand, tongue, feet.
//!
//! Deterministic: the same `(preset, subject, seed)` gives the same bits.

use copilot_protocol::seed::{self, ChaCha8Rng};
use copilot_protocol::trials::Trials;
use rand::seq::SliceRandom;
use rand::Rng;
use rustfft::num_complex::Complex;
use rustfft::FftDirection;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Preset {
    Kaya,
    Bci2a,
}

/// The paper's 19 Kaya channels, in the paper's order, with approximate scalp coordinates
/// (x to the right, y to the front; C3 to Cz is 0.5).
const KAYA: [(&str, f64, f64); 19] = [
    ("Fp1", -0.31, 0.95),
    ("Fp2", 0.31, 0.95),
    ("F3", -0.40, 0.55),
    ("F4", 0.40, 0.55),
    ("C3", -0.50, 0.0),
    ("C4", 0.50, 0.0),
    ("P3", -0.40, -0.55),
    ("P4", 0.40, -0.55),
    ("O1", -0.31, -0.95),
    ("O2", 0.31, -0.95),
    ("F7", -0.81, 0.59),
    ("F8", 0.81, 0.59),
    ("T3", -1.0, 0.0),
    ("T4", 1.0, 0.0),
    ("T5", -0.81, -0.59),
    ("T6", 0.81, -0.59),
    ("Fz", 0.0, 0.50),
    ("Cz", 0.0, 0.0),
    ("Pz", 0.0, -0.50),
];

/// The 22 EEG channels of BCI Competition IV 2a.
const BCI2A: [(&str, f64, f64); 22] = [
    ("Fz", 0.0, 0.50),
    ("FC3", -0.45, 0.27),
    ("FC1", -0.20, 0.25),
    ("FCz", 0.0, 0.25),
    ("FC2", 0.20, 0.25),
    ("FC4", 0.45, 0.27),
    ("C5", -0.75, 0.0),
    ("C3", -0.50, 0.0),
    ("C1", -0.25, 0.0),
    ("Cz", 0.0, 0.0),
    ("C2", 0.25, 0.0),
    ("C4", 0.50, 0.0),
    ("C6", 0.75, 0.0),
    ("CP3", -0.45, -0.27),
    ("CP1", -0.20, -0.25),
    ("CPz", 0.0, -0.25),
    ("CP2", 0.20, -0.25),
    ("CP4", 0.45, -0.27),
    ("P1", -0.20, -0.50),
    ("Pz", 0.0, -0.50),
    ("P2", 0.20, -0.50),
    ("POz", 0.0, -0.75),
];

/// Per class: ERD foci `(x, y, weight)` and coupled source pairs (by channel name).
struct ClassDef {
    foci: &'static [(f64, f64, f64)],
    pairs: &'static [(&'static str, &'static str)],
}

const KAYA_CLASSES: [ClassDef; 4] = [
    ClassDef {
        foci: &[(0.50, 0.0, 1.0)],
        pairs: &[("C4", "F4"), ("C4", "P4")],
    },
    ClassDef {
        foci: &[(-0.50, 0.0, 1.0)],
        pairs: &[("C3", "F3"), ("C3", "P3")],
    },
    ClassDef {
        foci: &[(0.06, 0.0, 1.0)],
        pairs: &[("Cz", "Fz"), ("Cz", "P4")],
    },
    ClassDef {
        foci: &[(-0.06, 0.0, 1.0)],
        pairs: &[("Cz", "Fz"), ("Cz", "P3")],
    },
];

const BCI2A_CLASSES: [ClassDef; 4] = [
    ClassDef {
        foci: &[(0.50, 0.0, 1.0)],
        pairs: &[("C4", "FC4"), ("C4", "CP4")],
    },
    ClassDef {
        foci: &[(-0.50, 0.0, 1.0)],
        pairs: &[("C3", "FC3"), ("C3", "CP3")],
    },
    ClassDef {
        foci: &[(-0.75, 0.0, 0.6), (0.75, 0.0, 0.6)],
        pairs: &[("C5", "C6"), ("FCz", "C5")],
    },
    ClassDef {
        foci: &[(0.0, 0.0, 1.0)],
        pairs: &[("Cz", "FCz"), ("Cz", "CPz")],
    },
];

/// What a preset fixes.
#[derive(Debug, Clone, PartialEq)]
pub struct PresetInfo {
    pub name: &'static str,
    pub n_subjects: usize,
    pub fs: f64,
    pub n_samples: usize,
    pub trials_per_class: usize,
    pub channels: Vec<String>,
    /// Names of classes 0..4 (the move indices).
    pub class_names: [&'static str; 4],
}

impl Preset {
    pub const ALL: [Preset; 2] = [Preset::Kaya, Preset::Bci2a];

    pub fn name(self) -> &'static str {
        match self {
            Preset::Kaya => "kaya",
            Preset::Bci2a => "bci2a",
        }
    }

    pub fn from_name(s: &str) -> Option<Preset> {
        Preset::ALL.into_iter().find(|p| p.name() == s)
    }

    fn layout(self) -> &'static [(&'static str, f64, f64)] {
        match self {
            Preset::Kaya => &KAYA,
            Preset::Bci2a => &BCI2A,
        }
    }

    fn classes(self) -> &'static [ClassDef; 4] {
        match self {
            Preset::Kaya => &KAYA_CLASSES,
            Preset::Bci2a => &BCI2A_CLASSES,
        }
    }

    pub fn info(self) -> PresetInfo {
        let (n_subjects, fs, n_samples, trials_per_class, class_names) = match self {
            Preset::Kaya => (
                12,
                200.0,
                200,
                150,
                ["left hand", "right hand", "left leg", "right leg"],
            ),
            Preset::Bci2a => (
                9,
                250.0,
                750,
                72,
                ["left hand", "right hand", "tongue", "feet"],
            ),
        };
        PresetInfo {
            name: self.name(),
            n_subjects,
            fs,
            n_samples,
            trials_per_class,
            channels: self.layout().iter().map(|c| c.0.to_string()).collect(),
            class_names,
        }
    }

    /// Range of the subject quality `q`.
    fn quality_range(self) -> (f64, f64) {
        match self {
            Preset::Kaya => (0.12, 1.0),
            Preset::Bci2a => (0.35, 0.75),
        }
    }
}

/// The per-subject parameters drawn from the seed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SubjectParams {
    pub quality: f64,
    pub mu_hz: f64,
    pub beta_hz: f64,
    pub alpha_exponent: f64,
    /// Fraction of mu amplitude removed at the focus.
    pub erd_depth: f64,
    /// Correlation weight of the class-coupled source pairs.
    pub coupling: f64,
    /// White sensor noise, in multiples of the background amplitude at 10 Hz.
    pub noise: f64,
    /// Probability that a trial carries no imagery effect.
    pub lapse: f64,
    /// Spatial spread of volume conduction.
    pub mixing_sigma: f64,
}

/// Draw the parameters of `subject` (1-based; see the module doc for the stratification).
pub fn subject_params(preset: Preset, subject: u32, seed_: u64) -> SubjectParams {
    let info = preset.info();
    let base = seed::derive(seed_, &format!("synthetic-{}", preset.name()));
    let mut r = seed::rng(seed::derive_index(base, "subject", u64::from(subject)));
    let u: f64 = r.random();
    let n = info.n_subjects;
    let unit = if subject >= 1 && (subject as usize) <= n {
        let mut order: Vec<usize> = (0..n).collect();
        order.shuffle(&mut seed::stream(base, "order"));
        (order[subject as usize - 1] as f64 + u) / n as f64
    } else {
        u
    };
    let (lo, hi) = preset.quality_range();
    let q = lo + (hi - lo) * unit;
    SubjectParams {
        quality: q,
        mu_hz: r.random_range(9.0..12.0),
        beta_hz: r.random_range(18.0..24.0),
        alpha_exponent: r.random_range(0.9..1.6),
        erd_depth: 0.08 + 0.87 * q,
        coupling: 0.03 + 0.67 * q,
        noise: 1.3 - 1.15 * q,
        lapse: (0.4 - 0.4 * q).max(0.0),
        mixing_sigma: r.random_range(0.18..0.28),
    }
}

fn normal(r: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = 1.0 - r.random::<f64>();
    let u2: f64 = r.random();
    (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
}

fn gauss(x: f64, mu: f64, sd: f64) -> f64 {
    (-(x - mu) * (x - mu) / (2.0 * sd * sd)).exp()
}

/// Generate all trials of one subject.
pub fn generate(preset: Preset, subject: u32, seed_: u64) -> Trials {
    let info = preset.info();
    let p = subject_params(preset, subject, seed_);
    let layout = preset.layout();
    let classes = preset.classes();
    let n_ch = layout.len();
    let ns = info.n_samples;
    let fs = info.fs;
    let n_bins = ns / 2 + 1;
    let freqs: Vec<f64> = (0..n_bins).map(|k| k as f64 * fs / ns as f64).collect();
    let idx = |name: &str| layout.iter().position(|c| c.0 == name).unwrap_or(0);

    // Volume conduction: rows normalised to unit energy.
    let mut mix = vec![0.0; n_ch * n_ch];
    for i in 0..n_ch {
        let mut norm = 0.0;
        for j in 0..n_ch {
            let (dx, dy) = (layout[i].1 - layout[j].1, layout[i].2 - layout[j].2);
            let v = gauss((dx * dx + dy * dy).sqrt(), 0.0, p.mixing_sigma);
            mix[i * n_ch + j] = v;
            norm += v * v;
        }
        for j in 0..n_ch {
            mix[i * n_ch + j] /= norm.sqrt();
        }
    }
    // Rhythm amplitudes per source (relative to the background at 10 Hz).
    let mu_amp: Vec<f64> = layout
        .iter()
        .map(|c| 0.6 + 2.2 * gauss(c.2, 0.0, 0.3))
        .collect();
    let occ_alpha: Vec<f64> = layout
        .iter()
        .map(|c| 2.0 * gauss(c.2, -0.95, 0.2))
        .collect();
    let beta_amp: Vec<f64> = layout
        .iter()
        .map(|c| 0.3 + 0.9 * gauss(c.2, 0.0, 0.3))
        .collect();
    let bg: Vec<f64> = freqs
        .iter()
        .map(|&f| ((1.0 + f) / 11.0).powf(-p.alpha_exponent / 2.0))
        .collect();
    let mu_shape: Vec<f64> = freqs.iter().map(|&f| gauss(f, p.mu_hz, 1.2)).collect();
    let beta_shape: Vec<f64> = freqs.iter().map(|&f| gauss(f, p.beta_hz, 2.5)).collect();
    // Noise std in the time domain for a background of unit amplitude per bin.
    let bg_scale = 10.0;
    let noise_sd = p.noise * bg_scale * (n_bins as f64).sqrt() / (ns as f64).sqrt() * 0.6;

    let base = seed::derive(seed_, &format!("synthetic-{}", preset.name()));
    let mut r = seed::rng(seed::derive_index(base, "trials", u64::from(subject)));
    let mut labels: Vec<u8> = (0..4u8)
        .flat_map(|c| std::iter::repeat_n(c, info.trials_per_class))
        .collect();
    labels.shuffle(&mut r);

    let ifft = copilot_decoder::features::plan_fft(ns, FftDirection::Inverse);
    let mut scratch = vec![Complex::new(0.0, 0.0); ifft.get_inplace_scratch_len()];
    let mut src = vec![Complex::new(0.0, 0.0); n_ch * n_bins];
    let mut buf = vec![Complex::new(0.0, 0.0); ns];
    let mut data = Vec::with_capacity(labels.len() * n_ch * ns);
    let mut amp = vec![0.0; n_bins];
    for &lab in &labels {
        let def = &classes[lab as usize];
        let lapse = r.random::<f64>() < p.lapse;
        let depth = if lapse {
            0.0
        } else {
            (p.erd_depth * (1.0 + 0.3 * normal(&mut r))).clamp(0.0, 0.95)
        };
        let w = if lapse { 0.0 } else { p.coupling };
        let gain = (0.25 * normal(&mut r)).exp();
        // Shared coefficients of each coupled pair.
        let shared: Vec<Vec<Complex<f64>>> = def
            .pairs
            .iter()
            .map(|_| {
                (0..n_bins)
                    .map(|_| Complex::new(normal(&mut r), normal(&mut r)))
                    .collect()
            })
            .collect();
        for (s, chan) in layout.iter().enumerate() {
            let mut erd = 1.0;
            for &(fx, fy, fw) in def.foci {
                let d = ((chan.1 - fx).powi(2) + (chan.2 - fy).powi(2)).sqrt();
                erd -= depth * fw * gauss(d, 0.0, 0.22);
            }
            let erd = erd.max(0.02);
            for k in 0..n_bins {
                let mu = (mu_amp[s] * erd + occ_alpha[s]) * mu_shape[k];
                let be = beta_amp[s] * (1.0 - 0.7 * (1.0 - erd)) * beta_shape[k];
                amp[k] = gain * bg_scale * (bg[k] * bg[k] + mu * mu + be * be).sqrt();
            }
            let mine: Vec<usize> = def
                .pairs
                .iter()
                .enumerate()
                .filter(|(_, pr)| idx(pr.0) == s || idx(pr.1) == s)
                .map(|(i, _)| i)
                .collect();
            let own = (1.0 - w * w * mine.len() as f64).max(0.0).sqrt();
            for k in 0..n_bins {
                let mut c = Complex::new(normal(&mut r), normal(&mut r)) * own;
                for &i in &mine {
                    c += shared[i][k] * w;
                }
                src[s * n_bins + k] = c * (amp[k] / std::f64::consts::SQRT_2);
            }
        }
        for ch in 0..n_ch {
            for (k, b) in buf.iter_mut().enumerate().take(n_bins) {
                let mut acc = Complex::new(0.0, 0.0);
                for s in 0..n_ch {
                    acc += src[s * n_bins + k] * mix[ch * n_ch + s];
                }
                *b = acc;
            }
            buf[0] = Complex::new(0.0, 0.0);
            if ns.is_multiple_of(2) {
                buf[ns / 2] = Complex::new(buf[ns / 2].re, 0.0);
            }
            for k in 1..ns.div_ceil(2) {
                buf[ns - k] = buf[k].conj();
            }
            ifft.process_with_scratch(&mut buf, &mut scratch);
            let norm = 1.0 / (ns as f64).sqrt();
            for b in &buf {
                let v = b.re * norm + noise_sd * normal(&mut r);
                data.push(v as f32);
            }
        }
    }
    Trials {
        fs,
        channels: info.channels,
        n_samples: ns,
        data,
        labels,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_bits_and_shapes() {
        let a = generate(Preset::Kaya, 3, 11);
        let b = generate(Preset::Kaya, 3, 11);
        assert_eq!(a, b);
        assert_ne!(a.data, generate(Preset::Kaya, 3, 12).data);
        assert_eq!(a.n_trials(), 600);
        assert_eq!(a.n_channels(), 19);
        assert_eq!(a.n_samples, 200);
        assert_eq!(a.data.len(), 600 * 19 * 200);
        for c in 0..4u8 {
            assert_eq!(a.labels.iter().filter(|&&l| l == c).count(), 150);
        }
        let t = generate(Preset::Bci2a, 1, 0);
        assert_eq!(
            (t.n_trials(), t.n_channels(), t.n_samples, t.fs),
            (288, 22, 750, 250.0)
        );
        assert!(t.data.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn quality_is_stratified_across_subjects() {
        for seed_ in [0, 1, 2] {
            let mut q: Vec<f64> = (1..=12)
                .map(|s| subject_params(Preset::Kaya, s, seed_).quality)
                .collect();
            q.sort_by(f64::total_cmp);
            let (lo, hi) = Preset::Kaya.quality_range();
            for (i, v) in q.iter().enumerate() {
                let unit = (v - lo) / (hi - lo);
                assert!(unit >= i as f64 / 12.0 - 1e-12 && unit < (i + 1) as f64 / 12.0 + 1e-12);
            }
        }
    }
}
