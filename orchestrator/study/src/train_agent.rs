//! `copilot train` as a library: the machine agent (TD3, or the Double-DQN control) and the
//! blocker of one grid, taken from the artifact cache or trained (and cached), written to an
//! output folder with the training curve, the agent evaluated against the oracle and the
//! blocker verified from its saved file.
//!
//! It goes through the same cache as `copilot run` and `copilot reproduce`
//! ([`crate::defaults`]), so one master seed gives one agent. The progress bars are the cache's
//! own ([`defaults::TrainingProgress`], shown only on a terminal), finished with the training
//! time.

use crate::curve::{curve_csv, curve_figure};
use crate::defaults::{self, training_bar, DefaultsError, TrainingProgress};
use crate::plots::PlotError;
use crate::Training;
use copilot_blocker::{
    train_blocker_with, BlockerError, BlockerNet, BlockerSummary, BlockerWeights, Verification,
};
use copilot_env::EnvVariant;
use copilot_protocol::artifact::{write_atomic, ArtifactError};
use copilot_td3::{
    compare_with_oracle, train_dqn_with, train_td3_with, Comparison, DqnPolicy, Td3Error,
    Td3Policy, TrainSummary,
};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Which agent fills the TD3 role.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AgentKind {
    /// TD3 (the paper's agent).
    Td3,
    /// The Double-DQN control implementation of the TD3 role.
    Dqn,
}

/// One training of the machine side on one grid.
#[derive(Debug, Clone)]
pub struct TrainRequest {
    pub variant: EnvVariant,
    pub agent: AgentKind,
    /// The hyper-parameters (part of every cache key).
    pub training: Training,
    /// The master seed (the training seeds derive from it, as in `copilot run`).
    pub seed: u64,
    /// The artifact cache.
    pub cache: PathBuf,
    /// Train again whatever the cache holds, and replace the cached file.
    pub retrain: bool,
    /// Where the weights, the curve and the figures are written.
    pub out: PathBuf,
    /// Evaluation against the oracle: worlds (seeds) and steps per world.
    pub eval_runs: u32,
    pub eval_steps: u64,
    /// Also the blocker.
    pub blocker: bool,
    /// Progress bars (on a terminal).
    pub progress: bool,
}

#[derive(Debug, Error)]
pub enum TrainError {
    #[error("creating the output directory {}", path.display())]
    OutDir {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("creating the cache directory {}", path.display())]
    CacheDir {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    Td3(#[from] Td3Error),
    #[error(transparent)]
    Blocker(#[from] BlockerError),
    #[error(transparent)]
    Defaults(#[from] DefaultsError),
    #[error(transparent)]
    Plot(#[from] PlotError),
    #[error(transparent)]
    Artifact(#[from] ArtifactError),
}

/// Where an artifact came from: trained now (and saved to the cache), or loaded from the cache.
#[derive(Debug, Clone, PartialEq)]
pub struct Origin {
    pub trained_now: bool,
    /// The cached file.
    pub cache_path: PathBuf,
}

/// The blocker's share of a training.
#[derive(Debug, Clone)]
pub struct BlockerOutcome {
    pub summary: BlockerSummary,
    /// Verified from the saved file, which is what the copilot loads.
    pub verification: Verification,
    pub weights: PathBuf,
    pub origin: Origin,
}

/// What a training gives.
#[derive(Debug, Clone)]
pub struct TrainOutcome {
    /// The seed the agent was trained from (derived from the master seed).
    pub training_seed: u64,
    pub summary: TrainSummary,
    /// The greedy agent against the oracle.
    pub comparison: Comparison,
    /// The agent's weights in the output folder.
    pub weights: PathBuf,
    pub origin: Origin,
    /// The curve as CSV, and its figures (none for an empty curve).
    pub curve_csv: PathBuf,
    pub figures: Vec<PathBuf>,
    pub blocker: Option<BlockerOutcome>,
}

/// Train (or load) the agent and the blocker, write them and the curve, evaluate the agent.
pub fn train_agent(req: &TrainRequest) -> Result<TrainOutcome, TrainError> {
    copilot_protocol::artifact::create_private_dir_all(&req.out).map_err(|source| {
        TrainError::OutDir {
            path: req.out.clone(),
            source,
        }
    })?;
    let agent = match req.agent {
        AgentKind::Td3 => td3(req)?,
        AgentKind::Dqn => dqn(req)?,
    };
    let summary = agent.summary;
    let csv_path = req.out.join(format!("{}-curve.csv", summary.agent));
    write_atomic(&csv_path, curve_csv(&summary).as_bytes())?;
    let figures = if summary.curve.is_empty() {
        Vec::new()
    } else {
        curve_figure(&summary, &req.out.join(format!("{}-curve", summary.agent)))?
    };
    let blocker = if req.blocker {
        Some(blocker(req)?)
    } else {
        None
    };
    Ok(TrainOutcome {
        training_seed: defaults::td3_seed(req.seed, req.variant),
        summary,
        comparison: agent.comparison,
        weights: agent.weights,
        origin: agent.origin,
        curve_csv: csv_path,
        figures,
        blocker,
    })
}

/// The agent's share: its summary, its evaluation, its weights in the output folder.
struct AgentOutcome {
    summary: TrainSummary,
    comparison: Comparison,
    weights: PathBuf,
    origin: Origin,
}

fn td3(req: &TrainRequest) -> Result<AgentOutcome, TrainError> {
    let (cfg, variant) = (&req.training.td3, req.variant);
    let seed = defaults::td3_seed(req.seed, variant);
    let mut shown = TrainingProgress::new(req.progress, cfg.total_steps, cfg.max_attempts, "td3");
    let got = fresh_or_cached(
        req.retrain,
        defaults::td3_cache_path(&req.cache, variant, req.seed, cfg),
        &mut shown,
        |sh| Ok(train_td3_with(cfg, variant, seed, &mut |p| sh.update(p))?),
        |w, p| Ok(w.save(p)?),
        |sh| {
            let progress = &mut |p: &copilot_td3::Progress| sh.update(p);
            Ok(defaults::cached_td3(
                &req.cache, variant, req.seed, cfg, progress,
            )?)
        },
    )?;
    let origin = origin(&got);
    let summary = got.weights.summary.clone();
    shown
        .bar
        .finish_with_message(format!("done in {:.1} s", summary.train_seconds));
    let weights = req.out.join("td3.td3w");
    got.weights.save(&weights)?;
    let mut pol = Td3Policy::new(got.weights);
    Ok(AgentOutcome {
        summary,
        comparison: compare_with_oracle(&mut pol, variant, req.eval_runs, req.eval_steps),
        weights,
        origin,
    })
}

fn dqn(req: &TrainRequest) -> Result<AgentOutcome, TrainError> {
    let (cfg, variant) = (&req.training.dqn, req.variant);
    let seed = defaults::td3_seed(req.seed, variant);
    let mut shown = TrainingProgress::new(req.progress, cfg.total_steps, 1, "dqn");
    let got = fresh_or_cached(
        req.retrain,
        defaults::dqn_cache_path(&req.cache, variant, req.seed, cfg),
        &mut shown,
        |sh| Ok(train_dqn_with(cfg, variant, seed, &mut |p| sh.update(p))?),
        |w, p| Ok(w.save(p)?),
        |sh| {
            let progress = &mut |p: &copilot_td3::Progress| sh.update(p);
            Ok(defaults::cached_dqn(
                &req.cache, variant, req.seed, cfg, progress,
            )?)
        },
    )?;
    let origin = origin(&got);
    let summary = got.weights.summary.clone();
    shown
        .bar
        .finish_with_message(format!("done in {:.1} s", summary.train_seconds));
    let weights = req.out.join("dqn.dqnw");
    got.weights.save(&weights)?;
    let mut pol = DqnPolicy::new(got.weights);
    Ok(AgentOutcome {
        summary,
        comparison: compare_with_oracle(&mut pol, variant, req.eval_runs, req.eval_steps),
        weights,
        origin,
    })
}

fn blocker(req: &TrainRequest) -> Result<BlockerOutcome, TrainError> {
    let (cfg, variant) = (&req.training.blocker, req.variant);
    let pb = training_bar(req.progress, cfg.updates, "blocker");
    let b_seed = defaults::blocker_seed(req.seed, variant);
    let mut shown = |p: &copilot_blocker::BlockerProgress| {
        pb.set_position(p.updates);
        pb.set_message(format!("updates, loss {:.2e}", p.loss));
    };
    let got = fresh_or_cached(
        req.retrain,
        defaults::blocker_cache_path(&req.cache, variant, req.seed, cfg),
        &mut shown,
        |sh| Ok(train_blocker_with(cfg, variant, b_seed, sh)?),
        |w, p| Ok(w.save(p)?),
        |sh| {
            Ok(defaults::cached_blocker(
                &req.cache, variant, req.seed, cfg, sh,
            )?)
        },
    )?;
    let origin = origin(&got);
    let summary = got.weights.summary.clone();
    pb.finish_with_message(format!("done in {:.1} s", summary.train_seconds));
    let weights = req.out.join("blocker.blkw");
    got.weights.save(&weights)?;
    // Verified again from the saved artifact, which is what the copilot loads.
    let loaded = BlockerWeights::load(&weights)?;
    let mut net = BlockerNet::new(loaded);
    let verification = copilot_blocker::verify(&mut net, 16, cfg.verify_targets, b_seed);
    Ok(BlockerOutcome {
        summary,
        verification,
        weights,
        origin,
    })
}

fn origin<W, S>(got: &defaults::Cached<W, S>) -> Origin {
    Origin {
        trained_now: got.trained.is_some(),
        cache_path: got.path.clone(),
    }
}

/// Load `cached` from the cache or make it; with `retrain`, make it whatever the cache holds and
/// replace the cached file only once the new one is complete (the save is atomic).
fn fresh_or_cached<W, S, P>(
    retrain: bool,
    path: PathBuf,
    progress: &mut P,
    train: impl FnOnce(&mut P) -> Result<(W, S), TrainError>,
    save: impl FnOnce(&W, &Path) -> Result<(), TrainError>,
    cached: impl FnOnce(&mut P) -> Result<defaults::Cached<W, S>, TrainError>,
) -> Result<defaults::Cached<W, S>, TrainError> {
    if !retrain {
        return cached(progress);
    }
    let (weights, s) = train(progress)?;
    if let Some(dir) = path.parent() {
        copilot_protocol::artifact::create_private_dir_all(dir).map_err(|source| {
            TrainError::CacheDir {
                path: dir.to_path_buf(),
                source,
            }
        })?;
    }
    save(&weights, &path)?;
    Ok(defaults::Cached {
        weights,
        path,
        trained: Some(s),
    })
}
