//! Training of `beta(s, a)`: squared error against the failure reward normalised to 1 (a move
//! that crosses the boundary) or 0 (any other move), on a mix of replay transitions from an
//! exploring walk and labelled pairs that over-sample the border cells.

use crate::config::BlockerConfig;
use crate::net::{input, BlockerNet};
pub use crate::summary::BlockerSummary;
use crate::verify::verify;
use crate::weights::BlockerWeights;
use crate::BlockerError;
use copilot_env::{EnvConfig, EnvVariant, GridEnv};
use copilot_nn::{loss, Activation, Adam, AdamConfig, Mlp, MlpGrads, Workspace};
use copilot_protocol::geometry::{Move, Observation, Pos};
use copilot_protocol::seed;
use rand::Rng;
use std::time::Instant;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlockerProgress {
    pub updates: u64,
    pub total: u64,
    pub loss: f32,
}

struct Samples {
    x: Vec<[f32; 8]>,
    y: Vec<f32>,
}

impl Samples {
    fn push(&mut self, obs: &Observation, m: Move, failed: bool) {
        let mut v = [0.0; 8];
        input(obs, m, &mut v);
        self.x.push(v);
        self.y.push(if failed { 1.0 } else { 0.0 });
    }
}

fn random_cell(rng: &mut impl Rng, n: i32, border: bool) -> Pos {
    if !border {
        return Pos::new(rng.random_range(0..n), rng.random_range(0..n));
    }
    let k = rng.random_range(0..n);
    match rng.random_range(0..4) {
        0 => Pos::new(0, k),
        1 => Pos::new(n - 1, k),
        2 => Pos::new(k, 0),
        _ => Pos::new(k, n - 1),
    }
}

pub fn train_blocker(
    cfg: &BlockerConfig,
    variant: EnvVariant,
    seed: u64,
) -> Result<(BlockerWeights, BlockerSummary), BlockerError> {
    train_blocker_with(cfg, variant, seed, &mut |_| {})
}

/// Train and verify a blocker; `progress` is called every 500 updates.
pub fn train_blocker_with(
    cfg: &BlockerConfig,
    variant: EnvVariant,
    seed: u64,
    progress: &mut dyn FnMut(&BlockerProgress),
) -> Result<(BlockerWeights, BlockerSummary), BlockerError> {
    cfg.validate()?;
    let t0 = Instant::now();
    let env_cfg = EnvConfig::new(variant);
    let n = env_cfg.size;
    let mut env = GridEnv::new(env_cfg, seed::derive(seed, "blocker-env"))?;
    let mut rng = seed::stream(seed, "blocker-data");

    let mut replay = Samples {
        x: Vec::new(),
        y: Vec::new(),
    };
    for _ in 0..cfg.replay_steps {
        let obs = env.observation();
        let m = Move::ALL[rng.random_range(0..4)];
        let info = env.step(m);
        replay.push(&obs, m, info.fail);
    }
    let mut labelled = Samples {
        x: Vec::new(),
        y: Vec::new(),
    };
    for _ in 0..cfg.labelled_pairs {
        let border = rng.random::<f32>() < cfg.border_fraction;
        let player = random_cell(&mut rng, n, border);
        let target = loop {
            let t = random_cell(&mut rng, n, false);
            if t != player {
                break t;
            }
        };
        let obs = Observation {
            player,
            target,
            size: n,
        };
        let m = Move::ALL[rng.random_range(0..4)];
        labelled.push(&obs, m, obs.is_wall_move(m));
    }

    let mut sizes = vec![8];
    sizes.extend(&cfg.hidden);
    sizes.push(1);
    let mut net = Mlp::new(
        &sizes,
        Activation::Relu,
        Activation::Identity,
        &mut seed::stream(seed, "blocker-init"),
    )?;
    let mut opt = Adam::new(
        &net,
        AdamConfig {
            lr: cfg.lr,
            ..AdamConfig::default()
        },
    );
    let b = cfg.batch_size;
    let mut ws = Workspace::new(&net, b);
    let mut grads = MlpGrads::zeros_like(&net);
    let mut target = vec![0.0f32; b];
    let n_lab = if replay.x.is_empty() {
        b
    } else if labelled.x.is_empty() {
        0
    } else {
        ((cfg.labelled_fraction * b as f32).round() as usize).min(b)
    };
    let mut last_loss = f32::NAN;
    for u in 0..cfg.updates {
        let x = ws.input_mut().as_mut_slice();
        for j in 0..b {
            let src = if j < n_lab { &labelled } else { &replay };
            let i = rng.random_range(0..src.x.len());
            for (c, &v) in src.x[i].iter().enumerate() {
                x[c * b + j] = v;
            }
            target[j] = src.y[i];
        }
        net.forward(&mut ws);
        let (y, g) = ws.output_and_grad();
        last_loss = loss::mse(y, &target, g);
        net.backward(&mut ws, &mut grads, false);
        opt.step(&mut net, &grads);
        if (u + 1) % 500 == 0 || u + 1 == cfg.updates {
            progress(&BlockerProgress {
                updates: u + 1,
                total: cfg.updates,
                loss: last_loss,
            });
        }
    }
    let mut bn = BlockerNet::from_mlp(net.clone(), cfg.threshold);
    let verification = verify(&mut bn, n, cfg.verify_targets, seed);
    let summary = BlockerSummary {
        variant,
        seed,
        updates: cfg.updates,
        replay_transitions: replay.x.len() as u64,
        replay_fails: replay.y.iter().filter(|&&v| v > 0.5).count() as u64,
        labelled_pairs: labelled.x.len() as u64,
        labelled_risky: labelled.y.iter().filter(|&&v| v > 0.5).count() as u64,
        final_loss: last_loss,
        train_seconds: t0.elapsed().as_secs_f64(),
        verification,
    };
    let w = BlockerWeights {
        config: cfg.clone(),
        variant,
        net,
        threshold: cfg.threshold,
        summary: summary.clone(),
    };
    Ok((w, summary))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> BlockerConfig {
        BlockerConfig {
            updates: 2_500,
            batch_size: 64,
            lr: 3e-3,
            replay_steps: 3_000,
            labelled_pairs: 4_000,
            verify_targets: 4,
            ..BlockerConfig::default()
        }
    }

    #[test]
    fn a_small_blocker_catches_every_risky_move() {
        let (w, s) = train_blocker(&small(), EnvVariant::Visible, 1).unwrap();
        let v = s.verification;
        assert_eq!(v.cases, 256 * 4 * 4);
        assert_eq!(v.missed, 0, "{v:?}");
        assert_eq!(v.recall, 1.0);
        assert!(v.false_block_rate < 0.05, "{v:?}");
        assert!(s.replay_fails > 0 && s.labelled_risky > s.replay_fails);
        // The same verification from the artifact's network.
        let mut net = BlockerNet::new(w);
        assert_eq!(verify(&mut net, 16, 4, 1), v);
    }

    #[test]
    fn same_seed_same_weights() {
        let cfg = BlockerConfig {
            updates: 50,
            ..small()
        };
        let a = train_blocker(&cfg, EnvVariant::Invisible, 7).unwrap().0;
        let b = train_blocker(&cfg, EnvVariant::Invisible, 7).unwrap().0;
        assert_eq!(a.net, b.net);
        let c = train_blocker(&cfg, EnvVariant::Invisible, 8).unwrap().0;
        assert_ne!(a.net, c.net);
    }

    #[test]
    fn bad_config_is_rejected() {
        let cfg = BlockerConfig {
            threshold: 1.0,
            ..BlockerConfig::default()
        };
        let e = train_blocker(&cfg, EnvVariant::Visible, 1).unwrap_err();
        assert!(e.to_string().contains("blocker.threshold"), "{e}");
    }

    #[test]
    fn artifacts_round_trip_and_corruption_is_named() {
        let cfg = BlockerConfig {
            updates: 20,
            ..small()
        };
        let (w, _) = train_blocker(&cfg, EnvVariant::Visible, 3).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("blocker.blkw");
        w.save(&p).unwrap();
        assert_eq!(BlockerWeights::load(&p).unwrap(), w);
        let mut bytes = std::fs::read(&p).unwrap();
        let last = bytes.len() - 1;
        bytes[last] ^= 1;
        std::fs::write(&p, &bytes).unwrap();
        let e = BlockerWeights::load(&p).unwrap_err().to_string();
        assert!(e.contains("checksum") && e.contains("blocker.blkw"), "{e}");
        // A TD3 artifact is not a blocker.
        copilot_protocol::artifact::save(&p, *b"TD3W", 1, &1u32).unwrap();
        let e = BlockerWeights::load(&p).unwrap_err().to_string();
        assert!(e.contains("TD3W") && e.contains("BLKW"), "{e}");
    }
}
