//! Everything every copilot process agrees on: the grid geometry and the information boundary
//! between roles ([`geometry`]), what each role answers per step ([`agent`]), and seeded,
//! portable random streams ([`seed`]).
//!
//! This crate knows no role: agents and the orchestrator depend on it, never the other way round.

pub mod agent;
pub mod artifact;
pub mod frames;
pub mod geometry;
pub mod ipc;
pub mod memory;
pub mod nn;
pub mod seed;
pub mod services;
pub mod step;
pub mod validate;

pub use agent::{BlockerOutput, HumanOutput, MachineOutput};
pub use geometry::{FullState, Move, Observation, Pos};
pub use step::StepInfo;
