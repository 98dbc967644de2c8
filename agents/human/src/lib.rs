//! The human agent: from motor-imagery EEG to the decoded commands the copilot merges.

pub mod cv;
pub mod error;
pub mod features;
pub mod io;
pub mod lda;
pub mod scripted;
pub mod trials;

pub use error::HumanError;
pub use scripted::ScriptedHuman;
pub use trials::Trials;
