//! `copilot train`: train the machine agent (TD3, or the Double-DQN control) and the blocker for
//! one environment variant, write their weight artifacts and the training curve, and evaluate
//! the agent against the oracle. The training is `copilot_study::train_agent`'s; here are the
//! options, the config file and the printing.

use super::output::table;
use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use copilot_blocker::BlockerConfig;
use copilot_env::EnvVariant;
use copilot_runfile::json::write_json;
use copilot_study::train_agent::{self, BlockerOutcome, Origin, TrainOutcome, TrainRequest};
use copilot_study::Training;
use copilot_td3::sweep::SweepAgent;
use copilot_td3::{Comparison, DqnConfig, Td3Config};
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum AgentKind {
    /// TD3 (the paper's agent).
    Td3,
    /// The Double-DQN control implementation of the TD3 role.
    Dqn,
}

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Environment variant: visible or invisible (with --sweep: only this grid; default both).
    #[arg(long, required_unless_present = "sweep")]
    pub env: Option<EnvVariant>,
    /// TOML file with optional [td3], [dqn] and [blocker] tables (see config/td3.toml);
    /// anything not given keeps its default.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Which agent to train for the TD3 role.
    #[arg(long, value_enum, default_value_t = AgentKind::Td3)]
    pub agent: AgentKind,
    /// Master seed: the agent is trained from the seed `copilot run` and `copilot reproduce`
    /// derive from the same master seed (printed), so all three share one cached artifact.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    // --cache: weights already there for the same master seed, grid and config are loaded
    // instead of trained again.
    #[command(flatten)]
    pub cache: super::cache_arg::CacheArg,
    /// Train again even when the cache has the weights, and replace them there.
    #[arg(long)]
    pub retrain: bool,
    /// Directory for the weights, the curve (CSV, PNG, SVG) and the summary.
    #[arg(long)]
    pub out: PathBuf,
    /// Evaluation worlds (seeds) against the oracle.
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u32).range(1..=10_000))]
    pub eval_runs: u32,
    /// Steps per evaluation world.
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..=10_000_000))]
    pub eval_steps: u64,
    /// Skip the blocker.
    #[arg(long)]
    pub no_blocker: bool,
    /// Also write every figure as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Instead of one agent: train master seeds 1..=N on each grid, first attempt only, evaluate
    /// each against the oracle and write the table (sweep-<agent>.csv), the learning curves
    /// (sweep-<agent>-curves.csv, .png, .svg) and, with --json, both as JSON.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=1000))]
    pub sweep: Option<u64>,
    /// Seeds trained at once by --sweep (each on its own thread; 1 keeps the seconds per core).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=64))]
    pub jobs: u64,
    /// No progress bars (they are shown only on a terminal anyway).
    #[arg(long)]
    pub quiet: bool,
}

/// The three tables of a config file.
pub struct Configs {
    pub td3: Td3Config,
    pub dqn: DqnConfig,
    pub blocker: BlockerConfig,
}

fn section<T: serde::de::DeserializeOwned + Default>(
    table: &toml::Table,
    name: &str,
    path: &Path,
) -> Result<T> {
    match table.get(name) {
        None => Ok(T::default()),
        Some(v) => v.clone().try_into().map_err(|e: toml::de::Error| {
            anyhow::anyhow!(
                "{}: table [{name}]: {}; see config/td3.toml for every key and its meaning",
                path.display(),
                e.message()
            )
        }),
    }
}

/// Read a config file: unknown tables and keys are errors that name the file and the key.
pub fn load_configs(path: Option<&Path>) -> Result<Configs> {
    let Some(path) = path else {
        return Ok(Configs {
            td3: Td3Config::default(),
            dqn: DqnConfig::default(),
            blocker: BlockerConfig::default(),
        });
    };
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading the config file {}", path.display()))?;
    let table: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| anyhow::anyhow!("{}: not valid TOML: {e}", path.display()))?;
    for key in table.keys() {
        if !["td3", "dqn", "blocker"].contains(&key.as_str()) {
            bail!(
                "{}: unknown table [{key}]; a training config has [td3], [dqn] and [blocker]",
                path.display()
            );
        }
    }
    let c = Configs {
        td3: section(&table, "td3", path)?,
        dqn: section(&table, "dqn", path)?,
        blocker: section(&table, "blocker", path)?,
    };
    c.td3
        .validate()
        .with_context(|| format!("in {}", path.display()))?;
    c.dqn
        .validate()
        .with_context(|| format!("in {}", path.display()))?;
    c.blocker
        .validate()
        .with_context(|| format!("in {}", path.display()))?;
    Ok(c)
}

pub fn run(a: TrainArgs) -> Result<()> {
    let cfgs = load_configs(a.config.as_deref())?;
    if let Some(n) = a.sweep {
        return sweep(&a, cfgs, n);
    }
    let Some(variant) = a.env else {
        bail!("--env is required unless --sweep is given");
    };
    let req = TrainRequest {
        variant,
        agent: match a.agent {
            AgentKind::Td3 => train_agent::AgentKind::Td3,
            AgentKind::Dqn => train_agent::AgentKind::Dqn,
        },
        training: Training {
            td3: cfgs.td3,
            dqn: cfgs.dqn,
            blocker: cfgs.blocker,
        },
        seed: a.seed,
        cache: a.cache.path(),
        retrain: a.retrain,
        out: a.out.clone(),
        eval_runs: a.eval_runs,
        eval_steps: a.eval_steps,
        blocker: !a.no_blocker,
        progress: !a.quiet,
    };
    let got = train_agent::train_agent(&req)?;
    print_outcome(&a, variant, &got);
    if let Some(p) = &a.json {
        write_json(p, &outcome_json(&a, variant, &got))?;
    }
    Ok(())
}

/// `--sweep N`: master seeds 1..=N on each grid, the table and the files written.
fn sweep(a: &TrainArgs, cfgs: Configs, n: u64) -> Result<()> {
    let agent = match a.agent {
        AgentKind::Td3 => SweepAgent::Td3(cfgs.td3),
        AgentKind::Dqn => SweepAgent::Dqn(cfgs.dqn),
    };
    let grids = match a.env {
        Some(v) => vec![v],
        None => vec![EnvVariant::Visible, EnvVariant::Invisible],
    };
    let jobs = usize::try_from(a.jobs).unwrap_or(1);
    let got = super::sweep::run_sweep(
        &agent,
        &grids,
        n,
        (a.eval_runs, a.eval_steps),
        jobs,
        &a.out,
        a.json.as_deref(),
        a.quiet,
    )?;
    out!(
        "{}",
        super::sweep::summary_table(agent.name(), &got.summaries)
    );
    for f in &got.files {
        outln!("wrote {}", f.display());
    }
    Ok(())
}

fn comparison_rows(c: &Comparison) -> Vec<(&'static str, String)> {
    vec![
        ("targets", c.agent.visible.to_string()),
        ("oracle targets", c.oracle.visible.to_string()),
        ("ratio", format!("{:.3}", c.ratio)),
        ("fails", c.agent.fails.to_string()),
        ("closer moves", c.agent.closer.to_string()),
        ("oracle closer", c.oracle.closer.to_string()),
        (
            "meets bar",
            (if c.meets_bar { "yes" } else { "no" }).to_string(),
        ),
    ]
}

/// What the cache gave: made now, or loaded (trained by an earlier command).
fn origin(o: &Origin) -> String {
    if o.trained_now {
        format!(
            "trained now, saved to the cache as {}",
            o.cache_path.display()
        )
    } else {
        format!(
            "loaded from the cache {} (trained earlier)",
            o.cache_path.display()
        )
    }
}

/// The evaluation table, where the artifacts came from, the blocker's table, the files.
fn print_outcome(a: &TrainArgs, variant: EnvVariant, got: &TrainOutcome) {
    let summary = &got.summary;
    let agent_label = summary.agent.to_uppercase();
    let title = format!(
        "{agent_label} on the {} grid, master seed {} (training seed {}): greedy, {} worlds x {} steps against the oracle (trained {:.1} s, {} updates, {} attempt(s))",
        variant.name(),
        a.seed,
        got.training_seed,
        a.eval_runs,
        a.eval_steps,
        summary.train_seconds,
        summary.updates,
        summary.attempts
    );
    out!("{}", table(&title, &comparison_rows(&got.comparison)));
    outln!("{agent_label}: {}", origin(&got.origin));
    if let Some(b) = &got.blocker {
        outln!("blocker: {}", origin(&b.origin));
        print_blocker(b);
    }
    outln!("wrote {}", got.weights.display());
    if let Some(b) = &got.blocker {
        outln!("wrote {}", b.weights.display());
    }
    outln!("wrote {}", got.curve_csv.display());
    for f in &got.figures {
        outln!("wrote {}", f.display());
    }
}

fn print_blocker(b: &BlockerOutcome) {
    let v = &b.verification;
    let rows = vec![
        ("cases", v.cases.to_string()),
        ("risky moves", (v.true_blocks + v.missed).to_string()),
        ("recall", format!("{:.4}", v.recall)),
        ("false-block rate", format!("{:.4}", v.false_block_rate)),
        ("threshold", format!("{:.2}", v.threshold)),
        ("min risk (risky)", format!("{:.3}", v.min_risky)),
        ("max risk (safe)", format!("{:.3}", v.max_safe)),
        ("train seconds", format!("{:.1}", b.summary.train_seconds)),
    ];
    out!(
        "{}",
        table(
            "blocker: every player cell x every move x sampled targets",
            &rows
        )
    );
}

/// `--json`: every figure of the training, the evaluation and the blocker.
fn outcome_json(a: &TrainArgs, variant: EnvVariant, got: &TrainOutcome) -> serde_json::Value {
    let cmp = &got.comparison;
    serde_json::json!({
        "agent": got.summary.agent,
        "env": variant.name(),
        "seed": a.seed,
        "training_seed": got.training_seed,
        "weights": got.weights,
        "cached": !got.origin.trained_now,
        "evaluation": {
            "runs": a.eval_runs, "steps": a.eval_steps,
            "targets": cmp.agent.visible, "oracle_targets": cmp.oracle.visible,
            "ratio": cmp.ratio, "fails": cmp.agent.fails, "closer": cmp.agent.closer,
            "invisible_targets": cmp.agent.invisible, "meets_bar": cmp.meets_bar,
        },
        "training": got.summary,
        "blocker": got.blocker.as_ref().map(|b| serde_json::json!({
            "weights": b.weights, "verification": b.verification, "summary": b.summary,
        })),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_errors_name_the_file_and_the_key() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bad.toml");
        std::fs::write(&p, "[td3]\ndiscout = 0.9\n").unwrap();
        let e = format!("{:#}", load_configs(Some(&p)).err().unwrap());
        assert!(e.contains("bad.toml") && e.contains("discout"), "{e}");
        std::fs::write(&p, "[tdd3]\n").unwrap();
        let e = format!("{:#}", load_configs(Some(&p)).err().unwrap());
        assert!(e.contains("tdd3"), "{e}");
        std::fs::write(&p, "[td3]\ndiscount = 2.0\n").unwrap();
        let e = format!("{:#}", load_configs(Some(&p)).err().unwrap());
        assert!(e.contains("td3.discount"), "{e}");
        std::fs::write(&p, "[blocker]\nthreshold = 0.4\n").unwrap();
        assert_eq!(load_configs(Some(&p)).unwrap().blocker.threshold, 0.4);
    }

    #[test]
    fn the_shipped_config_is_the_default() {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/td3.toml");
        let c = load_configs(Some(&p)).unwrap();
        assert_eq!(c.td3, Td3Config::default());
        assert_eq!(c.dqn, DqnConfig::default());
        assert_eq!(c.blocker, BlockerConfig::default());
    }
}
