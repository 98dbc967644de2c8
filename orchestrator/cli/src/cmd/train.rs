//! `copilot train`: train the machine agent (TD3, or the Double-DQN control) and the blocker for
//! one environment variant, write their weight artifacts and the training curve, and evaluate
//! the agent against the oracle.

use super::output::{table, write_json};
use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use copilot_blocker::{train_blocker_with, BlockerConfig, BlockerNet};
use copilot_env::EnvVariant;
use copilot_runtime::launcher;
use copilot_study::defaults::{self, training_bar, TrainingProgress};
use copilot_study::plots::{self, Line, LineGrid, LinePanel};
use copilot_td3::sweep::SweepAgent;
use copilot_td3::{
    compare_with_oracle, train_dqn_with, train_td3_with, Comparison, DqnConfig, DqnPolicy,
    Td3Config, Td3Policy, TrainSummary,
};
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
    /// Artifact cache shared with `copilot run` and `copilot reproduce` (default:
    /// $XDG_CACHE_HOME/copilot, else ~/.cache/copilot). Weights already there for the same
    /// master seed, grid and config are loaded instead of trained again.
    #[arg(long)]
    pub cache: Option<PathBuf>,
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

/// The curve as CSV: one row per validation.
pub fn curve_csv(s: &TrainSummary) -> String {
    let mut out = String::from(
        "agent,variant,seed,updates,env_steps,train_seconds,targets_per_1000,oracle_per_1000,fails,closer_per_1000\n",
    );
    for p in &s.curve {
        out.push_str(&format!(
            "{},{},{},{},{},{:.3},{:.2},{:.2},{},{:.1}\n",
            s.agent,
            s.variant.name(),
            s.seed,
            p.updates,
            p.env_steps,
            p.train_seconds,
            p.visible_per_1000,
            p.oracle_per_1000,
            p.fails,
            p.closer_per_1000
        ));
    }
    out
}

/// A PNG/SVG of the curve: targets per 1000 greedy steps against gradient updates.
pub fn curve_figure(s: &TrainSummary, base: &Path) -> Result<Vec<PathBuf>> {
    let agent = s.agent.to_uppercase();
    let pts: Vec<(f64, f64)> = s
        .curve
        .iter()
        .map(|p| (p.updates as f64, p.visible_per_1000))
        .collect();
    let oracle: Vec<(f64, f64)> = s
        .curve
        .iter()
        .map(|p| (p.updates as f64, p.oracle_per_1000))
        .collect();
    let bar: Vec<(f64, f64)> = oracle.iter().map(|&(x, y)| (x, 0.9 * y)).collect();
    let fails: Vec<(f64, f64, usize)> = s
        .curve
        .iter()
        .filter(|p| p.fails > 0)
        .map(|p| (p.updates as f64, p.visible_per_1000, 3))
        .collect();
    let fig = LineGrid {
        name: format!("{}-curve", s.agent),
        title: format!(
            "{agent} training curve, {} grid, seed {}",
            s.variant.name(),
            s.seed
        ),
        cols: 1,
        panels: vec![LinePanel {
            title: "greedy validation (markers: runs with a fail)".into(),
            x_label: "gradient updates".into(),
            y_label: "visible targets per 1000 steps".into(),
            lines: vec![
                Line {
                    name: agent.clone(),
                    points: pts,
                    dashed: false,
                    legend: true,
                },
                Line {
                    name: "oracle".into(),
                    points: oracle,
                    dashed: true,
                    legend: true,
                },
                Line {
                    name: "90% of oracle".into(),
                    points: bar,
                    dashed: true,
                    legend: true,
                },
            ],
            markers: fails,
            x_range: None,
            y_range: Some((0.0, 110.0)),
        }],
    };
    Ok(plots::save(&fig, base)?)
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
fn origin(trained_now: bool, path: &Path) -> String {
    if trained_now {
        format!("trained now, saved to the cache as {}", path.display())
    } else {
        format!("loaded from the cache {} (trained earlier)", path.display())
    }
}

/// Load `cached` from the cache or make it; with `retrain`, make it whatever the cache holds and
/// replace the cached file only once the new one is complete (the save is atomic).
fn fresh_or_cached<W, S, P>(
    retrain: bool,
    path: PathBuf,
    progress: &mut P,
    train: impl FnOnce(&mut P) -> Result<(W, S)>,
    save: impl FnOnce(&W, &Path) -> Result<()>,
    cached: impl FnOnce(&mut P) -> Result<defaults::Cached<W, S>>,
) -> Result<defaults::Cached<W, S>> {
    if !retrain {
        return cached(progress);
    }
    let (weights, s) = train(progress)?;
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating the cache directory {}", dir.display()))?;
    }
    save(&weights, &path)?;
    Ok(defaults::Cached {
        weights,
        path,
        trained: Some(s),
    })
}

pub fn run(a: TrainArgs) -> Result<()> {
    let cfgs = load_configs(a.config.as_deref())?;
    if let Some(n) = a.sweep {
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
        print!(
            "{}",
            super::sweep::summary_table(agent.name(), &got.summaries)
        );
        for f in &got.files {
            println!("wrote {}", f.display());
        }
        return Ok(());
    }
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("creating the output directory {}", a.out.display()))?;
    let Some(variant) = a.env else {
        bail!("--env is required unless --sweep is given");
    };
    let cache = a.cache.clone().unwrap_or_else(launcher::cache_dir);
    let seed = defaults::td3_seed(a.seed, variant);

    let (summary, cmp, weights_path, from) = match a.agent {
        AgentKind::Td3 => {
            let mut shown =
                TrainingProgress::new(!a.quiet, cfgs.td3.total_steps, cfgs.td3.max_attempts, "td3");
            let got = fresh_or_cached(
                a.retrain,
                defaults::td3_cache_path(&cache, variant, a.seed, &cfgs.td3),
                &mut shown,
                |sh| {
                    Ok(train_td3_with(&cfgs.td3, variant, seed, &mut |p| {
                        sh.update(p)
                    })?)
                },
                |w, p| Ok(w.save(p)?),
                |sh| {
                    Ok(defaults::cached_td3(
                        &cache,
                        variant,
                        a.seed,
                        &cfgs.td3,
                        &mut |p| sh.update(p),
                    )?)
                },
            )?;
            let from = origin(got.trained.is_some(), &got.path);
            let s = got.weights.summary.clone();
            shown
                .bar
                .finish_with_message(format!("done in {:.1} s", s.train_seconds));
            let path = a.out.join("td3.td3w");
            got.weights.save(&path)?;
            let mut pol = Td3Policy::new(got.weights);
            (
                s,
                compare_with_oracle(&mut pol, variant, a.eval_runs, a.eval_steps),
                path,
                from,
            )
        }
        AgentKind::Dqn => {
            let mut shown = TrainingProgress::new(!a.quiet, cfgs.dqn.total_steps, 1, "dqn");
            let got = fresh_or_cached(
                a.retrain,
                defaults::dqn_cache_path(&cache, variant, a.seed, &cfgs.dqn),
                &mut shown,
                |sh| {
                    Ok(train_dqn_with(&cfgs.dqn, variant, seed, &mut |p| {
                        sh.update(p)
                    })?)
                },
                |w, p| Ok(w.save(p)?),
                |sh| {
                    Ok(defaults::cached_dqn(
                        &cache,
                        variant,
                        a.seed,
                        &cfgs.dqn,
                        &mut |p| sh.update(p),
                    )?)
                },
            )?;
            let from = origin(got.trained.is_some(), &got.path);
            let s = got.weights.summary.clone();
            shown
                .bar
                .finish_with_message(format!("done in {:.1} s", s.train_seconds));
            let path = a.out.join("dqn.dqnw");
            got.weights.save(&path)?;
            let mut pol = DqnPolicy::new(got.weights);
            (
                s,
                compare_with_oracle(&mut pol, variant, a.eval_runs, a.eval_steps),
                path,
                from,
            )
        }
    };
    let csv_path = a.out.join(format!("{}-curve.csv", summary.agent));
    copilot_protocol::artifact::write_atomic(&csv_path, curve_csv(&summary).as_bytes())?;
    let figures = if summary.curve.is_empty() {
        Vec::new()
    } else {
        curve_figure(&summary, &a.out.join(format!("{}-curve", summary.agent)))?
    };

    let blocker = if a.no_blocker {
        None
    } else {
        let pb = training_bar(!a.quiet, cfgs.blocker.updates, "blocker");
        let b_seed = defaults::blocker_seed(a.seed, variant);
        let mut shown = |p: &copilot_blocker::BlockerProgress| {
            pb.set_position(p.updates);
            pb.set_message(format!("updates, loss {:.2e}", p.loss));
        };
        let got = fresh_or_cached(
            a.retrain,
            defaults::blocker_cache_path(&cache, variant, a.seed, &cfgs.blocker),
            &mut shown,
            |sh| Ok(train_blocker_with(&cfgs.blocker, variant, b_seed, sh)?),
            |w, p| Ok(w.save(p)?),
            |sh| {
                Ok(defaults::cached_blocker(
                    &cache,
                    variant,
                    a.seed,
                    &cfgs.blocker,
                    sh,
                )?)
            },
        )?;
        let from = origin(got.trained.is_some(), &got.path);
        let s = got.weights.summary.clone();
        pb.finish_with_message(format!("done in {:.1} s", s.train_seconds));
        let path = a.out.join("blocker.blkw");
        got.weights.save(&path)?;
        // Verified again from the saved artifact, which is what the copilot loads.
        let loaded = copilot_blocker::BlockerWeights::load(&path)?;
        let mut net = BlockerNet::new(loaded);
        let v = copilot_blocker::verify(&mut net, 16, cfgs.blocker.verify_targets, b_seed);
        Some((s, v, path, from))
    };

    let agent_label = summary.agent.to_uppercase();
    let title = format!(
        "{agent_label} on the {} grid, master seed {} (training seed {seed}): greedy, {} worlds x {} steps against the oracle (trained {:.1} s, {} updates, {} attempt(s))",
        variant.name(),
        a.seed,
        a.eval_runs,
        a.eval_steps,
        summary.train_seconds,
        summary.updates,
        summary.attempts
    );
    print!("{}", table(&title, &comparison_rows(&cmp)));
    println!("{agent_label}: {from}");
    if let Some((s, v, _, bfrom)) = &blocker {
        println!("blocker: {bfrom}");
        let rows = vec![
            ("cases", v.cases.to_string()),
            ("risky moves", (v.true_blocks + v.missed).to_string()),
            ("recall", format!("{:.4}", v.recall)),
            ("false-block rate", format!("{:.4}", v.false_block_rate)),
            ("threshold", format!("{:.2}", v.threshold)),
            ("min risk (risky)", format!("{:.3}", v.min_risky)),
            ("max risk (safe)", format!("{:.3}", v.max_safe)),
            ("train seconds", format!("{:.1}", s.train_seconds)),
        ];
        print!(
            "{}",
            table(
                "blocker: every player cell x every move x sampled targets",
                &rows
            )
        );
    }
    println!("wrote {}", weights_path.display());
    if let Some((_, _, p, _)) = &blocker {
        println!("wrote {}", p.display());
    }
    println!("wrote {}", csv_path.display());
    for f in &figures {
        println!("wrote {}", f.display());
    }
    if let Some(p) = &a.json {
        let doc = serde_json::json!({
            "agent": summary.agent,
            "env": variant.name(),
            "seed": a.seed,
            "training_seed": seed,
            "weights": weights_path,
            "cached": !from.starts_with("trained now"),
            "evaluation": {
                "runs": a.eval_runs, "steps": a.eval_steps,
                "targets": cmp.agent.visible, "oracle_targets": cmp.oracle.visible,
                "ratio": cmp.ratio, "fails": cmp.agent.fails, "closer": cmp.agent.closer,
                "invisible_targets": cmp.agent.invisible, "meets_bar": cmp.meets_bar,
            },
            "training": summary,
            "blocker": blocker.as_ref().map(|(s, v, path, _)| serde_json::json!({
                "weights": path, "verification": v, "summary": s,
            })),
        });
        write_json(p, &doc)?;
    }
    Ok(())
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
