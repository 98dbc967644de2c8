//! Reference agents: the shortest-path oracle, a uniformly random policy and the exact
//! wall blocker. They are the yardsticks for the learned agents and the test doubles of the
//! evaluator.

use copilot_protocol::agent::{BlockerAgent, BlockerOutput, MachineAgent, MachineOutput};
use copilot_protocol::geometry::{shortest_path_move, FullState, Move, Observation};
use copilot_protocol::seed::ChaCha8Rng;
use rand::Rng;

fn one_hot(m: Move) -> [f32; 4] {
    let mut p = [0.0; 4];
    p[m.index()] = 1.0;
    p
}

/// The shortest-path policy towards the visible target. Through [`OraclePolicy::act_full`] it
/// goes for the invisible target instead when it is allowed to see one.
#[derive(Debug, Clone, Copy, Default)]
pub struct OraclePolicy;

impl OraclePolicy {
    pub fn decide(obs: &Observation) -> Move {
        // The target never coincides with the player, so a move always exists; Left is a
        // harmless answer for a malformed observation.
        shortest_path_move(obs.player, obs.target).unwrap_or(Move::Left)
    }

    /// The oracle that sees everything: the invisible target when present.
    pub fn decide_full(state: &FullState) -> Move {
        shortest_path_move(state.obs.player, state.human_goal()).unwrap_or(Move::Left)
    }
}

impl MachineAgent for OraclePolicy {
    fn act(&mut self, obs: &Observation) -> MachineOutput {
        let m = OraclePolicy::decide(obs);
        MachineOutput {
            action: m,
            proto: one_hot(m),
        }
    }
    fn name(&self) -> &str {
        "oracle"
    }
}

/// Uniformly random moves from a seeded stream.
#[derive(Debug, Clone)]
pub struct RandomPolicy {
    rng: ChaCha8Rng,
}

impl RandomPolicy {
    pub fn new(seed: u64) -> RandomPolicy {
        RandomPolicy {
            rng: copilot_protocol::seed::rng(seed),
        }
    }

    /// The policy of one step: its move depends on the seed and the step alone (what a role
    /// process needs, so that a restarted one answers as the first would have).
    pub fn at_step(seed: u64, step: u64) -> RandomPolicy {
        RandomPolicy {
            rng: copilot_protocol::seed::at_step(seed, step),
        }
    }
}

impl MachineAgent for RandomPolicy {
    fn act(&mut self, _obs: &Observation) -> MachineOutput {
        let m = Move::ALL[self.rng.random_range(0..4)];
        MachineOutput {
            action: m,
            proto: one_hot(m),
        }
    }
    fn name(&self) -> &str {
        "random"
    }
}

/// The exact blocker: a move is risky iff it crosses the boundary.
#[derive(Debug, Clone, Copy, Default)]
pub struct WallBlocker;

impl BlockerAgent for WallBlocker {
    fn assess(&mut self, obs: &Observation) -> BlockerOutput {
        let mut risk = [0.0; 4];
        for m in Move::ALL {
            if obs.is_wall_move(m) {
                risk[m.index()] = 1.0;
            }
        }
        BlockerOutput::from_risk(risk, 0.5)
    }
    fn name(&self) -> &str {
        "wall"
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{EnvConfig, EnvVariant, GridEnv};

    /// Expected Manhattan distance between the spawn-independent uniform target and a player
    /// that is itself at the previous (uniform) target: for two independent uniform cells on
    /// 0..n, E|dx| = (n^2 - 1) / (3n); conditioning on "different cells" divides by 1 - 1/n^2.
    fn expected_distance(n: f64) -> f64 {
        2.0 * (n * n - 1.0) / (3.0 * n) / (1.0 - 1.0 / (n * n))
    }

    #[test]
    fn oracle_reaches_the_rate_the_geometry_predicts() {
        let steps = 1000u32;
        let seeds = 20u64;
        let mut hits = 0u32;
        let mut closer = 0u32;
        for seed in 0..seeds {
            let mut env = GridEnv::new(EnvConfig::new(EnvVariant::Visible), seed).unwrap();
            let mut oracle = OraclePolicy;
            for _ in 0..steps {
                let out = oracle.act(&env.observation());
                let info = env.step(out.action);
                assert!(!info.fail);
                hits += u32::from(info.visible_hit);
                closer += u32::from(info.closer);
            }
        }
        let per_1000 = f64::from(hits) / seeds as f64 * 1000.0 / f64::from(steps);
        let predicted = 1000.0 / expected_distance(16.0);
        // The per-target distance has sd ~ 5 cells; over ~1880 targets the mean rate is known to
        // within about 1%: allow 4%.
        assert!(
            (per_1000 - predicted).abs() / predicted < 0.04,
            "{per_1000} vs {predicted}"
        );
        // Every oracle move gets closer.
        assert_eq!(closer, steps * seeds as u32);
    }

    #[test]
    fn oracle_goes_for_the_invisible_target_when_it_sees_one() {
        let mut env = GridEnv::new(EnvConfig::new(EnvVariant::Invisible), 4).unwrap();
        let mut inv = 0;
        for _ in 0..20_000 {
            let m = OraclePolicy::decide_full(&env.full_state());
            let info = env.step(m);
            assert!(!info.fail);
            inv += u32::from(info.invisible_hit);
        }
        assert!(inv > 50, "{inv}");
    }

    #[test]
    fn wall_blocker_flags_exactly_the_wall_moves() {
        let mut b = WallBlocker;
        for x in 0..16 {
            for y in 0..16 {
                let obs = Observation {
                    player: copilot_protocol::Pos::new(x, y),
                    target: copilot_protocol::Pos::new(0, 0),
                    size: 16,
                };
                let out = b.assess(&obs);
                for m in Move::ALL {
                    assert_eq!(out.is_risky(m), obs.is_wall_move(m));
                }
            }
        }
    }
}
