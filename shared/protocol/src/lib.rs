//! The protocol every copilot process agrees on: the grid geometry and the information boundary
//! between roles ([`geometry`]), what each role answers per step ([`agent`]), what a step did and
//! its one frame builder ([`step`]), the frames and their checks ([`frames`], [`validate`]), the
//! service names ([`services`]), seeded portable random streams ([`seed`]), the artifact
//! envelope ([`artifact`]) and the epoched EEG trials every dataset reader produces and the
//! decoder takes ([`trials`]).
//!
//! This crate knows no role and no transport: the frames only derive iceoryx2's `ZeroCopySend`
//! marker so that `copilot-ipc` can publish them. Agents and the orchestrator depend on it,
//! never the other way round.

pub mod agent;
pub mod artifact;
pub mod control;
pub mod eeg;
pub mod frames;
pub mod geometry;
pub mod seed;
pub mod services;
pub mod snapshot;
pub mod step;
pub mod trials;
pub mod validate;

pub use agent::{BlockerOutput, HumanOutput, MachineOutput};
pub use geometry::{FullState, Move, Observation, Pos};
pub use step::StepInfo;
