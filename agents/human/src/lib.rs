//! The human agent: from motor-imagery EEG to the decoded commands the copilot merges.

pub mod calibration;
pub mod cv;
pub mod diagnostics;
pub mod eeg_process;
pub(crate) mod error;
pub mod features;
pub(crate) mod gram;
pub mod io;
pub mod lda;
#[cfg(feature = "lsl")]
pub mod lsl_source;
pub mod model;
pub mod online;
pub(crate) mod online_process;
pub(crate) mod parallel;
pub mod peer;
pub mod preprocess;
pub mod process;
pub mod recipe;
pub(crate) mod replay;
pub mod ring;
pub mod run_kind;
pub(crate) mod scripted;
pub mod source;
pub mod synthetic;
pub(crate) mod trials;
pub mod venv;

pub use calibration::{calibrate, Calibration};
pub use cv::DecoderConfig;
pub use error::HumanError;
pub use parallel::Threads;
pub use replay::ReplayHuman;
pub use scripted::ScriptedHuman;
pub use trials::Trials;
