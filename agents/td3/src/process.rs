//! `copilot-td3`: the process in the TD3 role. Answers every observation with an action and
//! its proto-action.
//!
//! The `copilot-td3` binary and `copilot role td3` (what the default launch files start, so one
//! build of `copilot` runs every process) both call [`main`].

use crate::{DqnPolicy, DqnWeights, Td3Policy, Td3Weights};
use anyhow::Context;
use anyhow::Result;
use clap::{Parser, ValueEnum};
use copilot_env::{OraclePolicy, RandomPolicy};
use copilot_ipc::{self as ipc, RoleArgs};
use copilot_protocol::agent::MachineAgent;
use copilot_protocol::frames::{ObservationFrame, Role, Td3Frame};
use copilot_protocol::seed;
use copilot_protocol::services;

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Policy {
    /// Shortest path to the visible target.
    Oracle,
    /// Uniformly random moves (seeded).
    Random,
    /// A trained TD3 actor from a weights artifact (`--weights FILE`).
    Weights,
    /// The Double-DQN control from a weights artifact (`--weights FILE`).
    Dqn,
}

#[derive(Parser)]
#[command(
    name = "copilot-td3",
    version,
    about = "The TD3-role agent process of a copilot run"
)]
pub struct Args {
    #[command(flatten)]
    role: RoleArgs,
    #[arg(long, value_enum, default_value_t = Policy::Oracle)]
    policy: Policy,
    /// The weights artifact for --policy weights|dqn.
    #[arg(long)]
    weights: Option<std::path::PathBuf>,
    /// Testing: answer every Nth step (steps N-1, 2N-1, ...) with a frame whose magic is wrong
    /// instead of the answer, to measure what a malformed answer costs the loop (0: never).
    #[arg(long, value_name = "N", default_value_t = 0)]
    bad_magic_every: u64,
    /// Testing: answer the state of this step (once, in this process) with the previous step's
    /// number, as an agent that lost track of the step would: the loop takes it as a late
    /// answer and must still end the step.
    #[arg(long, value_name = "STEP")]
    stale_answer_at: Option<u64>,
}

/// Runs the process with arguments already parsed (`copilot role td3` and the `copilot-td3`
/// binary both end here).
pub fn run(a: Args) -> Result<()> {
    ipc::init_role_process();
    let run_id = a.role.run.run_id();
    // The random policy draws each step's move from that step's stream: the answer depends on
    // the seed, the step and the input alone, whatever the process has seen before.
    let random_seed = matches!(a.policy, Policy::Random).then(|| seed::derive(a.role.seed, "td3"));
    let mut agent: Box<dyn MachineAgent> = match a.policy {
        Policy::Oracle => Box::new(OraclePolicy),
        // Named here only; each step's move comes from `RandomPolicy::at_step` below.
        Policy::Random => Box::new(RandomPolicy::new(seed::derive(a.role.seed, "td3"))),
        Policy::Weights | Policy::Dqn => {
            let path = a
                .weights
                .as_ref()
                .context("--policy weights|dqn needs --weights FILE (from `copilot train`)")?;
            let what = || format!("loading the weights artifact {}", path.display());
            if matches!(a.policy, Policy::Weights) {
                Box::new(Td3Policy::new(Td3Weights::load(path).with_context(what)?))
            } else {
                Box::new(DqnPolicy::new(DqnWeights::load(path).with_context(what)?))
            }
        }
    };
    tracing::info!(policy = agent.name(), "TD3 role");
    let mut stale_sent = false;
    ipc::serve::serve::<ObservationFrame, Td3Frame>(
        &a.role.run,
        Role::Td3,
        &services::OBSERVATION,
        &services::TD3,
        a.role.wait,
        |f| {
            let o = f.observation(run_id)?;
            let out = match random_seed {
                Some(s) => RandomPolicy::at_step(s, f.header.step).act(&o),
                None => agent.act(&o),
            };
            let mut frame = Td3Frame::new(run_id, f.header.step, &out);
            if a.bad_magic_every > 0 && f.header.step % a.bad_magic_every == a.bad_magic_every - 1 {
                frame.header.magic = !frame.header.magic;
            }
            if a.stale_answer_at == Some(f.header.step) && !stale_sent {
                stale_sent = true;
                frame.header.step = f.header.step.saturating_sub(1);
            }
            Ok(frame)
        },
    )?;
    Ok(())
}

/// The process's entry point: parses the command line of `copilot-td3`.
pub fn main() -> Result<()> {
    run(Args::parse())
}
