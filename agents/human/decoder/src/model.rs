//! The calibrated decoders, as a calibration artifact stores them: per feature set the z-score
//! of the calibration trials, the LDA of every cross-validation fold (fitted without that
//! fold's trials) and the LDA of all trials.
//!
//! Why keep the fold models: decoding a calibration trial's window online with the model of
//! the fold it was held out in gives exactly its out-of-fold posterior, so a run whose human
//! decodes EEG in the loop equals the run that replays the calibration's outputs
//! (`copilot_human::online`). A live stream, whose trials no fold holds out, is decoded by the
//! all-trials model.

use crate::error::Inconsistent;
use crate::lda::LinearModel;
use crate::scale::Standardiser;
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// A [`LinearModel`] in plain vectors (`coef` column-major, `d x k`, as nalgebra stores it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StoredLda {
    pub classes: Vec<u8>,
    pub center: Vec<f64>,
    pub coef: Vec<f64>,
    pub bias: Vec<f64>,
}

impl From<&LinearModel> for StoredLda {
    fn from(m: &LinearModel) -> StoredLda {
        StoredLda {
            classes: m.classes.clone(),
            center: m.center.iter().copied().collect(),
            coef: m.coef.as_slice().to_vec(),
            bias: m.bias.iter().copied().collect(),
        }
    }
}

impl StoredLda {
    /// The model back, after checking its shapes against `d` features.
    pub fn to_model(&self, d: usize) -> Result<LinearModel, Inconsistent> {
        let k = self.classes.len();
        if k < 2 || self.classes.iter().any(|&c| c as usize >= crate::N_CLASSES) {
            return Err(format!("classes {:?}: need 2 to 4 of 0..4", self.classes).into());
        }
        let want = d.checked_mul(k).ok_or("feature count overflows")?;
        if self.center.len() != d || self.coef.len() != want || self.bias.len() != k {
            return Err(format!(
                "shapes: center {} (want {d}), coef {} (want {want}), bias {} (want {k})",
                self.center.len(),
                self.coef.len(),
                self.bias.len()
            )
            .into());
        }
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if !(finite(&self.center) && finite(&self.coef) && finite(&self.bias)) {
            return Err("non-finite coefficients".into());
        }
        Ok(LinearModel {
            classes: self.classes.clone(),
            center: DVector::from_column_slice(&self.center),
            coef: DMatrix::from_column_slice(d, k, &self.coef),
            bias: DVector::from_column_slice(&self.bias),
        })
    }
}

/// One feature set's decoder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FeatureModels {
    pub scale: Standardiser,
    /// Per fold, the LDA fitted on the other folds (`None`: the fold held no trial).
    pub folds: Vec<Option<StoredLda>>,
    /// The LDA fitted on every calibration trial.
    pub all: StoredLda,
}

impl FeatureModels {
    /// Number of features the models read.
    pub fn n_features(&self) -> usize {
        self.scale.mean.len()
    }

    /// Shapes consistent: every model reads the z-score's features.
    pub fn validate(&self) -> Result<(), Inconsistent> {
        let d = self.n_features();
        if self.scale.sd.len() != d {
            return Err(format!("z-score: {d} means, {} SDs", self.scale.sd.len()).into());
        }
        if self
            .scale
            .mean
            .iter()
            .chain(&self.scale.sd)
            .any(|v| !v.is_finite())
        {
            return Err("z-score: non-finite values".into());
        }
        self.all
            .to_model(d)
            .map_err(|e| e.within("all-trials LDA"))?;
        for (k, m) in self.folds.iter().enumerate() {
            if let Some(m) = m {
                m.to_model(d)
                    .map_err(|e| e.within(format_args!("fold {k} LDA")))?;
            }
        }
        Ok(())
    }
}

/// Both decoders of a calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DecoderModels {
    pub fc: FeatureModels,
    pub bp: FeatureModels,
}
