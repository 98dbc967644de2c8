//! The human agent: from motor-imagery EEG to the decoded commands the copilot merges.

pub mod io;
pub mod scripted;
pub mod trials;

pub use scripted::ScriptedHuman;
pub use trials::Trials;
