//! `copilot-blocker`: the blocker process. Answers every observation with the risk of each of
//! the four moves and its vetoes.
//!
//! The `copilot-blocker` binary and `copilot role blocker` (what the default launch files start, so one
//! build of `copilot` runs every process) both call [`main`].

use crate::{BlockerNet, BlockerWeights};
use anyhow::Context;
use anyhow::Result;
use clap::{Parser, ValueEnum};
use copilot_env::WallBlocker;
use copilot_ipc::{self as ipc, RoleArgs};
use copilot_protocol::agent::BlockerAgent;
use copilot_protocol::frames::{BlockerFrame, ObservationFrame, Role};
use copilot_protocol::services;

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Model {
    /// The exact wall rule.
    Wall,
    /// A trained blocker network from a weights artifact (`--weights FILE`).
    Weights,
}

#[derive(Parser)]
#[command(
    name = "copilot-blocker",
    version,
    about = "The blocker agent process of a copilot run"
)]
pub struct Args {
    #[command(flatten)]
    role: RoleArgs,
    #[arg(long, value_enum, default_value_t = Model::Wall)]
    model: Model,
    /// The weights artifact for --model weights.
    #[arg(long)]
    weights: Option<std::path::PathBuf>,
}

/// Runs the process with arguments already parsed (`copilot role blocker` and the `copilot-blocker`
/// binary both end here).
pub fn run(a: Args) -> Result<()> {
    ipc::init_role_process();
    let run_id = a.role.run.run_id();
    let mut agent: Box<dyn BlockerAgent> = match a.model {
        Model::Wall => Box::new(WallBlocker),
        Model::Weights => {
            let path = a
                .weights
                .as_ref()
                .context("--model weights needs --weights FILE (from `copilot train`)")?;
            Box::new(BlockerNet::new(BlockerWeights::load(path).with_context(
                || format!("loading the blocker weights {}", path.display()),
            )?))
        }
    };
    tracing::info!(model = agent.name(), seed = a.role.seed, "blocker");
    ipc::serve::serve::<ObservationFrame, BlockerFrame>(
        &a.role.run,
        Role::Blocker,
        &services::OBSERVATION,
        &services::BLOCKER,
        a.role.wait,
        |f| {
            let o = f.observation(run_id)?;
            Ok(BlockerFrame::new(run_id, f.header.step, &agent.assess(&o)))
        },
    )?;
    Ok(())
}

/// The process's entry point: parses the command line of `copilot-blocker`.
pub fn main() -> Result<()> {
    run(Args::parse())
}
