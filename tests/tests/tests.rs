//! The cross-crate and cross-process integration tests, in one binary (as iceoryx2 keeps its
//! own): one link of the workspace's crates instead of one per file. Each module is one
//! subject; `common` holds the helpers they share (the role binaries, run names, run specs).

mod common;

mod bridge;
mod cache_rule;
mod cli_closed_stdout;
mod cli_damaged_runs;
mod cli_options;
mod conformance;
mod conformance_online;
mod conformance_replay;
mod conformance_trained;
mod crate_arrows;
mod evaluator;
mod export_roundtrip;
mod fault_bounds;
mod fault_chaos;
mod fault_cleanup;
mod fault_determinism;
mod fault_security;
mod fault_stopped;
mod fault_swap;
mod foreign_frames;
mod lsl_source;
mod online_human;
mod paced_catch_up;
mod protocol_layout;
mod python_agent;
mod python_sdk;
mod run_faults;
mod run_states;
mod runtime_equivalence;
mod runtime_processes;
mod study_ipc;
mod study_session;
mod top_live;
mod transport_identity;
mod tree_self_contained;
mod user_namespaces;
