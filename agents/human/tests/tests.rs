//! The crate's integration tests, in one binary: a module per subject.

mod decoder_on_synthetic;
mod peer_crosscheck;
mod synthetic_spread;
