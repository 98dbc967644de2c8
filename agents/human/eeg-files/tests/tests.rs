//! The crate's integration tests, in one binary: a module per subject.

mod artifact_fuzz_regression;
mod io_crosscheck;
