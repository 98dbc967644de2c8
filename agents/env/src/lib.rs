//! The target-approaching grid of Phang & Hirata (Section 2.3) and reference policies.
//!
//! [`GridEnv`] owns the world; [`GridEnv::observation`] and [`GridEnv::full_state`] are the only
//! ways to look at it, and they hand out the two views of the information boundary.

pub mod config;
pub(crate) mod grid;
pub(crate) mod policies;
#[cfg(feature = "process")]
pub mod process;

pub use config::{EnvConfig, EnvVariant};
pub use grid::{GridEnv, StepInfo};
pub use policies::{OraclePolicy, RandomPolicy, WallBlocker};
