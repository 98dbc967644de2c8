//! Greedy evaluation of a policy in the TD3 role against the shortest-path oracle, on fixed
//! environment seeds: the quality bar of the agent and the points of its training curve.

use copilot_env::{EnvConfig, EnvVariant, GridEnv, OraclePolicy};
use copilot_protocol::agent::MachineAgent;
use serde::{Deserialize, Serialize};

/// Master seed of the evaluation environments (fixed, so every agent meets the same worlds).
pub const EVAL_MASTER_SEED: u64 = 0x000E_7A15_EED5;

/// Fraction of the oracle's visible targets the quality bar asks for.
pub const BAR_RATIO: f64 = 0.9;

/// Totals over every run of an evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct EvalStats {
    pub runs: u32,
    pub steps_per_run: u64,
    pub visible: u64,
    pub invisible: u64,
    pub fails: u64,
    pub closer: u64,
}

impl EvalStats {
    /// Mean visible targets per 1000 steps.
    pub fn visible_per_1000(&self) -> f64 {
        let steps = self.runs as f64 * self.steps_per_run as f64;
        if steps == 0.0 {
            0.0
        } else {
            self.visible as f64 * 1000.0 / steps
        }
    }
}

/// The environment seeds of the standard evaluation (`n` runs).
pub fn eval_seeds(n: u32) -> Vec<u64> {
    (0..n)
        .map(|i| copilot_protocol::seed::derive_index(EVAL_MASTER_SEED, "eval-env", u64::from(i)))
        .collect()
}

/// Validation seeds for a training run: derived from the training seed, disjoint in practice
/// from [`eval_seeds`].
pub fn validation_seeds(train_seed: u64, n: u32) -> Vec<u64> {
    (0..n)
        .map(|i| copilot_protocol::seed::derive_index(train_seed, "validation-env", u64::from(i)))
        .collect()
}

/// Run `agent` greedily for `steps` steps in each world.
pub fn evaluate(
    agent: &mut dyn MachineAgent,
    variant: EnvVariant,
    seeds: &[u64],
    steps: u64,
) -> EvalStats {
    let mut st = EvalStats {
        runs: seeds.len() as u32,
        steps_per_run: steps,
        ..EvalStats::default()
    };
    for &seed in seeds {
        // The default configuration always validates.
        let Ok(mut env) = GridEnv::new(EnvConfig::new(variant), seed) else {
            continue;
        };
        for _ in 0..steps {
            let out = agent.act(&env.observation());
            let info = env.step(out.action);
            st.visible += u64::from(info.visible_hit);
            st.invisible += u64::from(info.invisible_hit);
            st.fails += u64::from(info.fail);
            st.closer += u64::from(info.closer);
        }
    }
    st
}

/// The oracle on the same worlds.
pub fn evaluate_oracle(variant: EnvVariant, seeds: &[u64], steps: u64) -> EvalStats {
    evaluate(&mut OraclePolicy, variant, seeds, steps)
}

/// An agent's evaluation next to the oracle's and the verdict of the quality bar.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Comparison {
    pub agent: EvalStats,
    pub oracle: EvalStats,
    /// `agent.visible / oracle.visible`.
    pub ratio: f64,
    /// At least [`BAR_RATIO`] of the oracle's targets and no fail.
    pub meets_bar: bool,
}

impl Comparison {
    pub fn new(agent: EvalStats, oracle: EvalStats) -> Comparison {
        Comparison::with_ratio(agent, oracle, BAR_RATIO)
    }

    pub fn with_ratio(agent: EvalStats, oracle: EvalStats, bar: f64) -> Comparison {
        let ratio = if oracle.visible == 0 {
            0.0
        } else {
            agent.visible as f64 / oracle.visible as f64
        };
        Comparison {
            agent,
            oracle,
            ratio,
            meets_bar: agent.fails == 0 && ratio >= bar,
        }
    }
}

/// The standard evaluation: `runs` worlds x `steps` steps against the oracle.
pub fn compare_with_oracle(
    agent: &mut dyn MachineAgent,
    variant: EnvVariant,
    runs: u32,
    steps: u64,
) -> Comparison {
    let seeds = eval_seeds(runs);
    Comparison::new(
        evaluate(agent, variant, &seeds, steps),
        evaluate_oracle(variant, &seeds, steps),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use copilot_env::RandomPolicy;

    #[test]
    fn oracle_meets_the_bar_and_random_does_not() {
        let c = compare_with_oracle(&mut OraclePolicy, EnvVariant::Visible, 3, 500);
        assert!(c.meets_bar && c.ratio == 1.0);
        assert!(c.oracle.visible > 100);
        let r = compare_with_oracle(&mut RandomPolicy::new(1), EnvVariant::Visible, 3, 500);
        assert!(!r.meets_bar && r.agent.fails > 0);
        assert_ne!(eval_seeds(2), validation_seeds(EVAL_MASTER_SEED, 2));
    }
}
