//! The supervised step loop over iceoryx2, the only multi-process loop of `copilot run`,
//! `copilot chaos` and `copilot swap` ([`supervised`]), and what it stands on: the clock-free
//! supervisor state machine ([`supervisor`]), pidfd liveness on the WaitSet ([`liveness`]), the
//! control channel ([`control`]), launch files ([`launcher`]), how a role's process is started
//! ([`role_command`]), fault schedules and their configuration ([`chaos`], [`fault_config`]),
//! the environment's move log for resuming a restarted environment ([`move_log`]), step pacing ([`pacing`]) and real-time
//! placement ([`rt_priority`]); `copilot run`'s assembly of one run from its options
//! ([`session`]).
//!
//! It depends on the pure core and the run file, never on the study, plots or a model crate
//! (`tests/tests/crate_arrows.rs` checks it).

pub mod chaos;
pub mod control;
pub mod dead_runs;
pub mod fault_config;
pub mod launcher;
pub mod liveness;
pub(crate) mod move_log;
pub mod pacing;
pub mod provenance;
pub mod role_command;
pub mod rt_priority;
pub mod run_state;
pub mod session;
pub mod study_session;
pub mod supervised;
pub mod supervisor;
