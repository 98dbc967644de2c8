//! The human agent: from motor-imagery EEG to the decoded commands the copilot merges.

pub mod scripted;

pub use scripted::ScriptedHuman;
