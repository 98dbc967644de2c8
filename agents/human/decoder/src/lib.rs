//! The decoder of the human role: from epoched EEG trials (arrays, [`Trials`]) and a
//! [`recipe::Recipe`] to features, LDA decoders, cross-validated outputs, the calibration
//! artifact and its diagnostics. It reads no dataset file: the readers (copilot-eeg-files) and
//! the synthetic generator (copilot-human) make the trials, `copilot_human::trials_of` turns a
//! recipe's recording into them.

pub mod calibration;
pub mod cv;
pub mod diagnostics;
pub mod error;
pub mod features;
pub(crate) mod gram;
pub mod lda;
pub mod model;
pub(crate) mod parallel;
pub mod preprocess;
pub mod recipe;
pub mod scale;

pub use calibration::{calibrate, Calibration};
pub use copilot_protocol::trials::{TrialOrigin, Trials, N_CLASSES};
pub use cv::DecoderConfig;
pub use error::{DecoderError, Inconsistent};
pub use parallel::Threads;
