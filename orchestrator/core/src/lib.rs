//! The pure copilot, with no IPC: the decision tree that merges the human's decoded command, the
//! TD3 action and the blocker's veto ([`decision_tree`]), the eight control schemes ([`scheme`]),
//! the metrics of the paper ([`metrics`]), the in-process evaluator ([`evaluator`]) that every
//! multi-process run must agree with step by step, and the step kernel ([`kernel`]: answers ->
//! decision -> action frame and step record) that the runtime and the UDS baseline both run,
//! and the independent checks of a recorded run ([`check`]: the grid re-simulated from its
//! executed moves, two runs compared step by step).
//!
//! Every loop (the evaluator, the supervised runtime, the UDS baseline, `copilot replay`) decides
//! with the same [`decide`]; this crate knows neither iceoryx2 nor sockets.

pub mod check;
pub mod decision_tree;
pub mod evaluator;
pub mod kernel;
pub mod metrics;
pub mod scheme;

pub use decision_tree::{decide, Authority, Decision, Layer, StepInputs, TreeConfig};
pub use evaluator::{EvalConfig, Evaluation, Evaluator, StepRecord};
pub use kernel::{Answering, Decided, Kernel};
pub use metrics::Metrics;
pub use scheme::Scheme;
