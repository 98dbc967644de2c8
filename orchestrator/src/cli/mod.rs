//! One module per `copilot` subcommand: argument struct plus `run`.

pub mod eval;
pub mod output;
pub mod reproduce;
