//! What TD3 and DQN training share: the summary and curve they report, progress callbacks, and
//! the periodic greedy validation that draws the curve, keeps the best weights and stops early.

use crate::eval::{evaluate, evaluate_oracle, validation_seeds, EvalStats, BAR_RATIO};
use copilot_env::EnvVariant;
use copilot_protocol::agent::MachineAgent;
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};

/// The training seed of the TD3-role agent for `variant` under a run's master seed: what
/// `copilot run`'s default artifacts and `copilot reproduce` train with.
pub fn training_seed(master: u64, variant: EnvVariant) -> u64 {
    copilot_protocol::seed::derive(master, &format!("machine:{}", variant.name()))
}

/// One point of the training curve: a greedy validation after `updates` gradient updates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    pub updates: u64,
    pub env_steps: u64,
    /// Training time so far, validation excluded.
    pub train_seconds: f64,
    /// Mean visible targets per 1000 greedy steps over the validation worlds.
    pub visible_per_1000: f64,
    /// The oracle's on the same worlds.
    pub oracle_per_1000: f64,
    pub fails: u64,
    pub closer_per_1000: f64,
}

impl CurvePoint {
    pub fn meets_bar(&self) -> bool {
        self.fails == 0 && self.visible_per_1000 >= BAR_RATIO * self.oracle_per_1000
    }
}

/// How a training run went. Times are wall-clock and vary between runs; everything else is a
/// function of the configuration and the seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainSummary {
    /// `td3` or `dqn`: never report one as the other.
    pub agent: String,
    pub variant: EnvVariant,
    pub seed: u64,
    pub env_steps: u64,
    pub updates: u64,
    pub episodes: u64,
    pub train_fails: u64,
    pub train_visible: u64,
    pub train_seconds: f64,
    pub curve: Vec<CurvePoint>,
    /// Index into `curve` of the weights returned (when `keep_best`).
    pub chosen_point: Option<usize>,
    /// Training time at the first validation that met the quality bar.
    pub time_to_bar_s: Option<f64>,
    pub stopped_early: bool,
    /// Training attempts made (TD3 restarts an attempt that never validates at the bar).
    pub attempts: u32,
}

/// Reported to the caller's callback about every 1000 environment steps and after each
/// validation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    pub env_steps: u64,
    pub total_steps: u64,
    pub updates: u64,
    pub last_point: Option<CurvePoint>,
}

pub(crate) struct Validator {
    variant: EnvVariant,
    seeds: Vec<u64>,
    steps: u64,
    oracle: EvalStats,
    /// More validation worlds, disjoint from `seeds`, that a validation at the early-stop
    /// ratio must also pass: on 10 worlds alone a policy still trapped in a few states can
    /// score 0.99 of the oracle and 0.88 on the evaluation worlds.
    confirm_seeds: Vec<u64>,
    confirm_oracle: EvalStats,
    best: Option<(u64, u64)>,
    early_stop_ratio: f32,
    pub curve: Vec<CurvePoint>,
    pub chosen: Option<usize>,
    pub time_to_bar: Option<f64>,
}

/// Confirmation worlds per validation world.
const CONFIRM_FACTOR: u32 = 3;

pub(crate) enum Verdict {
    Continue { improved: bool },
    Stop { improved: bool },
}

impl Validator {
    pub fn new(
        variant: EnvVariant,
        seed: u64,
        runs: u32,
        steps: u64,
        early_stop_ratio: f32,
    ) -> Validator {
        let all = validation_seeds(seed, runs * (1 + CONFIRM_FACTOR));
        let (seeds, confirm_seeds) = all.split_at(runs as usize);
        let (seeds, confirm_seeds) = (seeds.to_vec(), confirm_seeds.to_vec());
        let oracle = evaluate_oracle(variant, &seeds, steps);
        let confirm_oracle = evaluate_oracle(variant, &confirm_seeds, steps);
        Validator {
            variant,
            seeds,
            steps,
            oracle,
            confirm_seeds,
            confirm_oracle,
            best: None,
            early_stop_ratio,
            curve: Vec::new(),
            chosen: None,
            time_to_bar: None,
        }
    }

    pub fn validate(
        &mut self,
        agent: &mut dyn MachineAgent,
        updates: u64,
        env_steps: u64,
        train_seconds: f64,
    ) -> (CurvePoint, Verdict) {
        let st = evaluate(agent, self.variant, &self.seeds, self.steps);
        let p = CurvePoint {
            updates,
            env_steps,
            train_seconds,
            visible_per_1000: st.visible_per_1000(),
            oracle_per_1000: self.oracle.visible_per_1000(),
            fails: st.fails,
            closer_per_1000: st.closer as f64 * 1000.0 / (st.runs as f64 * st.steps_per_run as f64),
        };
        self.curve.push(p);
        if self.time_to_bar.is_none() && p.meets_bar() {
            self.time_to_bar = Some(train_seconds);
        }
        let ratio = f64::from(self.early_stop_ratio);
        let at_ratio = |st: &EvalStats, oracle: &EvalStats| {
            st.fails == 0 && st.visible as f64 >= ratio * oracle.visible as f64
        };
        let stop = self.early_stop_ratio > 0.0
            && at_ratio(&st, &self.oracle)
            && at_ratio(
                &evaluate(agent, self.variant, &self.confirm_seeds, self.steps),
                &self.confirm_oracle,
            );
        // Fewer fails first, then more targets; ties keep the earlier weights. The confirmed
        // weights are the ones training stops with, so they are returned.
        let key = (u64::MAX - st.fails, st.visible);
        let improved = stop || self.best.is_none_or(|b| key > b);
        if improved {
            self.best = Some(key.max(self.best.unwrap_or(key)));
            self.chosen = Some(self.curve.len() - 1);
        }
        (
            p,
            if stop {
                Verdict::Stop { improved }
            } else {
                Verdict::Continue { improved }
            },
        )
    }
}

/// Wall-clock training time with the validation runs taken out.
pub(crate) struct Stopwatch {
    start: Instant,
    excluded: Duration,
}

impl Stopwatch {
    pub fn new() -> Stopwatch {
        Stopwatch {
            start: Instant::now(),
            excluded: Duration::ZERO,
        }
    }
    pub fn exclude(&mut self, d: Duration) {
        self.excluded += d;
    }
    pub fn seconds(&self) -> f64 {
        self.start
            .elapsed()
            .saturating_sub(self.excluded)
            .as_secs_f64()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::eval_seeds;
    use copilot_env::{OraclePolicy, RandomPolicy};

    #[test]
    fn early_stop_needs_the_confirmation_worlds_too() {
        let mut v = Validator::new(EnvVariant::Visible, 3, 4, 300, 0.97);
        assert_eq!((v.seeds.len(), v.confirm_seeds.len()), (4, 12));
        assert!(v.seeds.iter().all(|s| !v.confirm_seeds.contains(s)));
        assert!(eval_seeds(20).iter().all(|s| !v.confirm_seeds.contains(s)));
        let (_, verdict) = v.validate(&mut RandomPolicy::new(1), 0, 0, 0.0);
        assert!(matches!(verdict, Verdict::Continue { improved: true }));
        let (_, verdict) = v.validate(&mut OraclePolicy, 1, 1, 0.0);
        assert!(matches!(verdict, Verdict::Stop { improved: true }));
        assert_eq!(v.chosen, Some(1));
        // Only the confirmation worlds fail: the verdict is to go on.
        let mut strict = Validator::new(EnvVariant::Visible, 3, 4, 300, 0.97);
        strict.confirm_oracle.visible *= 2;
        let (_, verdict) = strict.validate(&mut OraclePolicy, 1, 1, 0.0);
        assert!(matches!(verdict, Verdict::Continue { improved: true }));
    }
}
