//! One module per `copilot` subcommand: argument struct plus `run`.

pub mod cache_arg;
pub mod calibrate;
pub mod chaos;
pub mod conformance;
pub mod dataset_arg;
pub mod eval;
pub mod inject;
pub mod orchestrator_kill;
pub mod output;
pub mod replay;
pub mod report;
pub mod reproduce;
pub mod role;
pub mod run;
pub mod run_options;
pub mod runs;
pub mod session;
pub mod session_folder;
pub mod sibling;
pub mod swap;
pub mod sweep;
pub mod train;
