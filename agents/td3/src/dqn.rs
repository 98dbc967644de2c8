//! Double DQN (van Hasselt, Guez & Silver 2016) on the same 16-8 MLP code: the control
//! implementation of the TD3 role. Everything it produces is labelled `dqn`.

use crate::config::DqnConfig;
use crate::policy::DqnPolicy;
use crate::replay_buffer::{Batch, ReplayBuffer, STATE_DIM};
use crate::training::{Progress, Stopwatch, TrainSummary, Validator, Verdict};
use crate::weights::DqnWeights;
use crate::Td3Error;
use copilot_env::{EnvConfig, EnvVariant, GridEnv};
use copilot_nn::{loss, Activation, Adam, AdamConfig, Mlp, MlpGrads, Workspace};
use copilot_protocol::geometry::Move;
use copilot_protocol::seed::{self, ChaCha8Rng};
use rand::Rng;
use std::time::Instant;

pub struct DqnLearner {
    cfg: DqnConfig,
    pub q: Mlp,
    q_t: Mlp,
    opt: Adam,
    ws: Workspace,
    ws_next: Workspace,
    ws_t: Workspace,
    ws_act: Workspace,
    grads: MlpGrads,
    batch: Batch,
    chosen: Vec<usize>,
    y: Vec<f32>,
    updates: u64,
    rng: ChaCha8Rng,
}

fn argmax(q: &[f32; 4]) -> usize {
    Move::argmax(q).index()
}

/// The four outputs of sample `j` of a `n x 4` output matrix.
fn row(m: &[f32], n: usize, j: usize) -> [f32; 4] {
    [m[j], m[n + j], m[2 * n + j], m[3 * n + j]]
}

impl DqnLearner {
    pub fn new(cfg: &DqnConfig, seed: u64) -> Result<DqnLearner, Td3Error> {
        cfg.validate()?;
        let mut init = seed::stream(seed, "dqn-init");
        let mut sizes = vec![STATE_DIM];
        sizes.extend(&cfg.hidden);
        sizes.push(4);
        let q = Mlp::new(&sizes, Activation::Relu, Activation::Identity, &mut init)?;
        let b = cfg.batch_size;
        Ok(DqnLearner {
            opt: Adam::new(
                &q,
                AdamConfig {
                    lr: cfg.lr,
                    ..AdamConfig::default()
                },
            ),
            ws: Workspace::new(&q, b),
            ws_next: Workspace::new(&q, b),
            ws_t: Workspace::new(&q, b),
            ws_act: Workspace::new(&q, 1),
            grads: MlpGrads::zeros_like(&q),
            batch: Batch::new(1, b),
            chosen: vec![0; b],
            y: vec![0.0; b],
            updates: 0,
            rng: seed::stream(seed, "dqn-update"),
            q_t: q.clone(),
            q,
            cfg: cfg.clone(),
        })
    }

    pub fn greedy(&mut self, s: &[f32; 4]) -> usize {
        self.ws_act.input_mut().as_mut_slice().copy_from_slice(s);
        self.q.forward(&mut self.ws_act);
        argmax(&row(self.ws_act.output().as_slice(), 1, 0))
    }

    pub fn update(&mut self, replay: &ReplayBuffer) {
        self.updates += 1;
        let c = &self.cfg;
        replay.sample(&mut self.rng, &mut self.batch);
        self.ws_t.input_mut().copy_from(&self.batch.s2);
        self.q_t.forward(&mut self.ws_t);
        if c.double {
            self.ws_next.input_mut().copy_from(&self.batch.s2);
            self.q.forward(&mut self.ws_next);
        }
        let qt = self.ws_t.output().as_slice();
        let qn = self.ws_next.output().as_slice();
        let n = self.y.len();
        for j in 0..n {
            let col_t = row(qt, n, j);
            let next = if c.double {
                col_t[argmax(&row(qn, n, j))]
            } else {
                col_t[argmax(&col_t)]
            };
            self.y[j] = self.batch.r[j] + c.discount * self.batch.not_done[j] * next;
            // Actions are stored as their index.
            self.chosen[j] = (self.batch.a[(j, 0)] as usize).min(3);
        }
        self.ws.input_mut().copy_from(&self.batch.s);
        self.q.forward(&mut self.ws);
        {
            let (q, g) = self.ws.output_and_grad();
            if c.huber_delta > 0.0 {
                loss::huber_selected(q, &self.chosen, &self.y, c.huber_delta, g);
            } else {
                loss::mse_selected(q, &self.chosen, &self.y, g);
            }
        }
        self.q.backward(&mut self.ws, &mut self.grads, false);
        self.opt.step(&mut self.q, &self.grads);
        self.q_t.soft_update_from(&self.q, c.tau);
    }
}

pub fn train_dqn(
    cfg: &DqnConfig,
    variant: EnvVariant,
    seed: u64,
) -> Result<(DqnWeights, TrainSummary), Td3Error> {
    train_dqn_with(cfg, variant, seed, &mut |_| {})
}

/// Train the Double-DQN control, calling `progress` about every 1000 environment steps.
pub fn train_dqn_with(
    cfg: &DqnConfig,
    variant: EnvVariant,
    seed: u64,
    progress: &mut dyn FnMut(&Progress),
) -> Result<(DqnWeights, TrainSummary), Td3Error> {
    let mut learner = DqnLearner::new(cfg, seed)?;
    let mut env = GridEnv::new(EnvConfig::new(variant), seed::derive(seed, "dqn-env"))?;
    let mut explore = seed::stream(seed, "dqn-explore");
    let cap = cfg
        .buffer_capacity
        .min(usize::try_from(cfg.total_steps).unwrap_or(usize::MAX));
    let mut replay = ReplayBuffer::new(cap, 1);
    let mut validator = Validator::new(
        variant,
        seed,
        cfg.eval_seeds,
        cfg.eval_steps,
        cfg.early_stop_ratio,
    );
    let mut clock = Stopwatch::new();
    let mut best = learner.q.clone();
    let (mut episodes, mut ep_len, mut fails, mut visible) = (1u64, 0u64, 0u64, 0u64);
    let mut last_point = None;
    let mut stopped_early = false;
    let mut steps_done = 0;
    for t in 0..cfg.total_steps {
        let s = env.observation().features();
        let eps = if t < cfg.warmup_steps {
            1.0
        } else {
            let k = (t - cfg.warmup_steps) as f32 / cfg.eps_decay_steps.max(1) as f32;
            cfg.eps_start + (cfg.eps_end - cfg.eps_start) * k.min(1.0)
        };
        let a = if explore.random::<f32>() < eps {
            explore.random_range(0..4usize)
        } else {
            learner.greedy(&s)
        };
        let info = env.step(Move::ALL[a]);
        replay.push(
            &s,
            &[a as f32],
            info.reward * cfg.reward_scale,
            &env.observation().features(),
            info.fail,
        );
        fails += u64::from(info.fail);
        visible += u64::from(info.visible_hit);
        ep_len += 1;
        if info.fail {
            episodes += 1;
            ep_len = 0;
        } else if cfg.episode_limit > 0 && ep_len >= cfg.episode_limit {
            env.reset_episode();
            episodes += 1;
            ep_len = 0;
        }
        steps_done = t + 1;
        if t >= cfg.warmup_steps && replay.len() >= cfg.batch_size {
            for _ in 0..cfg.updates_per_step {
                learner.update(&replay);
                if cfg.eval_every > 0 && learner.updates % cfg.eval_every == 0 {
                    let t0 = Instant::now();
                    let mut pol = DqnPolicy::from_mlp(learner.q.clone());
                    let (p, verdict) =
                        validator.validate(&mut pol, learner.updates, t + 1, clock.seconds());
                    last_point = Some(p);
                    let (improved, stop) = match verdict {
                        Verdict::Continue { improved } => (improved, false),
                        Verdict::Stop { improved } => (improved, true),
                    };
                    if improved {
                        best = learner.q.clone();
                    }
                    clock.exclude(t0.elapsed());
                    progress(&Progress {
                        env_steps: t + 1,
                        total_steps: cfg.total_steps,
                        updates: learner.updates,
                        last_point,
                    });
                    stopped_early |= stop;
                }
            }
        }
        if stopped_early {
            break;
        }
        if (t + 1) % 1000 == 0 {
            progress(&Progress {
                env_steps: t + 1,
                total_steps: cfg.total_steps,
                updates: learner.updates,
                last_point,
            });
        }
    }
    let summary = TrainSummary {
        agent: "dqn".into(),
        variant,
        seed,
        env_steps: steps_done,
        updates: learner.updates,
        episodes,
        train_fails: fails,
        train_visible: visible,
        train_seconds: clock.seconds(),
        chosen_point: if cfg.keep_best {
            validator.chosen
        } else {
            None
        },
        curve: validator.curve,
        time_to_bar_s: validator.time_to_bar,
        stopped_early,
        attempts: 1,
    };
    let q = if cfg.keep_best && summary.chosen_point.is_some() {
        best
    } else {
        learner.q
    };
    let w = DqnWeights {
        config: cfg.clone(),
        variant,
        q,
        summary: summary.clone(),
    };
    Ok((w, summary))
}
