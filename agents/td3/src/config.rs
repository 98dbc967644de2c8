//! Hyper-parameters of the TD3 agent and of its Double-DQN control. Every field can be set in
//! the TOML config (see config/td3.toml for the documented defaults).

use crate::Td3Error;
use copilot_protocol::geometry::{Move, Observation};
use serde::{Deserialize, Serialize};

/// How the actor's continuous output becomes one of the four moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ActionMapping {
    /// A 4-D tanh proto-action, one entry per move (`Move::index` order); the move is its
    /// argmax.
    Argmax4,
    /// A 2-D tanh output `(ax, ay)`: the axis with the larger magnitude and its sign (`+x` is
    /// right, `+y` is down).
    Dir2,
}

impl ActionMapping {
    pub fn dim(self) -> usize {
        match self {
            ActionMapping::Argmax4 => 4,
            ActionMapping::Dir2 => 2,
        }
    }

    pub fn to_move(self, a: &[f32]) -> Move {
        let mut s = [0.0; 4];
        self.scores(a, &mut s);
        Move::argmax(&s)
    }

    /// One score per move whose argmax is the executed move (what a policy reports as its
    /// proto-action).
    pub fn scores(self, a: &[f32], out: &mut [f32; 4]) {
        match self {
            ActionMapping::Argmax4 => out.copy_from_slice(&a[..4]),
            ActionMapping::Dir2 => *out = [-a[0], a[0], -a[1], a[1]],
        }
    }
}

/// What the critics see of an action.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CriticAction {
    /// The proto-action itself (the straightforward port).
    Proto,
    /// `softmax(proto / critic_temperature)`: close to the one-hot of the executed move for
    /// a clear proto-action, differentiable for the actor's gradient.
    Softmax,
}

/// What the actor and the critics see of the state: the paper's four coordinates (player x,
/// y, target x, y), scaled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StateEncoding {
    /// `coordinate / (size - 1)`, in [0, 1]: one cell is 1/15.
    Unit,
    /// `(coordinate - c) / c` with `c = (size - 1) / 2`, in [-1, 1]: zero-centred, one cell is
    /// 2/15.
    Centered,
    /// `coordinate - c`: cells from the centre, in [-7.5, 7.5]: one cell is 1.
    Cells,
}

impl StateEncoding {
    pub fn encode(self, obs: &Observation) -> [f32; 4] {
        if self == StateEncoding::Unit {
            return obs.features();
        }
        let c = (obs.size.max(2) - 1) as f32 / 2.0;
        let k = if self == StateEncoding::Centered {
            1.0 / c
        } else {
            1.0
        };
        let f = |v: i32| (v as f32 - c) * k;
        [
            f(obs.player.x),
            f(obs.player.y),
            f(obs.target.x),
            f(obs.target.y),
        ]
    }
}

/// How the actor's gradient passes the softmax of [`CriticAction::Softmax`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActorGradient {
    /// The exact chain rule: `dQ/dp_k = s_k (dQ/ds_k - sum_i s_i dQ/ds_i) / T`. It vanishes
    /// once the proto-action is clear (`s` near one-hot), so a state whose move the actor has
    /// settled wrongly no longer moves the actor.
    Exact,
    /// The softmax's Jacobian replaced by the identity, centred over the moves: `dQ/dp_k =
    /// dQ/ds_k - mean_i dQ/ds_i`. Every state pulls the actor towards the critic's best move
    /// with the same weight, settled or not.
    StraightThrough,
}

/// TD3 (Fujimoto et al. 2018). Defaults: the official implementation's values with the
/// paper's 16-8 networks, plus the changes documented in docs/TD3.md.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Td3Config {
    /// Environment steps of training (including the warm-up).
    pub total_steps: u64,
    /// Steps with uniformly random proto-actions before learning starts.
    pub warmup_steps: u64,
    /// Gradient updates (critic steps) per environment step after the warm-up.
    pub updates_per_step: u32,
    pub batch_size: usize,
    pub buffer_capacity: usize,
    /// Discount factor gamma.
    pub discount: f32,
    /// Polyak factor of the soft target updates.
    pub tau: f32,
    /// Std of the target policy smoothing noise.
    pub policy_noise: f32,
    /// Clip of the target policy smoothing noise.
    pub noise_clip: f32,
    /// Critic updates per actor (and target) update.
    pub policy_delay: u32,
    pub actor_lr: f32,
    pub critic_lr: f32,
    /// Hidden layer widths of the actor and both critics.
    pub hidden: Vec<usize>,
    /// Std of the Gaussian exploration noise added to the proto-action.
    pub exploration_noise: f32,
    /// Probability per step of replacing the proto-action with a uniformly random one.
    pub random_action_prob: f32,
    /// Training episodes are cut after this many steps (0: only a fail ends an episode). The
    /// cut is a time limit, not a terminal state: the last transition still bootstraps.
    pub episode_limit: u64,
    /// Rewards are multiplied by this before they are stored.
    pub reward_scale: f32,
    pub mapping: ActionMapping,
    /// How the critics see the action.
    pub critic_action: CriticAction,
    /// Temperature of [`CriticAction::Softmax`].
    pub critic_temperature: f32,
    /// How the actor's gradient passes that softmax.
    pub actor_gradient: ActorGradient,
    /// How the state's four coordinates are scaled for the networks.
    pub state: StateEncoding,
    /// Greedy validation every this many gradient updates (0: never); one curve point each.
    pub eval_every: u64,
    /// Steps per validation run.
    pub eval_steps: u64,
    /// Validation runs (environment seeds derived from the training seed, distinct from the
    /// evaluation seeds).
    pub eval_seeds: u32,
    /// Return the best validated weights instead of the last ones.
    pub keep_best: bool,
    /// Stop once a validation reaches this fraction of the oracle's targets with no fail
    /// (0: never stop early).
    pub early_stop_ratio: f32,
    /// Most attempts of `total_steps` each: an attempt without a validation at
    /// `early_stop_ratio` is followed by a freshly initialised one, so training ends at the
    /// first attempt that gets there (a budget, not a count).
    pub max_attempts: u32,
}

impl Default for Td3Config {
    /// The official TD3 values, except the five changes of docs/TD3.md (marked).
    fn default() -> Self {
        Td3Config {
            total_steps: 60_000,
            warmup_steps: 10_000,
            updates_per_step: 1,
            batch_size: 256,
            buffer_capacity: 1_000_000,
            // Changed from 0.99: the shaping makes the greedy one-step policy optimal, and a
            // short horizon keeps the action gap large against the values.
            discount: 0.5,
            tau: 0.005,
            policy_noise: 0.2,
            noise_clip: 0.5,
            policy_delay: 2,
            // Changed from 3e-4 (both).
            actor_lr: 1e-3,
            critic_lr: 1e-3,
            hidden: vec![16, 8],
            exploration_noise: 0.1,
            // Changed from 0: uniform proto-actions break the saturated actor's 2-cycles.
            random_action_prob: 0.2,
            episode_limit: 0,
            reward_scale: 1.0,
            mapping: ActionMapping::Argmax4,
            // Changed from the raw proto-action.
            critic_action: CriticAction::Softmax,
            critic_temperature: 0.1,
            actor_gradient: ActorGradient::Exact,
            // Changed from unit: with one cell = 1/15 a first attempt learns for 4 in 20
            // master seeds on the visible grid; in cells, 20 in 20 (docs/TD3.md, change 6).
            state: StateEncoding::Cells,
            eval_every: 2_500,
            eval_steps: 1_000,
            eval_seeds: 10,
            keep_best: true,
            // Was 0.97: with the state in cells one first attempt in 20 (invisible) stopped at
            // 0.97 on its validation worlds and scored 0.88 on the evaluation worlds; at 0.99,
            // 20 in 20 on both grids (docs/TD3.md).
            early_stop_ratio: 0.99,
            // Was 4: a 50k-update attempt reaches the bar for only some seeds (1 in 6 and 1 in 8
            // for two visible seeds), so restarts go on until one does (docs/TD3.md).
            max_attempts: 32,
        }
    }
}

/// Double DQN (van Hasselt et al. 2016): the control implementation of the TD3 role.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DqnConfig {
    pub total_steps: u64,
    /// Steps with uniformly random moves before learning starts.
    pub warmup_steps: u64,
    pub updates_per_step: u32,
    pub batch_size: usize,
    pub buffer_capacity: usize,
    pub discount: f32,
    pub lr: f32,
    pub hidden: Vec<usize>,
    /// Polyak factor of the target network (updated after every gradient step).
    pub tau: f32,
    /// Epsilon-greedy schedule: linear from `eps_start` to `eps_end` over `eps_decay_steps`
    /// steps after the warm-up.
    pub eps_start: f32,
    pub eps_end: f32,
    pub eps_decay_steps: u64,
    /// Huber threshold of the TD loss (0: squared error).
    pub huber_delta: f32,
    /// Evaluate the target's value at the online network's argmax (Double DQN); `false` gives
    /// the plain DQN target.
    pub double: bool,
    pub episode_limit: u64,
    pub reward_scale: f32,
    pub eval_every: u64,
    pub eval_steps: u64,
    pub eval_seeds: u32,
    pub keep_best: bool,
    pub early_stop_ratio: f32,
}

impl Default for DqnConfig {
    fn default() -> Self {
        DqnConfig {
            total_steps: 100_000,
            warmup_steps: 5_000,
            updates_per_step: 1,
            batch_size: 256,
            buffer_capacity: 1_000_000,
            // The same short horizon as TD3 (with 0.99 it does not reach the bar in 100k steps).
            discount: 0.5,
            lr: 3e-4,
            hidden: vec![16, 8],
            tau: 0.005,
            eps_start: 1.0,
            eps_end: 0.05,
            eps_decay_steps: 30_000,
            huber_delta: 1.0,
            double: true,
            episode_limit: 0,
            reward_scale: 1.0,
            eval_every: 2_500,
            eval_steps: 1_000,
            eval_seeds: 10,
            keep_best: true,
            early_stop_ratio: 0.97,
        }
    }
}

fn bad(field: &str, why: &str) -> Td3Error {
    Td3Error::Config(format!("{field}: {why}"))
}

#[allow(clippy::too_many_arguments)]
fn check_common(
    p: &str,
    batch: usize,
    cap: usize,
    discount: f32,
    tau: f32,
    hidden: &[usize],
    eval_steps: u64,
    eval_seeds: u32,
    early: f32,
) -> Result<(), Td3Error> {
    if batch == 0 {
        return Err(bad(&format!("{p}.batch_size"), "must be at least 1"));
    }
    if cap < batch {
        return Err(bad(
            &format!("{p}.buffer_capacity"),
            &format!("{cap} is smaller than batch_size {batch}"),
        ));
    }
    if !(0.0..=1.0).contains(&discount) {
        return Err(bad(
            &format!("{p}.discount"),
            &format!("{discount} must lie in [0, 1]"),
        ));
    }
    if !(tau > 0.0 && tau <= 1.0) {
        return Err(bad(
            &format!("{p}.tau"),
            &format!("{tau} must lie in (0, 1]"),
        ));
    }
    if hidden.is_empty() || hidden.contains(&0) {
        return Err(bad(
            &format!("{p}.hidden"),
            "give one or more positive layer widths, e.g. [16, 8]",
        ));
    }
    if eval_steps == 0 || eval_seeds == 0 {
        return Err(bad(
            &format!("{p}.eval_steps/eval_seeds"),
            "must be at least 1",
        ));
    }
    if !(0.0..=1.5).contains(&early) {
        return Err(bad(
            &format!("{p}.early_stop_ratio"),
            "must lie in [0, 1.5] (0 disables it)",
        ));
    }
    Ok(())
}

fn positive(field: &str, v: f32) -> Result<(), Td3Error> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(bad(field, &format!("{v} must be a positive number")))
    }
}

fn non_negative(field: &str, v: f32) -> Result<(), Td3Error> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(bad(field, &format!("{v} must be a non-negative number")))
    }
}

impl Td3Config {
    pub fn validate(&self) -> Result<(), Td3Error> {
        check_common(
            "td3",
            self.batch_size,
            self.buffer_capacity,
            self.discount,
            self.tau,
            &self.hidden,
            self.eval_steps,
            self.eval_seeds,
            self.early_stop_ratio,
        )?;
        positive("td3.actor_lr", self.actor_lr)?;
        positive("td3.critic_lr", self.critic_lr)?;
        positive("td3.reward_scale", self.reward_scale)?;
        positive("td3.critic_temperature", self.critic_temperature)?;
        if self.critic_action == CriticAction::Softmax && self.mapping != ActionMapping::Argmax4 {
            return Err(bad(
                "td3.critic_action",
                "softmax needs mapping = \"argmax4\"",
            ));
        }
        non_negative("td3.policy_noise", self.policy_noise)?;
        non_negative("td3.noise_clip", self.noise_clip)?;
        non_negative("td3.exploration_noise", self.exploration_noise)?;
        if !(0.0..=1.0).contains(&self.random_action_prob) {
            return Err(bad(
                "td3.random_action_prob",
                "must be a probability in [0, 1]",
            ));
        }
        if self.max_attempts == 0 {
            return Err(bad("td3.max_attempts", "must be at least 1"));
        }
        if self.policy_delay == 0 {
            return Err(bad("td3.policy_delay", "must be at least 1"));
        }
        if self.total_steps <= self.warmup_steps {
            return Err(bad("td3.total_steps", "must exceed warmup_steps"));
        }
        Ok(())
    }
}

impl DqnConfig {
    pub fn validate(&self) -> Result<(), Td3Error> {
        check_common(
            "dqn",
            self.batch_size,
            self.buffer_capacity,
            self.discount,
            self.tau,
            &self.hidden,
            self.eval_steps,
            self.eval_seeds,
            self.early_stop_ratio,
        )?;
        positive("dqn.lr", self.lr)?;
        positive("dqn.reward_scale", self.reward_scale)?;
        non_negative("dqn.huber_delta", self.huber_delta)?;
        for (f, v) in [
            ("dqn.eps_start", self.eps_start),
            ("dqn.eps_end", self.eps_end),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(bad(f, "must be a probability in [0, 1]"));
            }
        }
        if self.total_steps <= self.warmup_steps {
            return Err(bad("dqn.total_steps", "must exceed warmup_steps"));
        }
        Ok(())
    }
}
