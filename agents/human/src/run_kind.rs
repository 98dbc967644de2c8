//! The EEGMMIDB run-kind control (issue 13): how much of a 4-class accuracy can come from which
//! run a trial was recorded in rather than from the imagined movement.
//!
//! EEGMMIDB's four classes come from two kinds of runs: left/right fist imagery (runs 4, 8, 12:
//! classes 0, 1) and both fists/both feet imagery (runs 6, 10, 14: classes 2, 3). A decoder
//! that only recognises the run kind (electrode drift, fatigue, the block's order) already
//! separates {0, 1} from {2, 3}. The control decodes, with the calibration's features (FC and
//! BP, the same trial window and channels), LDA solver and stratified folds
//! ([`cv::decode`]: `cfg.folds` folds from `seed`):
//!
//! 1. the run kind from the rest (T0) periods between the trials, where no imagery happens:
//!    label 0 for a left/right-fist run, 1 for a fists/feet run;
//! 2. left vs right fist from the trials of runs 4/8/12 only, and both fists vs both feet from
//!    the trials of runs 6/10/14 only: two 2-class problems within one run kind, which the run
//!    kind cannot help.
//!
//! # Verdict rule
//!
//! Chance is the majority-class fraction `p0` of the rest periods; its binomial SD over `n`
//! periods is `sqrt(p0 (1 - p0) / n)`. The run kind counts as revealed when the best of the
//! FC, BP and fused run-kind accuracies exceeds `p0 + 2 SD` (one-sided, about 2.3 % false
//! alarms per decoder on data without a run-kind signal).

use copilot_decoder::cv::{self, accuracy, DecoderConfig};
use copilot_decoder::DecoderError;
use copilot_decoder::Threads;
use copilot_decoder::Trials;
use copilot_eeg_files::{eegmmidb, IoError};
use serde::{Deserialize, Serialize};
use std::path::Path;
use thiserror::Error;

/// How many binomial SDs above chance a run-kind accuracy must be to count as revealing.
pub const SD_MARGIN: f64 = 2.0;

#[derive(Debug, Error)]
pub enum RunKindError {
    #[error(transparent)]
    Io(#[from] IoError),
    #[error("run-kind control, {what}: {source}")]
    Decode {
        what: &'static str,
        #[source]
        source: DecoderError,
    },
}

/// 10-fold accuracies of one 2-class problem.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TwoClassAccuracy {
    pub n_trials: usize,
    /// Trials of class 0 and class 1 (see the field of [`RunKindControl`] for what they are).
    pub trials_per_class: [usize; 2],
    /// Majority-class fraction.
    pub chance: f64,
    pub fc: f64,
    pub bp: f64,
    pub fused: f64,
}

impl TwoClassAccuracy {
    /// The highest of the FC, BP and fused accuracies, with its decoder's name.
    pub fn best(&self) -> (&'static str, f64) {
        let mut best = ("FC", self.fc);
        for (name, v) in [("BP", self.bp), ("fused", self.fused)] {
            if v > best.1 {
                best = (name, v);
            }
        }
        best
    }
}

/// The run-kind control of one EEGMMIDB subject.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunKindControl {
    /// Seed of the fold assignment (the calibration's).
    pub seed: u64,
    pub folds: usize,
    /// Run kind decoded from the rest (T0) periods; class 0 = left/right-fist run (4/8/12),
    /// class 1 = fists/feet run (6/10/14).
    pub run_kind: TwoClassAccuracy,
    /// `chance + SD_MARGIN * sqrt(chance (1 - chance) / n)` of the rest periods.
    pub threshold: f64,
    /// Whether the best run-kind accuracy exceeds `threshold`.
    pub run_kind_revealed: bool,
    /// Left fist (0) vs right fist (1), trials of runs 4/8/12 only.
    pub left_right: TwoClassAccuracy,
    /// Both fists (0) vs both feet (1), trials of runs 6/10/14 only.
    pub fists_feet: TwoClassAccuracy,
    /// One sentence computed from the numbers above.
    pub verdict: String,
}

/// The control of the subject in `dir` with the reader's default window and channels (those
/// `copilot calibrate` uses).
pub fn run_kind_control(
    dir: &Path,
    cfg: &DecoderConfig,
    seed: u64,
    threads: Threads,
) -> Result<RunKindControl, RunKindError> {
    run_kind_control_with(dir, &eegmmidb::Options::default(), cfg, seed, threads)
}

/// The control of the subject in `dir`, imagery trials and rest periods epoched with `opts`.
pub fn run_kind_control_with(
    dir: &Path,
    opts: &eegmmidb::Options,
    cfg: &DecoderConfig,
    seed: u64,
    threads: Threads,
) -> Result<RunKindControl, RunKindError> {
    let imagery = eegmmidb::read_subject_with(dir, opts)?;
    let rest = eegmmidb::read_rest_with(dir, opts)?;
    control_from_trials(&rest, &imagery, cfg, seed, threads)
}

/// The control from epoched data: `rest` labelled by run kind (0/1, as
/// [`eegmmidb::read_rest_with`] gives them), `imagery` the 4-class trials (classes 0/1 from the
/// left/right runs, 2/3 from the fists/feet runs).
pub fn control_from_trials(
    rest: &Trials,
    imagery: &Trials,
    cfg: &DecoderConfig,
    seed: u64,
    threads: Threads,
) -> Result<RunKindControl, RunKindError> {
    let decode = |what: &'static str, t: &Trials| {
        two_class_accuracy(t, cfg, seed, threads)
            .map_err(|source| RunKindError::Decode { what, source })
    };
    let wrap = |what: &'static str| move |source| RunKindError::Decode { what, source };
    if let Some(&l) = rest.labels.iter().find(|&&l| l > 1) {
        return Err(wrap("rest periods")(DecoderError::BadTrials {
            what: "rest periods".into(),
            detail: format!("run-kind label {l}, expected 0 or 1"),
        }));
    }
    let run_kind = decode("run kind from rest periods", rest)?;
    let lr = select_pair(imagery, [0, 1]).map_err(wrap("left vs right fist"))?;
    let left_right = decode("left vs right fist", &lr)?;
    let ff = select_pair(imagery, [2, 3]).map_err(wrap("both fists vs both feet"))?;
    let fists_feet = decode("both fists vs both feet", &ff)?;
    let threshold = threshold(run_kind.chance, run_kind.n_trials);
    let (best_name, best) = run_kind.best();
    let run_kind_revealed = best > threshold;
    let verdict = if run_kind_revealed {
        format!(
            "rest periods predict the run kind at {best:.3} ({best_name}; chance {:.3}, threshold {threshold:.3}, n = {}): part of the 4-class accuracy may come from the run, not the imagery, while the within-run accuracies (fused: left/right {:.3}, fists/feet {:.3}) are free of it",
            run_kind.chance, run_kind.n_trials, left_right.fused, fists_feet.fused
        )
    } else {
        format!(
            "rest periods do not reveal the run kind (best {best:.3}, {best_name}; chance {:.3}, threshold {threshold:.3}, n = {}): no sign that the 4-class accuracy comes from the run rather than the imagery",
            run_kind.chance, run_kind.n_trials
        )
    };
    Ok(RunKindControl {
        seed,
        folds: cfg.folds,
        run_kind,
        threshold,
        run_kind_revealed,
        left_right,
        fists_feet,
        verdict,
    })
}

/// `chance + SD_MARGIN` binomial SDs over `n` trials.
pub fn threshold(chance: f64, n: usize) -> f64 {
    if n == 0 {
        return 1.0;
    }
    chance + SD_MARGIN * (chance * (1.0 - chance) / n as f64).sqrt()
}

/// Cross-validated accuracies of a problem whose labels are 0 and 1.
fn two_class_accuracy(
    t: &Trials,
    cfg: &DecoderConfig,
    seed: u64,
    threads: Threads,
) -> Result<TwoClassAccuracy, DecoderError> {
    let mut trials_per_class = [0usize; 2];
    for &l in &t.labels {
        match trials_per_class.get_mut(usize::from(l)) {
            Some(c) => *c += 1,
            None => {
                return Err(DecoderError::BadTrials {
                    what: "2-class problem".into(),
                    detail: format!("label {l}, expected 0 or 1"),
                })
            }
        }
    }
    // The folds refuse a class with fewer trials than folds, but only among the classes present.
    if let Some(class) = trials_per_class.iter().position(|&c| c == 0) {
        return Err(DecoderError::TooFewTrials {
            what: "2-class problem".into(),
            class: class as u8,
            count: 0,
            folds: cfg.folds,
        });
    }
    let r = cv::decode(t, cfg, seed, threads)?;
    let fused = cv::fuse(&r.p_fc, &r.p_bp);
    let n = t.n_trials();
    Ok(TwoClassAccuracy {
        n_trials: n,
        trials_per_class,
        // n > 0: both classes have trials.
        chance: trials_per_class[0].max(trials_per_class[1]) as f64 / n as f64,
        fc: accuracy(&r.p_fc, &t.labels),
        bp: accuracy(&r.p_bp, &t.labels),
        fused: accuracy(&fused, &t.labels),
    })
}

/// The trials of classes `pair[0]` and `pair[1]`, relabelled 0 and 1, in their order.
fn select_pair(t: &Trials, pair: [u8; 2]) -> Result<Trials, DecoderError> {
    cv::check_trials(t)?;
    let per = t
        .n_channels()
        .checked_mul(t.n_samples)
        .filter(|&p| p > 0)
        .ok_or_else(|| DecoderError::BadTrials {
            what: "trials".into(),
            detail: format!(
                "{} channels x {} samples per trial",
                t.n_channels(),
                t.n_samples
            ),
        })?;
    let mut data = Vec::new();
    let mut labels = Vec::new();
    for (trial, &l) in t.data.chunks_exact(per).zip(&t.labels) {
        if let Some(k) = pair.iter().position(|&c| c == l) {
            data.extend_from_slice(trial);
            labels.push(k as u8);
        }
    }
    Ok(Trials {
        fs: t.fs,
        channels: t.channels.clone(),
        n_samples: t.n_samples,
        data,
        labels,
    })
}

impl RunKindControl {
    /// A short human-readable report (printed by `copilot calibrate`).
    pub fn describe(&self) -> String {
        let row = |name: &str, what: &str, a: &TwoClassAccuracy| {
            format!(
                "  {name:<22} {:>4} ({:>3}/{:<3})  {:.3}  {:.3}  {:.3}  {:.3}  {what}\n",
                a.n_trials,
                a.trials_per_class[0],
                a.trials_per_class[1],
                a.fc,
                a.bp,
                a.fused,
                a.chance
            )
        };
        let mut out = format!(
            "run-kind control ({} folds, seed {}):\n  {:<22} {:>14}     FC     BP  fused chance\n",
            self.folds, self.seed, "problem", "n (class 0/1)"
        );
        out.push_str(&row(
            "run kind from rest",
            "T0 periods, left/right runs vs fists/feet runs",
            &self.run_kind,
        ));
        out.push_str(&row("left vs right fist", "runs 4/8/12", &self.left_right));
        out.push_str(&row("both fists vs feet", "runs 6/10/14", &self.fists_feet));
        out.push_str(&format!(
            "  threshold (chance + {SD_MARGIN} binomial SD): {:.3}\n  verdict: {}\n",
            self.threshold, self.verdict
        ));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;
    use std::f64::consts::PI;

    fn s001() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/eegmmidb/S001")
    }

    #[test]
    fn s001_control_has_the_expected_structure() {
        let cfg = DecoderConfig::default();
        let c = run_kind_control(&s001(), &cfg, 1, Threads::available()).unwrap();
        let imagery = eegmmidb::read_subject(&s001()).unwrap();
        let count = |k: u8| imagery.labels.iter().filter(|&&l| l == k).count();
        assert!(c.run_kind.trials_per_class.iter().all(|&n| n > 0), "{c:?}");
        assert_eq!(
            c.run_kind.trials_per_class[0] + c.run_kind.trials_per_class[1],
            c.run_kind.n_trials
        );
        assert_eq!(c.left_right.trials_per_class, [count(0), count(1)]);
        assert_eq!(c.fists_feet.trials_per_class, [count(2), count(3)]);
        assert_eq!(c.left_right.n_trials, count(0) + count(1));
        assert_eq!(c.fists_feet.n_trials, count(2) + count(3));
        for a in [c.run_kind, c.left_right, c.fists_feet] {
            for v in [a.fc, a.bp, a.fused, a.chance] {
                assert!((0.0..=1.0).contains(&v), "{a:?}");
            }
            assert!(a.chance >= 0.5);
        }
        assert!(c.threshold > c.run_kind.chance && c.threshold < 1.0);
        assert_eq!(c.run_kind_revealed, c.run_kind.best().1 > c.threshold);
        assert_eq!(
            c.run_kind_revealed,
            c.verdict.starts_with("rest periods predict")
        );
        assert_eq!((c.seed, c.folds), (1, 10));
        assert!(c.describe().contains("verdict: rest periods"));
    }

    /// Noise trials (4 channels, 1 s at 160 Hz); with `signal`, `kind` 1 adds a common 10 Hz
    /// rhythm to every channel (raising their correlations and alpha power).
    fn noise_trials(labels: Vec<u8>, signal: &dyn Fn(u8) -> f64, seed: u64) -> Trials {
        let mut r = copilot_protocol::seed::rng(seed);
        let (n_ch, n_s, fs) = (4, 160, 160.0);
        let mut data = Vec::with_capacity(labels.len() * n_ch * n_s);
        for &l in &labels {
            let amp = signal(l);
            let phase = r.random::<f64>() * 2.0 * PI;
            for _ in 0..n_ch {
                for s in 0..n_s {
                    let common = amp * (2.0 * PI * 10.0 * s as f64 / fs + phase).sin();
                    data.push((r.random::<f64>() - 0.5 + common) as f32);
                }
            }
        }
        Trials {
            fs,
            channels: (0..n_ch).map(|c| format!("c{c}")).collect(),
            n_samples: n_s,
            data,
            labels,
        }
    }

    fn control(rest_signal: f64) -> RunKindControl {
        let rest_labels: Vec<u8> = (0..60).map(|i| (i % 2) as u8).collect();
        let rest = noise_trials(rest_labels, &|l| if l == 1 { rest_signal } else { 0.0 }, 3);
        // Imagery: classes 1 and 3 carry the rhythm, so each within-kind pair is decodable.
        let imagery_labels: Vec<u8> = (0..80).map(|i| (i % 4) as u8).collect();
        let imagery = noise_trials(imagery_labels, &|l| f64::from(l % 2) * 0.5, 4);
        control_from_trials(&rest, &imagery, &DecoderConfig::default(), 1, Threads::ONE).unwrap()
    }

    #[test]
    fn a_decodable_run_kind_flips_the_verdict() {
        let plain = control(0.0);
        assert!(!plain.run_kind_revealed, "{plain:?}");
        assert!(
            plain.verdict.starts_with("rest periods do not reveal"),
            "{}",
            plain.verdict
        );
        assert_eq!(plain.run_kind.chance, 0.5);
        assert_eq!(plain.run_kind.trials_per_class, [30, 30]);
        assert!((plain.threshold - (0.5 + 2.0 * (0.25f64 / 60.0).sqrt())).abs() < 1e-12);

        let leaky = control(0.5);
        assert!(leaky.run_kind_revealed, "{leaky:?}");
        assert!(leaky.run_kind.best().1 > 0.9, "{leaky:?}");
        assert!(
            leaky
                .verdict
                .starts_with("rest periods predict the run kind"),
            "{}",
            leaky.verdict
        );
        // The imagery part is the same data both times.
        assert_eq!(plain.left_right, leaky.left_right);
        for a in [leaky.left_right, leaky.fists_feet] {
            assert_eq!((a.n_trials, a.trials_per_class), (40, [20, 20]));
            assert!(a.fused > 0.8, "{a:?}");
        }
    }

    #[test]
    fn a_missing_class_or_a_bad_rest_label_is_named() {
        let rest = noise_trials((0..40).map(|i| (i % 2) as u8).collect(), &|_| 0.0, 1);
        let only_lr = noise_trials((0..40).map(|i| (i % 2) as u8).collect(), &|_| 0.0, 2);
        let cfg = DecoderConfig::default();
        let e = control_from_trials(&rest, &only_lr, &cfg, 1, Threads::ONE)
            .unwrap_err()
            .to_string();
        assert!(e.contains("both fists vs both feet"), "{e}");
        let mut bad = rest.clone();
        bad.labels[0] = 2;
        let e = control_from_trials(&bad, &only_lr, &cfg, 1, Threads::ONE)
            .unwrap_err()
            .to_string();
        assert!(e.contains("run-kind label 2"), "{e}");
    }

    #[test]
    fn threshold_is_chance_plus_two_binomial_sds() {
        assert!((threshold(0.5, 100) - 0.6).abs() < 1e-12);
        assert_eq!(threshold(0.5, 0), 1.0);
    }
}
