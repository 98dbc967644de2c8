//! The human agent: from motor-imagery EEG to the decoded commands the copilot merges.
//!
//! This crate is the human role's simulation and processes: the synthetic EEG generator, the
//! scripted and replayed humans, the online decoder, the EEG source (recorded trials or a live
//! LSL stream) and the `copilot-human` / `copilot-eeg` processes. The dataset files are
//! copilot-eeg-files', the decoder (features, LDA, cross-validation, calibration, diagnostics)
//! copilot-decoder's; [`trials_of`] makes a calibration recipe's recording into trials with
//! both, and [`calibrate`] calibrates a dataset's subjects with them (`copilot calibrate`).

pub mod calibrate;
pub mod eeg_process;
pub mod error;
#[cfg(feature = "lsl")]
pub mod lsl_source;
pub mod online;
pub(crate) mod online_process;
pub mod process;
pub(crate) mod replay;
pub mod ring;
pub mod run_kind;
pub(crate) mod scripted;
pub mod source;
pub mod synthetic;
pub mod trials_of;

pub use error::HumanError;
pub use replay::ReplayHuman;
pub use scripted::ScriptedHuman;
