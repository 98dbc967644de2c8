//! The in-process evaluator: one scheme, N steps, the environment and three agents behind
//! traits, seeded and deterministic. The multi-process runtime makes exactly the same calls in
//! the same order through frames, so both produce identical [`StepRecord`]s.

use crate::decision_tree::{decide, Decision, StepInputs, TreeConfig};
use crate::metrics::Metrics;
use crate::scheme::Scheme;
use copilot_env::{EnvConfig, GridEnv, StepInfo};
use copilot_protocol::agent::{BlockerAgent, HumanAgent, MachineAgent};
use copilot_protocol::geometry::FullState;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalConfig {
    pub scheme: Scheme,
    pub env: EnvConfig,
    pub steps: u64,
    /// Seed of the environment's stream.
    pub env_seed: u64,
    pub tree: TreeConfig,
}

/// Everything that happened in one step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    pub step: u64,
    /// The state the agents answered.
    pub state: FullState,
    pub inputs: StepInputs,
    pub decision: Decision,
    /// What the environment reported for the executed move.
    pub info: StepInfo,
}

/// What an in-process evaluation produced: every step, and the scheme's figures over them.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    pub records: Vec<StepRecord>,
    pub metrics: Metrics,
}

pub struct Evaluator<'a> {
    cfg: EvalConfig,
    pub human: &'a mut dyn HumanAgent,
    pub td3: &'a mut dyn MachineAgent,
    pub blocker: &'a mut dyn BlockerAgent,
}

impl<'a> Evaluator<'a> {
    pub fn new(
        cfg: EvalConfig,
        human: &'a mut dyn HumanAgent,
        td3: &'a mut dyn MachineAgent,
        blocker: &'a mut dyn BlockerAgent,
    ) -> Evaluator<'a> {
        Evaluator {
            cfg,
            human,
            td3,
            blocker,
        }
    }

    pub fn run(&mut self) -> Result<Evaluation, copilot_env::config::ConfigError> {
        let mut env = GridEnv::new(self.cfg.env.clone(), self.cfg.env_seed)?;
        let mut records = Vec::with_capacity(usize::try_from(self.cfg.steps).unwrap_or(0));
        let mut metrics = Metrics::default();
        for step in 0..self.cfg.steps {
            let state = env.full_state();
            // Every agent answers every step, whatever the scheme needs, as the multi-process
            // runtime's agents do; the human draws from its stream of `step`
            // (HumanAgent's contract), so schemes are paired comparisons.
            let inputs = StepInputs {
                human: Some(self.human.act(step, &state)),
                td3: Some(self.td3.act(&state.obs)),
                blocker: Some(self.blocker.assess(&state.obs)),
            };
            let decision = decide(self.cfg.scheme, &self.cfg.tree, &inputs);
            let info = apply(&mut env, &decision);
            metrics.add(&decision, &info);
            records.push(StepRecord {
                step,
                state,
                inputs,
                decision,
                info,
            });
        }
        Ok(Evaluation { records, metrics })
    }
}

/// Execute a decision in the environment (a halt is a step in which nothing moves).
pub fn apply(env: &mut GridEnv, d: &Decision) -> StepInfo {
    env.step_action(d.executed)
}
