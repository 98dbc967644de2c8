//! Calibration artifacts: one subject's out-of-fold decoder outputs, which the human agent
//! replays during a session ([`crate::replay::ReplayHuman`]).
//!
//! Stored with [`copilot_protocol::artifact`] (kind `CALB`, format [`FORMAT_VERSION`]): magic,
//! version and checksum are verified on load, and saving is atomic.

use crate::cv::{self, accuracy, argmax, DecoderConfig};
use crate::error::HumanError;
use crate::model::DecoderModels;
use crate::parallel::Threads;
use crate::recipe::Recipe;
use crate::trials::{Trials, N_CLASSES};
use copilot_protocol::artifact;
use serde::{Deserialize, Serialize};
use std::path::Path;

pub const KIND: [u8; 4] = *b"CALB";
/// 2: the decoders' models and the trials' recipe are stored (for the online decoder).
pub const FORMAT_VERSION: u32 = 2;

/// Where the trials came from; filled in by the caller of [`calibrate`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Provenance {
    /// `synthetic-kaya`, `synthetic-bci2a`, `kaya`, `bci2a` or `eegmmidb`.
    pub dataset: String,
    /// Subject number within the dataset.
    pub subject: u32,
    /// The recording files read (empty for synthetic data).
    pub files: Vec<String>,
    /// Names of classes 0..4 in this dataset (what drives Left, Right, Up, Down).
    pub class_names: Vec<String>,
    /// How the trials were made (`None`: trials given by the caller, which nothing can
    /// re-read; such a calibration can be replayed but not streamed by the EEG source).
    pub recipe: Option<Recipe>,
}

/// The decoders' out-of-fold outputs for one trial.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrialOutput {
    /// True class (= move index).
    pub label: u8,
    /// The cross-validation fold the trial was held out in.
    pub fold: u16,
    pub a_fc: u8,
    pub a_bp: u8,
    /// Argmax of the fused (f64) posterior.
    pub a_pp: u8,
    pub p_fc: [f32; N_CLASSES],
    pub p_bp: [f32; N_CLASSES],
}

/// 10-fold accuracies of the three decoded labels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AccuracySummary {
    pub n_trials: usize,
    pub per_class: [usize; N_CLASSES],
    pub fc: f64,
    pub bp: f64,
    pub fused: f64,
}

/// One subject's calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    pub provenance: Provenance,
    /// Seed of the fold assignment.
    pub seed: u64,
    pub channels: Vec<String>,
    pub fs: f64,
    pub n_samples: usize,
    /// `CARGO_PKG_VERSION` of the copilot-human crate that wrote it.
    pub software_version: String,
    pub decoder: DecoderConfig,
    pub trials: Vec<TrialOutput>,
    pub summary: AccuracySummary,
    /// The decoders behind the outputs (fold models and all-trials models).
    pub models: DecoderModels,
}

/// Decode `trials` with 10-fold CV (folds from `seed`) and package the outputs.
pub fn calibrate(
    trials: &Trials,
    cfg: &DecoderConfig,
    seed: u64,
    provenance: Provenance,
    threads: Threads,
) -> Result<Calibration, HumanError> {
    let r = cv::decode(trials, cfg, seed, threads)?;
    from_decode(trials, cfg, seed, provenance, &r)
}

/// The calibration of a decoding run `r` of `trials` (what [`calibrate`] packages; callers
/// that also want the `f64` posteriors, e.g. for [`crate::diagnostics`], decode once with
/// [`cv::decode`] and call this).
pub fn from_decode(
    trials: &Trials,
    cfg: &DecoderConfig,
    seed: u64,
    provenance: Provenance,
    r: &cv::DecodeResult,
) -> Result<Calibration, HumanError> {
    let n = trials.n_trials();
    if r.p_fc.len() != n || r.p_bp.len() != n || r.fold.len() != n {
        return Err(HumanError::BadTrials {
            what: "calibration".into(),
            detail: format!(
                "{n} trials, {} FC and {} BP posteriors, {} fold indices",
                r.p_fc.len(),
                r.p_bp.len(),
                r.fold.len()
            ),
        });
    }
    let fused = cv::fuse(&r.p_fc, &r.p_bp);
    let to32 = |p: &[f64; N_CLASSES]| p.map(|v| v as f32);
    let fold = r
        .fold
        .iter()
        .map(|&k| u16::try_from(k))
        .collect::<Result<Vec<u16>, _>>()
        .map_err(|_| HumanError::Config("more than 65535 folds".into()))?;
    let outputs = (0..trials.n_trials())
        .map(|i| TrialOutput {
            label: trials.labels[i],
            fold: fold[i],
            a_fc: argmax(&r.p_fc[i]),
            a_bp: argmax(&r.p_bp[i]),
            a_pp: argmax(&fused[i]),
            p_fc: to32(&r.p_fc[i]),
            p_bp: to32(&r.p_bp[i]),
        })
        .collect();
    let mut per_class = [0; N_CLASSES];
    for &l in &trials.labels {
        per_class[l as usize] += 1;
    }
    Ok(Calibration {
        provenance,
        seed,
        channels: trials.channels.clone(),
        fs: trials.fs,
        n_samples: trials.n_samples,
        software_version: env!("CARGO_PKG_VERSION").to_string(),
        decoder: *cfg,
        trials: outputs,
        summary: AccuracySummary {
            n_trials: trials.n_trials(),
            per_class,
            fc: accuracy(&r.p_fc, &trials.labels),
            bp: accuracy(&r.p_bp, &trials.labels),
            fused: accuracy(&fused, &trials.labels),
        },
        models: r.models.clone(),
    })
}

impl Calibration {
    /// Write atomically (no partial file under `path`, even on a crash).
    pub fn save(&self, path: &Path) -> Result<(), HumanError> {
        artifact::save(path, KIND, FORMAT_VERSION, self)?;
        Ok(())
    }

    /// Read, verify the envelope, then check the contents are consistent.
    pub fn load(path: &Path) -> Result<Calibration, HumanError> {
        let c: Calibration = artifact::load(path, KIND, FORMAT_VERSION)?;
        c.validate().map_err(|detail| HumanError::BadTrials {
            what: format!("{}: calibration", path.display()),
            detail,
        })?;
        Ok(c)
    }

    /// Internal consistency: labels in range, posteriors finite and summing to ~1,
    /// summary matching the trials.
    pub fn validate(&self) -> Result<(), String> {
        if self.trials.len() != self.summary.n_trials {
            return Err(format!(
                "{} trials stored, summary says {}",
                self.trials.len(),
                self.summary.n_trials
            ));
        }
        for (name, m) in [("FC", &self.models.fc), ("BP", &self.models.bp)] {
            m.validate().map_err(|e| format!("{name} decoder: {e}"))?;
        }
        let d_fc = crate::features::n_fc(self.channels.len());
        let d_bp = crate::features::n_bp(self.channels.len());
        if self.models.fc.n_features() != d_fc || self.models.bp.n_features() != d_bp {
            return Err(format!(
                "decoders read {} FC and {} BP features; {} channels give {d_fc} and {d_bp}",
                self.models.fc.n_features(),
                self.models.bp.n_features(),
                self.channels.len()
            ));
        }
        for (i, t) in self.trials.iter().enumerate() {
            let held_out = |m: &crate::model::FeatureModels| {
                matches!(m.folds.get(t.fold as usize), Some(Some(_)))
            };
            if !(held_out(&self.models.fc) && held_out(&self.models.bp)) {
                return Err(format!("trial {i}: fold {} has no stored model", t.fold));
            }
            let labels = [t.label, t.a_fc, t.a_bp, t.a_pp];
            if labels.iter().any(|&l| l as usize >= N_CLASSES) {
                return Err(format!("trial {i}: class index outside 0..{N_CLASSES}"));
            }
            for p in [t.p_fc, t.p_bp] {
                let s: f32 = p.iter().sum();
                if p.iter().any(|v| !v.is_finite() || *v < 0.0) || (s - 1.0).abs() > 1e-3 {
                    return Err(format!("trial {i}: posterior {p:?} is not a distribution"));
                }
            }
        }
        Ok(())
    }

    /// A short human-readable summary (used by `copilot calibrate --inspect`).
    pub fn describe(&self) -> String {
        let p = &self.provenance;
        let s = &self.summary;
        let mut out = format!(
            "calibration: dataset {} subject {}, {} trials ({} per class), {} channels at {} Hz, {} samples/trial\n",
            p.dataset,
            p.subject,
            s.n_trials,
            s.per_class
                .iter()
                .map(|c| c.to_string())
                .collect::<Vec<_>>()
                .join("/"),
            self.channels.len(),
            self.fs,
            self.n_samples
        );
        out.push_str(&format!(
            "  decoder: LDA {} , {} folds, seed {}; written by copilot-human {}\n",
            self.decoder.solver.name(),
            self.decoder.folds,
            self.seed,
            self.software_version
        ));
        if !p.class_names.is_empty() {
            out.push_str(&format!(
                "  classes (left/right/up/down): {}\n",
                p.class_names.join(", ")
            ));
        }
        if !p.files.is_empty() {
            out.push_str(&format!("  files: {}\n", p.files.join(", ")));
        }
        out.push_str(&format!("  channels: {}\n", self.channels.join(" ")));
        out.push_str(&format!(
            "  10-fold accuracy: FC {:.3}  BP {:.3}  fused {:.3}\n",
            s.fc, s.bp, s.fused
        ));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::{generate, Preset};

    fn small() -> Calibration {
        let mut t = generate(Preset::Kaya, 4, 3);
        // 40 trials per class keeps the test fast.
        let keep: Vec<usize> = (0..t.n_trials())
            .filter(|&i| {
                let c = t.labels[i];
                t.labels[..i].iter().filter(|&&l| l == c).count() < 40
            })
            .collect();
        let per = t.n_channels() * t.n_samples;
        t.data = keep
            .iter()
            .flat_map(|&i| t.data[i * per..(i + 1) * per].to_vec())
            .collect();
        t.labels = keep.iter().map(|&i| t.labels[i]).collect();
        let prov = Provenance {
            dataset: "synthetic-kaya".into(),
            subject: 4,
            files: vec![],
            class_names: Preset::Kaya
                .info()
                .class_names
                .iter()
                .map(|s| s.to_string())
                .collect(),
            recipe: None,
        };
        calibrate(&t, &DecoderConfig::default(), 7, prov, Threads::ONE).unwrap()
    }

    #[test]
    fn round_trip_and_corruption_is_named() {
        let c = small();
        assert_eq!(c.trials.len(), 160);
        assert_eq!(c.summary.per_class, [40; 4]);
        assert!(c.validate().is_ok());
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s4.calb");
        c.save(&p).unwrap();
        assert_eq!(Calibration::load(&p).unwrap(), c);
        assert!(c.describe().contains("subject 4"));
        let mut bytes = std::fs::read(&p).unwrap();
        let n = bytes.len();
        bytes[n - 3] ^= 1;
        std::fs::write(&p, &bytes).unwrap();
        let e = Calibration::load(&p).unwrap_err().to_string();
        assert!(e.contains("checksum") && e.contains("s4.calb"), "{e}");
        std::fs::write(&p, &bytes[..20]).unwrap();
        assert!(Calibration::load(&p)
            .unwrap_err()
            .to_string()
            .contains("truncated"));
    }

    #[test]
    fn accuracies_match_the_stored_labels() {
        let c = small();
        let n = c.trials.len() as f64;
        let fc = c.trials.iter().filter(|t| t.a_fc == t.label).count() as f64 / n;
        let pp = c.trials.iter().filter(|t| t.a_pp == t.label).count() as f64 / n;
        assert_eq!(fc, c.summary.fc);
        assert_eq!(pp, c.summary.fused);
    }
}
