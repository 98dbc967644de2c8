//! `copilot swap ROLE --run RUN -- CMD ARGS...`: replace a role's process in a running
//! supervised run (started with `copilot chaos --control`) without restarting the others.
//! The orchestrator kills the old process, starts the new command on the same services and
//! answers on the control channel (docs/DESIGN.md, "Failure handling").

use anyhow::{bail, Result};
use clap::Args;
use copilot_protocol::frames::Role;
use copilot_protocol::services::RunName;
use copilot_runtime::control;

#[derive(Args, Debug)]
pub struct SwapArgs {
    /// The role to replace: env, human, td3 or blocker.
    pub role: Role,
    /// The run whose orchestrator serves the control channel.
    #[arg(long)]
    pub run: RunName,
    /// How long to wait for the orchestrator's answer (ms).
    #[arg(long, default_value_t = 5000)]
    pub timeout_ms: u64,
    /// The new implementation: program and arguments. The orchestrator substitutes the
    /// placeholders of its run plan, as in a launch file: `{run}`, `{seed}`, `{bin_dir}`,
    /// `{env}`, `{subject}`, `{steps}`, `{rate}`, `{cache_dir}` and the run's artifacts
    /// (`{td3_weights}`, ...).
    #[arg(last = true, required = true)]
    pub command: Vec<String>,
}

pub fn run(a: SwapArgs) -> Result<()> {
    if a.role == Role::Orchestrator {
        bail!("the orchestrator cannot swap itself: give env, human, td3 or blocker");
    }
    copilot_ipc::init();
    let msg = control::request_swap(
        &a.run,
        a.role,
        &a.command,
        std::time::Duration::from_millis(a.timeout_ms),
    )?;
    outln!("{msg}");
    Ok(())
}
