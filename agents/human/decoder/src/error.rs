//! Errors of the decoding pipeline (features, LDA, cross-validation, calibration artifacts).

use copilot_protocol::artifact::ArtifactError;
use thiserror::Error;

/// A stored decoder or calibration whose contents contradict each other (shapes, ranges,
/// non-finite numbers): what is wrong and where, found by `validate`. The file passed its
/// envelope checks; its contents did not.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("{0}")]
pub struct Inconsistent(pub String);

impl Inconsistent {
    /// The same inconsistency, said of a part (`what: detail`).
    pub fn within(self, what: impl std::fmt::Display) -> Inconsistent {
        Inconsistent(format!("{what}: {}", self.0))
    }
}

impl From<&str> for Inconsistent {
    fn from(s: &str) -> Inconsistent {
        Inconsistent(s.to_string())
    }
}

impl From<String> for Inconsistent {
    fn from(s: String) -> Inconsistent {
        Inconsistent(s)
    }
}

#[derive(Debug, Error)]
pub enum DecoderError {
    #[error("{what}: class {class} has {count} trial(s), fewer than the {folds} cross-validation folds; record more trials of that class or lower the number of folds")]
    TooFewTrials {
        what: String,
        class: u8,
        count: usize,
        folds: usize,
    },
    #[error("{what}: {detail}")]
    BadTrials { what: String, detail: String },
    #[error("leave-one-run-out cross-validation needs trials from at least 2 recording runs, but {detail}; use stratified folds")]
    TooFewRuns { detail: String },
    #[error("{what}: non-finite feature values (a flat or NaN channel?); check the recording")]
    NonFinite { what: String },
    #[error("LDA: {0}")]
    Lda(String),
    #[error("decoder configuration: {0}")]
    Config(String),
    #[error(transparent)]
    Artifact(#[from] ArtifactError),
}
