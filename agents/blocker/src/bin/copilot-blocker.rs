//! `copilot-blocker`: the blocker process. Answers every observation with the risk of each of
//! the four moves and its vetoes.

use anyhow::Context;
use anyhow::Result;
use clap::{Parser, ValueEnum};
use copilot_blocker::{BlockerNet, BlockerWeights};
use copilot_env::WallBlocker;
use copilot_shared::agent::BlockerAgent;
use copilot_shared::frames::{BlockerFrame, ObservationFrame, Role};
use copilot_shared::ipc::{self, WaitStrategy};
use copilot_shared::services::{self, RunName};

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
struct Args {
    /// Run name: services live under copilot/<run>/.
    #[arg(long)]
    run: RunName,
    /// Master seed (unused by the wall model; accepted so every role takes the same arguments).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[arg(long, value_enum, default_value_t = Model::Wall)]
    model: Model,
    /// The weights artifact for --model weights.
    #[arg(long)]
    weights: Option<std::path::PathBuf>,
    /// How to wait for observations: event, spin or hybrid.
    #[arg(long, default_value = "event")]
    wait: WaitStrategy,
}

fn main() -> Result<()> {
    ipc::init();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    let a = Args::parse();
    let run_id = a.run.run_id();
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
    tracing::info!(model = agent.name(), seed = a.seed, "blocker");
    ipc::serve::serve::<ObservationFrame, BlockerFrame>(
        &a.run,
        Role::Blocker,
        &services::OBSERVATION,
        &services::BLOCKER,
        a.wait,
        |f| {
            let o = f.observation(run_id).map_err(|e| e.to_string())?;
            Ok(BlockerFrame::new(run_id, f.header.step, &agent.assess(&o)))
        },
    )?;
    Ok(())
}
