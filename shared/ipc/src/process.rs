//! What every role process does before it serves: process-wide IPC setup, logging, and the
//! arguments all roles share, so that a launch file can give every role the same `--run`,
//! `--seed` and `--wait`.

use super::wait::WaitStrategy;
use copilot_protocol::services::RunName;

/// The arguments every role binary takes (flattened into its own clap parser).
#[derive(Debug, Clone, clap::Args)]
pub struct RoleArgs {
    /// Run name: services live under copilot/<run>/.
    #[arg(long)]
    pub run: RunName,
    /// Master seed; each role derives its own stream from it ("env", "human", "td3").
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// How to wait for input frames: event, spin or hybrid.
    #[arg(long, default_value = "event")]
    pub wait: WaitStrategy,
}

/// [`super::init`] plus [`init_logging`].
pub fn init_role_process() {
    super::init();
    init_logging();
}

/// The log subscriber of every binary: stderr, `RUST_LOG` (default `warn`), colour codes only
/// for a person at a terminal, never into a log file or a pipe.
pub fn init_logging() {
    use std::io::IsTerminal as _;
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    // A second call (tests that start several roles in one process) keeps the first subscriber.
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .try_init();
}
