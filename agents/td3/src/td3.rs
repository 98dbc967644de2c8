//! TD3 (Fujimoto, van Hoof & Meger 2018, structure of sfujim/TD3): twin critics with target
//! networks, clipped double-Q targets, target policy smoothing, delayed actor and target
//! updates, soft target updates, Gaussian exploration after a uniform warm-up.
//!
//! Discrete moves: the actor emits a continuous proto-action (4-D tanh by default), the
//! environment executes [`ActionMapping::to_move`] of the noisy proto-action, and the replay
//! buffer stores that noisy proto-action (not a one-hot), so the critics learn `Q(s, proto)`
//! and the actor climbs its gradient.

use crate::config::{ActionMapping, ActorGradient, CriticAction, Td3Config};
use crate::policy::Td3Policy;
use crate::replay_buffer::{normal, Batch, ReplayBuffer, STATE_DIM};
use crate::training::{Progress, Stopwatch, TrainSummary, Validator, Verdict};
use crate::weights::Td3Weights;
use crate::Td3Error;
use copilot_env::{EnvConfig, EnvVariant, GridEnv};
use copilot_nn::{loss, Activation, Adam, AdamConfig, Mlp, MlpGrads, Workspace};
use copilot_protocol::seed::{self, ChaCha8Rng};
use nalgebra::DMatrix;
use rand::Rng;
use std::time::Instant;

/// The networks, optimisers and buffers of one TD3 learner.
pub struct Td3Learner {
    cfg: Td3Config,
    a_dim: usize,
    pub actor: Mlp,
    actor_t: Mlp,
    pub critic1: Mlp,
    pub critic2: Mlp,
    critic1_t: Mlp,
    critic2_t: Mlp,
    opt_actor: Adam,
    opt_c1: Adam,
    opt_c2: Adam,
    ws_actor: Workspace,
    ws_actor_t: Workspace,
    ws_c1: Workspace,
    ws_c2: Workspace,
    ws_c1_t: Workspace,
    ws_c2_t: Workspace,
    ws_q: Workspace,
    ws_act: Workspace,
    g_actor: MlpGrads,
    g_c1: MlpGrads,
    g_c2: MlpGrads,
    g_scratch: MlpGrads,
    batch: Batch,
    a2: DMatrix<f32>,
    y: Vec<f32>,
    updates: u64,
    rng: ChaCha8Rng,
    enc: Encoding,
}

/// Write `[s, enc(a)]` (feature columns) into a critic's input.
fn fill_sa(dst: &mut DMatrix<f32>, s: &DMatrix<f32>, a: &DMatrix<f32>, enc: Encoding) {
    let n = s.nrows();
    let ad = a.ncols();
    let d = dst.as_mut_slice();
    d[..STATE_DIM * n].copy_from_slice(s.as_slice());
    let da = &mut d[STATE_DIM * n..];
    match enc {
        Encoding::Identity => da.copy_from_slice(a.as_slice()),
        Encoding::Softmax(t) => {
            let src = a.as_slice();
            let (mut x, mut y) = ([0.0f32; 4], [0.0f32; 4]);
            for j in 0..n {
                for k in 0..ad {
                    x[k] = src[k * n + j];
                }
                softmax(&x[..ad], t, &mut y[..ad]);
                for k in 0..ad {
                    da[k * n + j] = y[k];
                }
            }
        }
    }
}

#[derive(Clone, Copy)]
enum Encoding {
    Identity,
    Softmax(f32),
}

fn softmax(x: &[f32], t: f32, out: &mut [f32]) {
    let m = x.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b));
    let mut sum = 0.0;
    for (o, &v) in out.iter_mut().zip(x) {
        *o = ((v - m) / t).exp();
        sum += *o;
    }
    for o in out.iter_mut() {
        *o /= sum;
    }
}

impl Td3Learner {
    pub fn new(cfg: &Td3Config, seed: u64) -> Result<Td3Learner, Td3Error> {
        cfg.validate()?;
        let a_dim = cfg.mapping.dim();
        let mut init = seed::stream(seed, "td3-init");
        let mut sizes = vec![STATE_DIM];
        sizes.extend(&cfg.hidden);
        sizes.push(a_dim);
        let actor = Mlp::new(&sizes, Activation::Relu, Activation::Tanh, &mut init)?;
        let mut csizes = vec![STATE_DIM + a_dim];
        csizes.extend(&cfg.hidden);
        csizes.push(1);
        let critic1 = Mlp::new(&csizes, Activation::Relu, Activation::Identity, &mut init)?;
        let critic2 = Mlp::new(&csizes, Activation::Relu, Activation::Identity, &mut init)?;
        let b = cfg.batch_size;
        let adam = |lr| AdamConfig {
            lr,
            ..AdamConfig::default()
        };
        Ok(Td3Learner {
            a_dim,
            opt_actor: Adam::new(&actor, adam(cfg.actor_lr)),
            opt_c1: Adam::new(&critic1, adam(cfg.critic_lr)),
            opt_c2: Adam::new(&critic2, adam(cfg.critic_lr)),
            ws_actor: Workspace::new(&actor, b),
            ws_actor_t: Workspace::new(&actor, b),
            ws_c1: Workspace::new(&critic1, b),
            ws_c2: Workspace::new(&critic2, b),
            ws_c1_t: Workspace::new(&critic1, b),
            ws_c2_t: Workspace::new(&critic2, b),
            ws_q: Workspace::new(&critic1, b),
            ws_act: Workspace::new(&actor, 1),
            g_actor: MlpGrads::zeros_like(&actor),
            g_c1: MlpGrads::zeros_like(&critic1),
            g_c2: MlpGrads::zeros_like(&critic2),
            g_scratch: MlpGrads::zeros_like(&critic1),
            batch: Batch::new(a_dim, b),
            a2: DMatrix::zeros(b, a_dim),
            y: vec![0.0; b],
            updates: 0,
            rng: seed::stream(seed, "td3-update"),
            enc: match cfg.critic_action {
                CriticAction::Proto => Encoding::Identity,
                CriticAction::Softmax => Encoding::Softmax(cfg.critic_temperature),
            },
            actor_t: actor.clone(),
            critic1_t: critic1.clone(),
            critic2_t: critic2.clone(),
            actor,
            critic1,
            critic2,
            cfg: cfg.clone(),
        })
    }

    /// The deterministic actor output for one state.
    pub fn act(&mut self, s: &[f32; 4], out: &mut [f32]) {
        self.ws_act.input_mut().as_mut_slice().copy_from_slice(s);
        self.actor.forward(&mut self.ws_act);
        out[..self.a_dim].copy_from_slice(self.ws_act.output().as_slice());
    }

    /// One TD3 iteration: a critic step on both critics, and every `policy_delay`-th time an
    /// actor step and the soft target updates.
    pub fn update(&mut self, replay: &ReplayBuffer) {
        self.updates += 1;
        let c = &self.cfg;
        replay.sample(&mut self.rng, &mut self.batch);

        // Target: y = r + gamma * not_done * min(Q1'(s', a'), Q2'(s', a')), with
        // a' = clip(mu'(s') + clip(N(0, sigma), -c, c), -1, 1).
        self.ws_actor_t.input_mut().copy_from(&self.batch.s2);
        self.actor_t.forward(&mut self.ws_actor_t);
        let mu_t = self.ws_actor_t.output().as_slice();
        for (a, &m) in self.a2.as_mut_slice().iter_mut().zip(mu_t) {
            let eps = (normal(&mut self.rng) * c.policy_noise).clamp(-c.noise_clip, c.noise_clip);
            *a = (m + eps).clamp(-1.0, 1.0);
        }
        fill_sa(self.ws_c1_t.input_mut(), &self.batch.s2, &self.a2, self.enc);
        self.ws_c2_t.input_mut().copy_from(self.ws_c1_t.input());
        self.critic1_t.forward(&mut self.ws_c1_t);
        self.critic2_t.forward(&mut self.ws_c2_t);
        let (q1t, q2t) = (
            self.ws_c1_t.output().as_slice(),
            self.ws_c2_t.output().as_slice(),
        );
        for j in 0..self.y.len() {
            self.y[j] = self.batch.r[j] + c.discount * self.batch.not_done[j] * q1t[j].min(q2t[j]);
        }

        // Critics: MSE to the shared target.
        fill_sa(
            self.ws_c1.input_mut(),
            &self.batch.s,
            &self.batch.a,
            self.enc,
        );
        self.ws_c2.input_mut().copy_from(self.ws_c1.input());
        self.critic1.forward(&mut self.ws_c1);
        self.critic2.forward(&mut self.ws_c2);
        {
            let (q, g) = self.ws_c1.output_and_grad();
            loss::mse(q, &self.y, g);
            let (q, g) = self.ws_c2.output_and_grad();
            loss::mse(q, &self.y, g);
        }
        self.critic1
            .backward(&mut self.ws_c1, &mut self.g_c1, false);
        self.critic2
            .backward(&mut self.ws_c2, &mut self.g_c2, false);
        self.opt_c1.step(&mut self.critic1, &self.g_c1);
        self.opt_c2.step(&mut self.critic2, &self.g_c2);

        if self.updates.is_multiple_of(u64::from(c.policy_delay)) {
            // Actor: maximise Q1(s, mu(s)), i.e. descend -mean Q1.
            self.ws_actor.input_mut().copy_from(&self.batch.s);
            self.actor.forward(&mut self.ws_actor);
            fill_sa(
                self.ws_q.input_mut(),
                &self.batch.s,
                self.ws_actor.output(),
                self.enc,
            );
            self.critic1.forward(&mut self.ws_q);
            let n = self.y.len() as f32;
            self.ws_q.d_output_mut().fill(-1.0 / n);
            self.critic1
                .backward(&mut self.ws_q, &mut self.g_scratch, true);
            let ad = self.a_dim;
            let n = self.y.len();
            let dq = &self.ws_q.d_input().as_slice()[STATE_DIM * n..];
            let enc_in = &self.ws_q.input().as_slice()[STATE_DIM * n..];
            let dst = self.ws_actor.d_output_mut().as_mut_slice();
            match self.enc {
                Encoding::Identity => dst.copy_from_slice(dq),
                Encoding::Softmax(_) if c.actor_gradient == ActorGradient::StraightThrough => {
                    for j in 0..n {
                        let mean = (0..ad).map(|k| dq[k * n + j]).sum::<f32>() / ad as f32;
                        for k in 0..ad {
                            dst[k * n + j] = dq[k * n + j] - mean;
                        }
                    }
                }
                Encoding::Softmax(t) => {
                    // d softmax(p/t)_i / d p_k = s_i (delta_ik - s_k) / t.
                    for j in 0..n {
                        let mut dot = 0.0;
                        for k in 0..ad {
                            dot += enc_in[k * n + j] * dq[k * n + j];
                        }
                        for k in 0..ad {
                            let sk = enc_in[k * n + j];
                            dst[k * n + j] = sk * (dq[k * n + j] - dot) / t;
                        }
                    }
                }
            }
            self.actor
                .backward(&mut self.ws_actor, &mut self.g_actor, false);
            self.opt_actor.step(&mut self.actor, &self.g_actor);

            let tau = c.tau;
            self.critic1_t.soft_update_from(&self.critic1, tau);
            self.critic2_t.soft_update_from(&self.critic2, tau);
            self.actor_t.soft_update_from(&self.actor, tau);
        }
    }

    fn weights(&self, variant: EnvVariant, summary: TrainSummary) -> Td3Weights {
        Td3Weights {
            config: self.cfg.clone(),
            variant,
            actor: self.actor.clone(),
            critic1: self.critic1.clone(),
            critic2: self.critic2.clone(),
            summary,
        }
    }
}

fn uniform_action(rng: &mut ChaCha8Rng, out: &mut [f32]) {
    for v in out.iter_mut() {
        *v = rng.random_range(-1.0..1.0);
    }
}

/// Train TD3 on `variant` with the paper's reward; see [`train_td3_with`].
pub fn train_td3(
    cfg: &Td3Config,
    variant: EnvVariant,
    seed: u64,
) -> Result<(Td3Weights, TrainSummary), Td3Error> {
    train_td3_with(cfg, variant, seed, &mut |_| {})
}

/// Train TD3, calling `progress` about every 1000 environment steps. The returned weights are
/// the best validated ones when `keep_best` (else the last); the summary is also inside them.
///
/// An attempt that ends without a validation at `early_stop_ratio` is followed, up to
/// `max_attempts`, by a fresh one (new initialisation, buffer and exploration streams derived
/// from the seed); validation worlds and the best-so-far weights carry over. Whether an attempt
/// takes off depends on its initialisation far more than on its length, so the budget is spent
/// on attempts until one validates at the bar.
pub fn train_td3_with(
    cfg: &Td3Config,
    variant: EnvVariant,
    seed: u64,
    progress: &mut dyn FnMut(&Progress),
) -> Result<(Td3Weights, TrainSummary), Td3Error> {
    cfg.validate()?;
    let mut validator = Validator::new(
        variant,
        seed,
        cfg.eval_seeds,
        cfg.eval_steps,
        cfg.early_stop_ratio,
    );
    let mut clock = Stopwatch::new();
    let mut totals = Totals::default();
    let mut best: Option<(Mlp, Mlp, Mlp)> = None;
    let mut last = None;
    let mut attempts = 0;
    let mut stopped_early = false;
    for attempt in 0..cfg.max_attempts {
        attempts += 1;
        let aseed = if attempt == 0 {
            seed
        } else {
            seed::derive_index(seed, "td3-attempt", u64::from(attempt))
        };
        let learner = attempt_td3(
            cfg,
            variant,
            aseed,
            &mut validator,
            &mut clock,
            &mut totals,
            &mut best,
            progress,
        )?;
        stopped_early = learner.1;
        last = Some(learner.0);
        if stopped_early {
            break;
        }
    }
    if cfg.early_stop_ratio > 0.0 && !stopped_early {
        tracing::warn!(
            "TD3 ({}, seed {seed}): no validation reached {} of the oracle in {attempts} attempts; returning the best validated weights",
            variant.name(),
            cfg.early_stop_ratio
        );
    }
    let Some(mut learner) = last else {
        return Err(Td3Error::Config(
            "td3.max_attempts: must be at least 1".into(),
        ));
    };
    let summary = TrainSummary {
        agent: "td3".into(),
        variant,
        seed,
        env_steps: totals.env_steps,
        updates: totals.updates,
        episodes: totals.episodes,
        train_fails: totals.fails,
        train_visible: totals.visible,
        train_seconds: clock.seconds(),
        chosen_point: if cfg.keep_best {
            validator.chosen
        } else {
            None
        },
        curve: validator.curve,
        time_to_bar_s: validator.time_to_bar,
        stopped_early,
        attempts,
    };
    if cfg.keep_best {
        if let Some((a, c1, c2)) = best {
            learner.actor = a;
            learner.critic1 = c1;
            learner.critic2 = c2;
        }
    }
    let w = learner.weights(variant, summary.clone());
    Ok((w, summary))
}

#[derive(Default)]
struct Totals {
    env_steps: u64,
    updates: u64,
    episodes: u64,
    fails: u64,
    visible: u64,
}

/// One training attempt; returns the final learner and whether it stopped early.
#[allow(clippy::too_many_arguments)]
fn attempt_td3(
    cfg: &Td3Config,
    variant: EnvVariant,
    seed: u64,
    validator: &mut Validator,
    clock: &mut Stopwatch,
    totals: &mut Totals,
    best: &mut Option<(Mlp, Mlp, Mlp)>,
    progress: &mut dyn FnMut(&Progress),
) -> Result<(Td3Learner, bool), Td3Error> {
    let mut learner = Td3Learner::new(cfg, seed)?;
    let mut env = GridEnv::new(EnvConfig::new(variant), seed::derive(seed, "td3-env"))?;
    let mut explore = seed::stream(seed, "td3-explore");
    let cap = cfg
        .buffer_capacity
        .min(usize::try_from(cfg.total_steps).unwrap_or(usize::MAX));
    let mut replay = ReplayBuffer::new(cap, learner.a_dim);
    let mut ep_len = 0u64;
    let mut proto = vec![0.0f32; learner.a_dim];
    let mut stopped_early = false;
    let mapping: ActionMapping = cfg.mapping;
    let (steps0, updates0) = (totals.env_steps, totals.updates);
    totals.episodes += 1;

    for t in 0..cfg.total_steps {
        let s = cfg.state.encode(&env.observation());
        if t < cfg.warmup_steps || explore.random::<f32>() < cfg.random_action_prob {
            uniform_action(&mut explore, &mut proto);
        } else {
            learner.act(&s, &mut proto);
            for v in proto.iter_mut() {
                *v = (*v + cfg.exploration_noise * normal(&mut explore)).clamp(-1.0, 1.0);
            }
        }
        let info = env.step(mapping.to_move(&proto));
        // After a fail the environment has already respawned; the terminal transition does not
        // bootstrap, so its next state is irrelevant.
        let s2 = cfg.state.encode(&env.observation());
        replay.push(&s, &proto, info.reward * cfg.reward_scale, &s2, info.fail);
        totals.fails += u64::from(info.fail);
        totals.visible += u64::from(info.visible_hit);
        totals.env_steps = steps0 + t + 1;
        ep_len += 1;
        if info.fail {
            totals.episodes += 1;
            ep_len = 0;
        } else if cfg.episode_limit > 0 && ep_len >= cfg.episode_limit {
            env.reset_episode();
            totals.episodes += 1;
            ep_len = 0;
        }
        if t >= cfg.warmup_steps && replay.len() >= cfg.batch_size {
            for _ in 0..cfg.updates_per_step {
                learner.update(&replay);
                totals.updates = updates0 + learner.updates;
                if cfg.eval_every > 0 && learner.updates.is_multiple_of(cfg.eval_every) {
                    let t0 = Instant::now();
                    let mut pol = Td3Policy::from_mlp(learner.actor.clone(), mapping, cfg.state);
                    let (p, verdict) = validator.validate(
                        &mut pol,
                        totals.updates,
                        totals.env_steps,
                        clock.seconds(),
                    );
                    let (improved, stop) = match verdict {
                        Verdict::Continue { improved } => (improved, false),
                        Verdict::Stop { improved } => (improved, true),
                    };
                    if improved {
                        *best = Some((
                            learner.actor.clone(),
                            learner.critic1.clone(),
                            learner.critic2.clone(),
                        ));
                    }
                    clock.exclude(t0.elapsed());
                    progress(&Progress {
                        env_steps: t + 1,
                        total_steps: cfg.total_steps,
                        updates: totals.updates,
                        last_point: Some(p),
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
                updates: totals.updates,
                last_point: validator.curve.last().copied(),
            });
        }
    }
    Ok((learner, stopped_early))
}

/// Gradient updates per second on a buffer of random transitions, as the PyTorch peer's
/// `--mode bench` measures them (10 000 random transitions, 200 untimed updates, then
/// `updates` timed ones).
pub fn bench_updates(cfg: &Td3Config, updates: u64, seed: u64) -> Result<f64, Td3Error> {
    let mut learner = Td3Learner::new(cfg, seed)?;
    let mut env = GridEnv::new(EnvConfig::new(EnvVariant::Visible), seed)?;
    let mut rng = seed::stream(seed, "bench");
    let mut replay = ReplayBuffer::new(10_000, learner.a_dim);
    let mut proto = vec![0.0; learner.a_dim];
    for _ in 0..10_000 {
        let s = cfg.state.encode(&env.observation());
        uniform_action(&mut rng, &mut proto);
        let info = env.step(cfg.mapping.to_move(&proto));
        replay.push(
            &s,
            &proto,
            info.reward,
            &cfg.state.encode(&env.observation()),
            info.fail,
        );
    }
    for _ in 0..200 {
        learner.update(&replay);
    }
    let t0 = Instant::now();
    for _ in 0..updates {
        learner.update(&replay);
    }
    Ok(updates as f64 / t0.elapsed().as_secs_f64().max(1e-9))
}
