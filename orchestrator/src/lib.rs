//! The copilot: the decision tree that merges the human's decoded command, the TD3 action and
//! the blocker's veto ([`decision_tree`]), the eight control schemes ([`scheme`]), the metrics of
//! the paper ([`metrics`]) and the in-process evaluator ([`evaluator`]) that the multi-process
//! runtime must agree with step by step.

pub mod chaos;
pub mod conformance;
pub mod control;
pub mod decision_tree;
pub mod defaults;
pub mod evaluator;
pub mod fault_config;
pub mod latency;
pub mod launcher;
pub mod liveness;
pub mod metrics;
pub mod move_log;
pub mod plots;
pub mod recorder;
pub mod rt_priority;
pub mod runtime;
pub mod scheme;
pub mod stats;
pub mod study;
pub mod supervised;
pub mod supervisor;
pub mod uds;

pub use decision_tree::{decide, Authority, Decision, Layer, StepInputs, TreeConfig};
pub use evaluator::{EvalConfig, Evaluator, RunResult, StepRecord};
pub use metrics::Metrics;
pub use scheme::Scheme;
