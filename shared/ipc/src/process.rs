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

/// [`super::init`] plus a log subscriber on stderr (`RUST_LOG`, default `warn`).
pub fn init_role_process() {
    super::init();
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    // A second call (tests that start several roles in one process) keeps the first subscriber.
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}
