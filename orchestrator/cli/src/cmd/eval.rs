//! `copilot eval`: one scheme in-process with simulated agents.

use super::output::{fmt_num, probability, table};
use anyhow::Result;
use clap::{Args, ValueEnum};
use copilot_core::decision_tree::{TreeConfig, VetoReplacement};
use copilot_core::{EvalConfig, Evaluator, Scheme};
use copilot_env::{EnvConfig, EnvVariant, OraclePolicy, RandomPolicy, WallBlocker};
use copilot_human::ScriptedHuman;
use copilot_protocol::agent::{BlockerAgent, BlockerOutput, MachineAgent};
use copilot_protocol::geometry::Observation;
use copilot_protocol::seed;
use copilot_runfile::json::write_json;
use std::path::PathBuf;

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum MachineKind {
    /// The shortest-path oracle (sees only the visible target).
    Oracle,
    /// Uniformly random moves.
    Random,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum BlockerKind {
    /// The exact wall rule.
    Wall,
    /// Flags nothing.
    None,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum VetoArg {
    Td3,
    Td3ThenSafest,
}

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Control scheme: td3, eeg-nb, eeg-fb, co-nb, co-ppb, co-fb, co-fb-sp, eeg-nb-sc.
    #[arg(long, default_value = "co-fb")]
    pub scheme: Scheme,
    /// Environment variant: visible or invisible.
    #[arg(long, default_value = "invisible")]
    pub env: EnvVariant,
    /// Number of steps of the fixed-length session.
    #[arg(long, default_value_t = 1000, value_parser = super::output::step_count, allow_negative_numbers = true)]
    pub steps: u64,
    /// Master seed; every random stream is derived from it.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Accuracy of the simulated FC decoder.
    #[arg(long, default_value_t = 0.7, value_parser = probability)]
    pub acc_fc: f64,
    /// Accuracy of the simulated band-power decoder.
    #[arg(long, default_value_t = 0.6, value_parser = probability)]
    pub acc_bp: f64,
    /// The policy in the TD3 role.
    #[arg(long, value_enum, default_value_t = MachineKind::Oracle)]
    pub td3: MachineKind,
    /// The blocker.
    #[arg(long, value_enum, default_value_t = BlockerKind::Wall)]
    pub blocker: BlockerKind,
    /// What replaces a vetoed action.
    #[arg(long, value_enum, default_value_t = VetoArg::Td3)]
    pub veto: VetoArg,
    /// Also write the metrics as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

struct NoBlocker;
impl BlockerAgent for NoBlocker {
    fn assess(&mut self, _obs: &Observation) -> BlockerOutput {
        BlockerOutput::none()
    }
    fn name(&self) -> &str {
        "none"
    }
}

pub fn run(a: EvalArgs) -> Result<()> {
    let mut human = ScriptedHuman::new(a.acc_fc, a.acc_bp, seed::derive(a.seed, "human"));
    let mut td3: Box<dyn MachineAgent> = match a.td3 {
        MachineKind::Oracle => Box::new(OraclePolicy),
        MachineKind::Random => Box::new(RandomPolicy::new(seed::derive(a.seed, "td3"))),
    };
    let mut blocker: Box<dyn BlockerAgent> = match a.blocker {
        BlockerKind::Wall => Box::new(WallBlocker),
        BlockerKind::None => Box::new(NoBlocker),
    };
    let tree = TreeConfig {
        veto_replacement: match a.veto {
            VetoArg::Td3 => VetoReplacement::Td3,
            VetoArg::Td3ThenSafest => VetoReplacement::Td3ThenSafest,
        },
        ..TreeConfig::default()
    };
    let cfg = EvalConfig {
        scheme: a.scheme,
        env: EnvConfig::new(a.env),
        steps: a.steps,
        env_seed: seed::derive(a.seed, "env"),
        tree,
    };
    let result = Evaluator::new(cfg, &mut human, td3.as_mut(), blocker.as_mut()).run()?;
    let m = result.metrics;
    let figures = m.figures();
    let rows: Vec<(&str, String)> = figures.iter().map(|(k, v)| (*k, fmt_num(*v))).collect();
    let title = format!(
        "{} on the {} grid, {} steps, seed {} (human: scripted FC {:.2} / BP {:.2}; TD3 role: {}; blocker: {})",
        a.scheme.label(),
        a.env.name(),
        a.steps,
        a.seed,
        a.acc_fc,
        a.acc_bp,
        td3.name(),
        blocker.name()
    );
    out!("{}", table(&title, &rows));
    if let Some(p) = &a.json {
        let obj = super::output::metrics_json(&figures);
        let doc = serde_json::json!({
            "scheme": a.scheme.name(), "env": a.env.name(), "steps": a.steps, "seed": a.seed,
            "td3_role": td3.name(), "blocker": blocker.name(), "metrics": obj,
        });
        write_json(p, &doc)?;
    }
    Ok(())
}
