//! The human agent: from motor-imagery EEG to the decoded commands the copilot merges.

pub mod calibration;
pub mod cv;
pub mod error;
pub mod features;
pub mod gram;
pub mod io;
pub mod lda;
pub mod parallel;
pub mod peer;
pub mod process;
pub mod replay;
pub mod scripted;
pub mod synthetic;
pub mod trials;

pub use calibration::{calibrate, Calibration};
pub use cv::DecoderConfig;
pub use error::HumanError;
pub use parallel::Threads;
pub use replay::ReplayHuman;
pub use scripted::ScriptedHuman;
pub use trials::Trials;
