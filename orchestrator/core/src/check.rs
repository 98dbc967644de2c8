//! Independent checks of a recorded run: re-simulating the grid from the run's seed and its
//! executed moves ([`resimulate`]), and comparing two runs step by step ([`compare`]). Neither
//! trusts the processes that ran: the first needs only the environment's rules, the second
//! only the records.

use crate::evaluator::StepRecord;
use copilot_env::{EnvConfig, GridEnv};
use serde::Serialize;

/// What a check found: how many steps it looked at, how many differ, and the first difference.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct CheckOutcome {
    pub steps: u64,
    pub differing_steps: u64,
    /// The first differing step, in words (`None`: the runs agree).
    pub first: Option<String>,
}

impl CheckOutcome {
    pub fn agrees(&self) -> bool {
        self.differing_steps == 0 && self.first.is_none()
    }

    fn differ(&mut self, what: impl FnOnce() -> String) {
        self.differing_steps += 1;
        if self.first.is_none() {
            self.first = Some(what());
        }
    }
}

/// Replay the recorded executed moves on a fresh grid of `cfg` seeded with `env_seed` (the
/// environment process seeds its grid with `seed::derive(run_seed, "env")`), and compare every
/// recorded state and step outcome with the grid's own. The records must start at step 0 and
/// be consecutive.
pub fn resimulate(
    records: &[StepRecord],
    cfg: EnvConfig,
    env_seed: u64,
) -> Result<CheckOutcome, copilot_env::config::ConfigError> {
    let mut env = GridEnv::new(cfg, env_seed)?;
    let mut out = CheckOutcome::default();
    for (k, r) in records.iter().enumerate() {
        out.steps += 1;
        let expected = k as u64;
        let state = env.full_state();
        let info = env.step_action(r.decision.executed);
        if r.step != expected {
            out.differ(|| {
                format!(
                    "record {k} is of step {} (records must be consecutive)",
                    r.step
                )
            });
            continue;
        }
        if r.state != state {
            out.differ(|| {
                format!(
                    "step {}: recorded state {:?}, the grid's {:?}",
                    r.step, r.state, state
                )
            });
        } else if r.info != info {
            out.differ(|| {
                format!(
                    "step {}: recorded outcome {:?}, the grid's {:?}",
                    r.step, r.info, info
                )
            });
        }
    }
    Ok(out)
}

/// Compare two runs' records step by step (state, inputs, decision, outcome; timestamps are
/// not in the records).
pub fn compare(a: &[StepRecord], b: &[StepRecord]) -> CheckOutcome {
    let mut out = CheckOutcome::default();
    for (x, y) in a.iter().zip(b) {
        out.steps += 1;
        if x != y {
            out.differ(|| {
                let what = if x.state != y.state {
                    "state"
                } else if x.inputs != y.inputs {
                    "inputs"
                } else if x.decision != y.decision {
                    "decision"
                } else {
                    "outcome"
                };
                format!("step {}: the {what} differs", x.step)
            });
        }
    }
    if a.len() != b.len() {
        let (n, m) = (a.len(), b.len());
        out.differ(|| format!("{n} steps vs {m}"));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evaluator::{EvalConfig, Evaluator};
    use crate::scheme::Scheme;
    use copilot_env::{EnvVariant, OraclePolicy, WallBlocker};
    use copilot_protocol::agent::{HumanAgent, HumanOutput};
    use copilot_protocol::geometry::{shortest_path_move, FullState, Move};

    struct Perfect;
    impl HumanAgent for Perfect {
        fn act(&mut self, _step: u64, s: &FullState) -> HumanOutput {
            let m = shortest_path_move(s.obs.player, s.human_goal()).unwrap_or(Move::Left);
            let mut p = [0.0; 4];
            p[m.index()] = 1.0;
            HumanOutput {
                a_fc: m,
                a_bp: m,
                p_fc: p,
                p_bp: p,
                gives_input: s.invisible.is_some(),
                intent: m,
            }
        }
    }

    fn run(seed: u64) -> Vec<StepRecord> {
        let cfg = EvalConfig {
            scheme: Scheme::CoFb,
            steps: 400,
            env: EnvConfig::new(EnvVariant::Invisible),
            env_seed: seed,
            tree: crate::decision_tree::TreeConfig::default(),
        };
        let (mut h, mut t, mut b) = (Perfect, OraclePolicy, WallBlocker);
        Evaluator::new(cfg, &mut h, &mut t, &mut b)
            .run()
            .unwrap()
            .records
    }

    #[test]
    fn a_true_record_resimulates_and_a_forged_one_does_not() {
        let recs = run(9);
        let cfg = EnvConfig::new(EnvVariant::Invisible);
        let ok = resimulate(&recs, cfg.clone(), 9).unwrap();
        assert!(ok.agrees(), "{ok:?}");
        assert_eq!(ok.steps, 400);
        // Another seed: another grid.
        assert!(!resimulate(&recs, cfg.clone(), 10).unwrap().agrees());
        // One outcome changed (a reward) is found at its step.
        let mut forged = recs.clone();
        forged[123].info.reward += 1.0;
        let bad = resimulate(&forged, cfg, 9).unwrap();
        assert_eq!(bad.differing_steps, 1);
        assert!(bad.first.unwrap().starts_with("step 123: recorded outcome"));
    }

    #[test]
    fn runs_are_compared_step_by_step() {
        let (a, b) = (run(9), run(9));
        assert!(compare(&a, &b).agrees());
        let mut c = b.clone();
        c[50].decision.vetoed = !c[50].decision.vetoed;
        let d = compare(&a, &c);
        assert_eq!(d.differing_steps, 1);
        assert_eq!(d.first.as_deref(), Some("step 50: the decision differs"));
        let e = compare(&a, &b[..399]);
        assert_eq!(e.differing_steps, 1);
        assert_eq!(e.first.as_deref(), Some("400 steps vs 399"));
    }
}
