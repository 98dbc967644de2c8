//! Calibration artifacts: one subject's out-of-fold decoder outputs, which the human agent
//! replays during a session (`copilot_human::ReplayHuman`).
//!
//! Stored with [`copilot_protocol::artifact`] (kind `CALB`, format [`FORMAT_VERSION`]): magic,
//! version and checksum are verified on load, and saving is atomic.

use crate::cv::{self, accuracy, argmax, DecoderConfig};
use crate::error::DecoderError;
use crate::error::Inconsistent;
use crate::model::DecoderModels;
use crate::parallel::Threads;
use crate::recipe::Recipe;
use crate::{Trials, N_CLASSES};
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
    pub trials_per_class: [usize; N_CLASSES],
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
) -> Result<Calibration, DecoderError> {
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
) -> Result<Calibration, DecoderError> {
    let n = trials.n_trials();
    if r.p_fc.len() != n || r.p_bp.len() != n || r.fold.len() != n {
        return Err(DecoderError::BadTrials {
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
        .map_err(|_| DecoderError::Config("more than 65535 folds".into()))?;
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
    let mut trials_per_class = [0; N_CLASSES];
    for &l in &trials.labels {
        trials_per_class[l as usize] += 1;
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
            trials_per_class,
            fc: accuracy(&r.p_fc, &trials.labels),
            bp: accuracy(&r.p_bp, &trials.labels),
            fused: accuracy(&fused, &trials.labels),
        },
        models: r.models.clone(),
    })
}

impl Calibration {
    /// Write atomically (no partial file under `path`, even on a crash).
    pub fn save(&self, path: &Path) -> Result<(), DecoderError> {
        artifact::save(path, KIND, FORMAT_VERSION, self)?;
        Ok(())
    }

    /// Read, verify the envelope, then check the contents are consistent.
    pub fn load(path: &Path) -> Result<Calibration, DecoderError> {
        let c: Calibration = artifact::load(path, KIND, FORMAT_VERSION)?;
        c.validate().map_err(|e| DecoderError::BadTrials {
            what: format!("{}: calibration", path.display()),
            detail: e.to_string(),
        })?;
        Ok(c)
    }

    /// Internal consistency: labels in range, posteriors finite and summing to ~1,
    /// summary matching the trials.
    pub fn validate(&self) -> Result<(), Inconsistent> {
        if self.trials.len() != self.summary.n_trials {
            return Err(format!(
                "{} trials stored, summary says {}",
                self.trials.len(),
                self.summary.n_trials
            )
            .into());
        }
        for (name, m) in [("FC", &self.models.fc), ("BP", &self.models.bp)] {
            m.validate()
                .map_err(|e| e.within(format_args!("{name} decoder")))?;
        }
        let d_fc = crate::features::n_fc(self.channels.len());
        let d_bp = crate::features::n_bp(self.channels.len());
        if self.models.fc.n_features() != d_fc || self.models.bp.n_features() != d_bp {
            return Err(format!(
                "decoders read {} FC and {} BP features; {} channels give {d_fc} and {d_bp}",
                self.models.fc.n_features(),
                self.models.bp.n_features(),
                self.channels.len()
            )
            .into());
        }
        for (i, t) in self.trials.iter().enumerate() {
            let held_out = |m: &crate::model::FeatureModels| {
                matches!(m.folds.get(t.fold as usize), Some(Some(_)))
            };
            if !(held_out(&self.models.fc) && held_out(&self.models.bp)) {
                return Err(format!("trial {i}: fold {} has no stored model", t.fold).into());
            }
            let labels = [t.label, t.a_fc, t.a_bp, t.a_pp];
            if labels.iter().any(|&l| l as usize >= N_CLASSES) {
                return Err(format!("trial {i}: class index outside 0..{N_CLASSES}").into());
            }
            for p in [t.p_fc, t.p_bp] {
                let s: f32 = p.iter().sum();
                if p.iter().any(|v| !v.is_finite() || *v < 0.0) || (s - 1.0).abs() > 1e-3 {
                    return Err(format!("trial {i}: posterior {p:?} is not a distribution").into());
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
            s.trials_per_class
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
