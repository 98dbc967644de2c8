//! The run file: what a run leaves behind. [`recorder`] writes a crash-safe file of CRC-framed
//! chunks (header, step rows, events) and reads it back, also from a file cut short by a crash;
//! [`latency`] keeps the per-stage latency histograms that a run and `copilot report` print.
//!
//! [`folder`] says where runs live and resolves a run's name; [`json`] writes figures as JSON;
//! [`view`] is the header and summary as JSON for people and their tools.
//!
//! The study reads runs of the runtime only through this file and the `copilot run` contract.

pub mod folder;
pub mod json;
pub mod latency;
pub mod recorder;
pub mod view;
