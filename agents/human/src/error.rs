//! Errors of the decoding pipeline (features, LDA, cross-validation, calibration artifacts).

use crate::io::IoError;
use copilot_protocol::artifact::ArtifactError;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum HumanError {
    #[error("{what}: class {class} has {count} trial(s), fewer than the {folds} cross-validation folds; record more trials of that class or lower the number of folds")]
    TooFewTrials {
        what: String,
        class: u8,
        count: usize,
        folds: usize,
    },
    #[error("{what}: {detail}")]
    BadTrials { what: String, detail: String },
    #[error("{what}: non-finite feature values (a flat or NaN channel?); check the recording")]
    NonFinite { what: String },
    #[error("LDA: {0}")]
    Lda(String),
    #[error("decoder configuration: {0}")]
    Config(String),
    #[error(transparent)]
    Artifact(#[from] ArtifactError),
    #[error(transparent)]
    Io(#[from] IoError),
}
