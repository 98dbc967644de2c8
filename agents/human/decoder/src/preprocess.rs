//! Optional preprocessing of epoched trials before the features (`copilot calibrate
//! --channels`, `--window`, `--bandpass`): a channel subset by name, a window inside the
//! epoch, and a zero-phase Butterworth band-pass.
//!
//! # Band-pass
//!
//! [`butter_bandpass`] designs the digital Butterworth band-pass of `scipy.signal.butter(order,
//! [lo, hi], btype='band', fs=fs, output='sos')`: the analog prototype poles
//! `-exp(i pi m / (2 order))`, `m = -order+1, -order+3, ..., order-1`, the low-pass to
//! band-pass transform around the pre-warped edges `4 tan(pi f / fs)` (SciPy's normalised
//! `fs = 2`), the bilinear transform; `order` second-order sections, each with the zeros
//! `+1, -1` and one pole pair, so the band-pass has order `2 order`. The sections may be paired
//! differently from SciPy's `zpk2sos`; the cascade's transfer function is the same.
//! [`sosfiltfilt`] is `scipy.signal.sosfiltfilt(sos, x)` with its defaults: odd extension by
//! `3 (2 n_sections + 1)` samples at both ends, the initial state of `sosfilt_zi` scaled by the
//! first sample, forward pass, backward pass, extension removed. The result has the squared
//! magnitude response of the filter and no phase shift. Each trial is filtered on its own (the
//! readers hand over epochs, not the continuous recording), so the first and last
//! `~fs / lo` samples of a short epoch carry edge effects of the odd extension.

use crate::error::DecoderError;
use crate::parallel::{self, Threads};
use crate::Trials;
use rustfft::num_complex::Complex;

/// One second-order section in SciPy's layout: `[b0, b1, b2, a0, a1, a2]` with `a0 = 1`.
pub type Section = [f64; 6];

/// Highest band-pass order accepted (per edge; the filter's order is twice this).
pub const MAX_ORDER: usize = 8;

/// Default band-pass order (per edge), SciPy/MNE's usual 4.
pub const DEFAULT_ORDER: usize = 4;

fn config(detail: String) -> DecoderError {
    DecoderError::Config(detail)
}

/// A band-pass request: edges in Hz and the Butterworth order (per edge).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BandPass {
    pub lo_hz: f64,
    pub hi_hz: f64,
    pub order: usize,
}

/// The sections of a Butterworth band-pass (see the module doc). Refuses edges that are not
/// `0 < lo < hi < fs / 2` and orders outside `1..=MAX_ORDER`.
pub fn butter_bandpass(
    order: usize,
    lo_hz: f64,
    hi_hz: f64,
    fs: f64,
) -> Result<Vec<Section>, DecoderError> {
    if !(1..=MAX_ORDER).contains(&order) {
        return Err(config(format!(
            "band-pass order {order}: give 1 to {MAX_ORDER}"
        )));
    }
    if !(fs.is_finite() && fs > 0.0) {
        return Err(config(format!("band-pass at a sampling rate of {fs} Hz")));
    }
    let nyq = fs / 2.0;
    if !(lo_hz.is_finite() && hi_hz.is_finite()) || lo_hz <= 0.0 {
        return Err(config(format!(
            "band-pass {lo_hz}-{hi_hz} Hz: the low edge must be a positive number (use a low-pass for 0)"
        )));
    }
    if lo_hz >= hi_hz {
        return Err(config(format!(
            "band-pass {lo_hz}-{hi_hz} Hz: the low edge must be below the high edge"
        )));
    }
    if hi_hz >= nyq {
        return Err(config(format!(
            "band-pass {lo_hz}-{hi_hz} Hz: the high edge must be below Nyquist ({nyq} Hz at {fs} Hz)"
        )));
    }
    let warp = |f: f64| 4.0 * (std::f64::consts::PI * f / fs).tan();
    let (wl, wh) = (warp(lo_hz), warp(hi_hz));
    let bw = wh - wl;
    let wo2 = wl * wh;
    let four = Complex::new(4.0, 0.0);
    // One section per analog pole pair {q, conj q} (or two real poles), gain bw * 4 / ((4 -
    // q1)(4 - q2)): the N sections multiply to SciPy's k_z = bw^N 4^N / prod(4 - p).
    let conj_section = |q: Complex<f64>| -> Section {
        let z = (four + q) / (four - q);
        let g = bw * 4.0 / (four - q).norm_sqr();
        [g, 0.0, -g, 1.0, -2.0 * z.re, z.norm_sqr()]
    };
    let mut sos = Vec::with_capacity(order);
    let n = order as f64;
    let mut m = -(order as i64) + 1;
    while m < 0 {
        let theta = std::f64::consts::PI * m as f64 / (2.0 * n);
        let p = -Complex::new(theta.cos(), theta.sin());
        let p_lp = p * (bw / 2.0);
        let s = (p_lp * p_lp - Complex::new(wo2, 0.0)).sqrt();
        sos.push(conj_section(p_lp + s));
        sos.push(conj_section(p_lp - s));
        m += 2;
    }
    if order % 2 == 1 {
        // The real prototype pole -1.
        let p_lp = -bw / 2.0;
        let d = p_lp * p_lp - wo2;
        if d < 0.0 {
            sos.push(conj_section(Complex::new(p_lp, (-d).sqrt())));
        } else {
            let (r1, r2) = (p_lp + d.sqrt(), p_lp - d.sqrt());
            let (z1, z2) = ((4.0 + r1) / (4.0 - r1), (4.0 + r2) / (4.0 - r2));
            let g = bw * 4.0 / ((4.0 - r1) * (4.0 - r2));
            sos.push([g, 0.0, -g, 1.0, -(z1 + z2), z1 * z2]);
        }
    }
    Ok(sos)
}

/// `|H(e^{i 2 pi f / fs})|` of the cascade `sos` (one pass, not the zero-phase square).
pub fn magnitude(sos: &[Section], f_hz: f64, fs: f64) -> f64 {
    let w = 2.0 * std::f64::consts::PI * f_hz / fs;
    let e1 = Complex::new(w.cos(), -w.sin());
    let e2 = e1 * e1;
    let mut h = Complex::new(1.0, 0.0);
    for s in sos {
        let num = Complex::new(s[0], 0.0) + e1 * s[1] + e2 * s[2];
        let den = Complex::new(s[3], 0.0) + e1 * s[4] + e2 * s[5];
        h *= num / den;
    }
    h.norm()
}

/// `scipy.signal.sosfilt_zi`: the per-section state of a cascade at rest after a unit step.
pub fn sosfilt_zi(sos: &[Section]) -> Vec<[f64; 2]> {
    let mut scale = 1.0;
    sos.iter()
        .map(|s| {
            let (b0, b1, b2, a1, a2) = (s[0], s[1], s[2], s[4], s[5]);
            // lfilter_zi of one section: (I - A^T) zi = b[1:] - a[1:] b0.
            let (c0, c1) = (b1 - a1 * b0, b2 - a2 * b0);
            let z0 = (c0 + c1) / (1.0 + a1 + a2);
            let z1 = c1 - a2 * z0;
            let zi = [scale * z0, scale * z1];
            scale *= (b0 + b1 + b2) / (1.0 + a1 + a2);
            zi
        })
        .collect()
}

/// `scipy.signal.sosfilt` in place (direct form II transposed), from state `zi`.
pub fn sosfilt(sos: &[Section], x: &mut [f64], zi: &mut [[f64; 2]]) {
    for (s, z) in sos.iter().zip(zi.iter_mut()) {
        let (b0, b1, b2, a1, a2) = (s[0], s[1], s[2], s[4], s[5]);
        let [mut z0, mut z1] = *z;
        for v in x.iter_mut() {
            let xi = *v;
            let y = b0 * xi + z0;
            z0 = b1 * xi - a1 * y + z1;
            z1 = b2 * xi - a2 * y;
            *v = y;
        }
        *z = [z0, z1];
    }
}

/// Samples of odd extension [`sosfiltfilt`] adds at each end for `n_sections` sections.
pub fn pad_len(n_sections: usize) -> usize {
    3 * (2 * n_sections + 1)
}

/// `scipy.signal.sosfiltfilt(sos, x)` with SciPy's defaults (see the module doc). `x` must be
/// longer than [`pad_len`].
pub fn sosfiltfilt(sos: &[Section], x: &[f64]) -> Result<Vec<f64>, DecoderError> {
    let edge = pad_len(sos.len());
    let n = x.len();
    if n <= edge {
        return Err(config(format!(
            "band-pass of {n} samples: a zero-phase filter of {} sections needs more than {edge} samples per trial",
            sos.len()
        )));
    }
    let (first, last) = (x[0], x[n - 1]);
    let mut ext = Vec::with_capacity(n + 2 * edge);
    ext.extend((1..=edge).rev().map(|i| 2.0 * first - x[i]));
    ext.extend_from_slice(x);
    ext.extend((1..=edge).map(|i| 2.0 * last - x[n - 1 - i]));
    let zi = sosfilt_zi(sos);
    let mut state: Vec<[f64; 2]> = zi.iter().map(|z| [z[0] * ext[0], z[1] * ext[0]]).collect();
    sosfilt(sos, &mut ext, &mut state);
    ext.reverse();
    let y0 = ext[0];
    let mut state: Vec<[f64; 2]> = zi.iter().map(|z| [z[0] * y0, z[1] * y0]).collect();
    sosfilt(sos, &mut ext, &mut state);
    ext.reverse();
    Ok(ext[edge..edge + n].to_vec())
}

/// Every trial and channel filtered with [`sosfiltfilt`] (in `f64`, stored back as `f32`),
/// trials split over `threads` (bit-identical for any count).
pub fn bandpass(t: &Trials, bp: &BandPass, threads: Threads) -> Result<Trials, DecoderError> {
    let sos = butter_bandpass(bp.order, bp.lo_hz, bp.hi_hz, t.fs)?;
    let (n_ch, s) = (t.n_channels(), t.n_samples);
    let per = n_ch * s;
    if t.data.len() != t.n_trials() * per {
        return Err(DecoderError::BadTrials {
            what: "band-pass".into(),
            detail: format!(
                "{} samples stored for {} trials",
                t.data.len(),
                t.n_trials()
            ),
        });
    }
    let rows = parallel::map_indexed(
        t.n_trials(),
        threads,
        |i| -> Result<Vec<f32>, DecoderError> {
            let mut out = Vec::with_capacity(per);
            let mut x = vec![0.0f64; s];
            for c in 0..n_ch {
                for (d, &v) in x.iter_mut().zip(t.channel(i, c)) {
                    *d = f64::from(v);
                }
                out.extend(sosfiltfilt(&sos, &x)?.iter().map(|&v| v as f32));
            }
            Ok(out)
        },
    );
    let mut data = Vec::with_capacity(t.data.len());
    for r in rows {
        data.extend(r?);
    }
    Ok(Trials { data, ..t.clone() })
}

/// The channels `names` (case-insensitive, in the order given) of every trial. Unknown and
/// repeated names are errors that list the available channels.
pub fn select_channels(t: &Trials, names: &[String]) -> Result<Trials, DecoderError> {
    let mut idx = Vec::with_capacity(names.len());
    for name in names {
        let want = name.trim();
        match t.channels.iter().position(|c| c.eq_ignore_ascii_case(want)) {
            Some(i) if idx.contains(&i) => {
                return Err(config(format!("channel {want} given twice")));
            }
            Some(i) => idx.push(i),
            None => {
                return Err(config(format!(
                    "unknown channel {want:?}; the recording has: {}",
                    t.channels.join(",")
                )))
            }
        }
    }
    if idx.len() < 2 {
        return Err(config(format!(
            "{} channel(s) selected: the FC features need at least 2",
            idx.len()
        )));
    }
    let s = t.n_samples;
    let mut data = Vec::with_capacity(t.n_trials() * idx.len() * s);
    for i in 0..t.n_trials() {
        for &c in &idx {
            data.extend_from_slice(t.channel(i, c));
        }
    }
    Ok(Trials {
        fs: t.fs,
        channels: idx.iter().map(|&c| t.channels[c].clone()).collect(),
        n_samples: s,
        data,
        labels: t.labels.clone(),
    })
}

/// Checks that the window `start_s..end_s` (seconds after the cue) is non-empty and inside the
/// `0..trial_s` period of the trial.
pub fn check_window(start_s: f64, end_s: f64, trial_s: f64) -> Result<(), DecoderError> {
    if !(start_s.is_finite() && end_s.is_finite()) || start_s >= end_s {
        return Err(config(format!(
            "window {start_s}:{end_s} s: give START:END with START < END, in seconds after the cue"
        )));
    }
    if start_s < 0.0 || end_s > trial_s + 1e-9 {
        return Err(config(format!(
            "window {start_s}:{end_s} s is outside the trial (0:{trial_s} s after the cue)"
        )));
    }
    Ok(())
}

/// The samples `round(start_s fs) .. round(start_s fs) + round((end_s - start_s) fs)` of every
/// trial (the readers' rounding), for epochs that start at the cue; the window must lie inside
/// the epoch.
pub fn crop(t: &Trials, start_s: f64, end_s: f64) -> Result<Trials, DecoderError> {
    let dur = t.n_samples as f64 / t.fs;
    check_window(start_s, end_s, dur)?;
    let off = (start_s * t.fs).round();
    let len = ((end_s - start_s) * t.fs).round();
    let (off, len) = (off as usize, len as usize);
    let end = off
        .checked_add(len)
        .filter(|&e| e <= t.n_samples && len >= 2);
    let Some(end) = end else {
        return Err(config(format!(
            "window {start_s}:{end_s} s gives samples {off}..{} of a {}-sample trial at {} Hz",
            off.saturating_add(len),
            t.n_samples,
            t.fs
        )));
    };
    let mut data = Vec::with_capacity(t.n_trials() * t.n_channels() * len);
    for i in 0..t.n_trials() {
        for c in 0..t.n_channels() {
            data.extend_from_slice(&t.channel(i, c)[off..end]);
        }
    }
    Ok(Trials {
        fs: t.fs,
        channels: t.channels.clone(),
        n_samples: len,
        data,
        labels: t.labels.clone(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    /// The analog Butterworth band-pass magnitude at the pre-warped frequency of `f`: what the
    /// bilinear transform maps exactly onto the digital response.
    fn analog(order: usize, lo: f64, hi: f64, fs: f64, f: f64) -> f64 {
        let warp = |f: f64| 4.0 * (PI * f / fs).tan();
        let (wl, wh, w) = (warp(lo), warp(hi), warp(f));
        let x = (w * w - wl * wh) / (w * (wh - wl));
        1.0 / (1.0 + x.powi(2 * order as i32)).sqrt()
    }

    #[test]
    fn frequency_response_is_butterworth() {
        for (order, lo, hi, fs) in [
            (4, 8.0, 30.0, 160.0),
            (3, 1.0, 40.0, 160.0),
            (1, 0.5, 45.0, 250.0),
            (5, 20.0, 22.0, 200.0),
        ] {
            let sos = butter_bandpass(order, lo, hi, fs).unwrap();
            assert_eq!(sos.len(), order);
            // -3 dB at both edges, 1 at the centre, 0 at DC and Nyquist.
            for f in [lo, hi] {
                let m = magnitude(&sos, f, fs);
                assert!(
                    (m - 0.5f64.sqrt()).abs() < 1e-9,
                    "{order} {lo}-{hi}: {f} Hz {m}"
                );
            }
            let centre = fs / PI
                * ((4.0 * (PI * lo / fs).tan() * 4.0 * (PI * hi / fs).tan()).sqrt() / 4.0).atan();
            assert!((magnitude(&sos, centre, fs) - 1.0).abs() < 1e-9);
            assert!(magnitude(&sos, 0.0, fs) < 1e-12);
            assert!(magnitude(&sos, fs / 2.0, fs) < 1e-9);
            for f in [lo / 4.0, lo / 2.0, 0.5 * (lo + hi), hi * 1.5, fs * 0.45] {
                if f >= fs / 2.0 {
                    continue;
                }
                let (m, want) = (magnitude(&sos, f, fs), analog(order, lo, hi, fs, f));
                assert!(
                    (m - want).abs() < 1e-9,
                    "{order} {lo}-{hi}: {f} Hz {m} vs {want}"
                );
            }
        }
        // Order 4, 8-30 Hz at 160 Hz: 2 Hz is attenuated by more than 40 dB.
        let sos = butter_bandpass(4, 8.0, 30.0, 160.0).unwrap();
        assert!(magnitude(&sos, 2.0, 160.0) < 0.01);
    }

    #[test]
    fn zero_phase_filter_keeps_passband_and_removes_stopband() {
        let fs = 160.0;
        let sos = butter_bandpass(4, 8.0, 30.0, fs).unwrap();
        let n = 1600;
        let sig = |f: f64, i: usize| (2.0 * PI * f * i as f64 / fs).sin();
        let x: Vec<f64> = (0..n).map(|i| sig(15.0, i) + sig(2.0, i) + 3.0).collect();
        let y = sosfiltfilt(&sos, &x).unwrap();
        // Away from the edges, y is the 15 Hz sinusoid times |H|^2, in phase.
        let g = magnitude(&sos, 15.0, fs).powi(2);
        for (i, &v) in y.iter().enumerate().take(1200).skip(400) {
            assert!((v - g * sig(15.0, i)).abs() < 2e-3, "{i}: {v}");
        }
        assert!(sosfiltfilt(&sos, &x[..27]).is_err());
        assert!(sosfiltfilt(&sos, &x[..28]).is_ok());
    }

    #[test]
    fn bad_band_pass_requests_are_named() {
        let e = |o, lo, hi, fs| butter_bandpass(o, lo, hi, fs).unwrap_err().to_string();
        assert!(e(4, 30.0, 8.0, 160.0).contains("below the high edge"));
        assert!(e(4, 8.0, 8.0, 160.0).contains("below the high edge"));
        assert!(e(4, 8.0, 80.0, 160.0).contains("below Nyquist (80 Hz"));
        assert!(e(4, 0.0, 30.0, 160.0).contains("positive"));
        assert!(e(0, 8.0, 30.0, 160.0).contains("order 0"));
        assert!(e(9, 8.0, 30.0, 160.0).contains("order 9"));
        assert!(e(4, f64::NAN, 30.0, 160.0).contains("positive"));
    }

    fn trials() -> Trials {
        let (n_t, n_ch, s) = (3, 3, 100);
        Trials {
            fs: 100.0,
            channels: vec!["C3".into(), "Cz".into(), "C4".into()],
            n_samples: s,
            data: (0..n_t * n_ch * s).map(|i| i as f32).collect(),
            labels: vec![0, 1, 2],
        }
    }

    #[test]
    fn channels_are_selected_by_name_in_the_order_given() {
        let t = trials();
        let u = select_channels(&t, &["c4".into(), "C3".into()]).unwrap();
        assert_eq!(u.channels, ["C4", "C3"]);
        assert_eq!(u.channel(1, 0), t.channel(1, 2));
        assert_eq!(u.channel(2, 1), t.channel(2, 0));
        let e = select_channels(&t, &["C3".into(), "Fz".into()])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("unknown channel \"Fz\"") && e.contains("C3,Cz,C4"),
            "{e}"
        );
        let e = select_channels(&t, &["C3".into(), "c3".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("twice"), "{e}");
        assert!(select_channels(&t, &["C3".into()]).is_err());
    }

    #[test]
    fn windows_are_cropped_inside_the_trial_only() {
        let t = trials();
        let u = crop(&t, 0.25, 0.75).unwrap();
        assert_eq!(u.n_samples, 50);
        assert_eq!(u.channel(2, 1), &t.channel(2, 1)[25..75]);
        assert_eq!(crop(&t, 0.0, 1.0).unwrap(), t);
        let e = crop(&t, 0.5, 1.5).unwrap_err().to_string();
        assert!(e.contains("outside the trial (0:1 s"), "{e}");
        assert!(crop(&t, -0.1, 0.5).is_err());
        assert!(crop(&t, 0.5, 0.5)
            .unwrap_err()
            .to_string()
            .contains("START < END"));
        assert!(crop(&t, 0.5, 0.505).is_err());
    }

    #[test]
    fn band_pass_of_trials_filters_every_channel_the_same_for_any_thread_count() {
        let mut t = trials();
        t.data = (0..t.data.len())
            .map(|i| ((i % 100) as f32 * 0.7).sin() + (i / 100) as f32)
            .collect();
        let bp = BandPass {
            lo_hz: 5.0,
            hi_hz: 20.0,
            order: 2,
        };
        let a = bandpass(&t, &bp, Threads::ONE).unwrap();
        let b = bandpass(&t, &bp, Threads::new(3).unwrap()).unwrap();
        assert_eq!(a, b);
        let sos = butter_bandpass(2, 5.0, 20.0, 100.0).unwrap();
        let x: Vec<f64> = t.channel(1, 2).iter().map(|&v| f64::from(v)).collect();
        let want: Vec<f32> = sosfiltfilt(&sos, &x)
            .unwrap()
            .iter()
            .map(|&v| v as f32)
            .collect();
        assert_eq!(a.channel(1, 2), &want[..]);
        let bad = BandPass { hi_hz: 50.0, ..bp };
        assert!(bandpass(&t, &bad, Threads::ONE)
            .unwrap_err()
            .to_string()
            .contains("Nyquist"));
    }

    fn python() -> Option<std::path::PathBuf> {
        copilot_testkit::cross_check_python("SciPy cross-check of the band-pass")
    }

    #[test]
    fn sosfiltfilt_matches_scipy() {
        let Some(py) = python() else { return };
        let mut r = copilot_protocol::seed::rng(3);
        use rand::Rng;
        let x: Vec<f64> = (0..640).map(|_| r.random::<f64>() - 0.5).collect();
        let cases = [
            (4usize, 8.0, 30.0, 160.0),
            (3, 1.0, 40.0, 160.0),
            (2, 0.5, 100.0, 250.0),
        ];
        let input = serde_json::json!({"x": x, "cases": cases.iter().map(|c| [c.0 as f64, c.1, c.2, c.3]).collect::<Vec<_>>()});
        let script = r#"
import json, sys
import numpy as np
from scipy import signal
d = json.load(sys.stdin)
x = np.array(d["x"])
out = []
for o, lo, hi, fs in d["cases"]:
    sos = signal.butter(int(o), [lo, hi], btype="band", fs=fs, output="sos")
    w, h = signal.sosfreqz(sos, worN=[1.0, lo, 0.5 * (lo + hi), hi, 0.45 * fs], fs=fs)
    out.append({"y": signal.sosfiltfilt(sos, x).tolist(), "mag": np.abs(h).tolist(),
                "f": [1.0, lo, 0.5 * (lo + hi), hi, 0.45 * fs]})
print(json.dumps(out))
"#;
        let stdout = copilot_testkit::run_script(&py, script, &input.to_string());
        let theirs: Vec<serde_json::Value> = serde_json::from_slice(&stdout).unwrap();
        for ((o, lo, hi, fs), t) in cases.iter().zip(&theirs) {
            let sos = butter_bandpass(*o, *lo, *hi, *fs).unwrap();
            let ours = sosfiltfilt(&sos, &x).unwrap();
            let y: Vec<f64> = serde_json::from_value(t["y"].clone()).unwrap();
            let scale = y.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let err = ours
                .iter()
                .zip(&y)
                .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
            assert!(
                err <= 1e-9 * scale,
                "order {o}, {lo}-{hi} Hz: max |ours - SciPy| {err:e}"
            );
            let f: Vec<f64> = serde_json::from_value(t["f"].clone()).unwrap();
            let mag: Vec<f64> = serde_json::from_value(t["mag"].clone()).unwrap();
            for (f, m) in f.iter().zip(&mag) {
                let ours = magnitude(&sos, *f, *fs);
                assert!(
                    (ours - m).abs() < 1e-9,
                    "{o} {lo}-{hi}: |H({f})| {ours} vs SciPy {m}"
                );
            }
        }
    }
}
