//! A simulated human with a fixed-accuracy decoder: no EEG needed. It intends the shortest-path
//! move towards the target it sees (the invisible one when present), and each of its two
//! decoders reports that intent with a given probability, otherwise a uniformly drawn wrong move.

use copilot_protocol::agent::{HumanAgent, HumanOutput};
use copilot_protocol::geometry::{shortest_path_move, FullState, Move};
use copilot_protocol::seed::ChaCha8Rng;
use rand::Rng;

#[derive(Debug, Clone)]
pub struct ScriptedHuman {
    acc_fc: f64,
    acc_bp: f64,
    seed: u64,
}

impl ScriptedHuman {
    /// `acc_fc`, `acc_bp`: probability that each decoder reports the intended move; values are
    /// clamped to `[0, 1]`.
    pub fn new(acc_fc: f64, acc_bp: f64, seed: u64) -> ScriptedHuman {
        ScriptedHuman {
            acc_fc: acc_fc.clamp(0.0, 1.0),
            acc_bp: acc_bp.clamp(0.0, 1.0),
            seed,
        }
    }

    fn decode(rng: &mut ChaCha8Rng, intent: Move, acc: f64) -> (Move, [f32; 4]) {
        let label = if rng.random_bool(acc) {
            intent
        } else {
            let k = rng.random_range(0..3);
            Move::ALL
                .into_iter()
                .filter(|m| *m != intent)
                .nth(k)
                .unwrap_or(intent)
        };
        // A posterior whose argmax is the decoded label: the winner takes 50-90% of the mass and
        // the rest is split at random among the others, so each of them gets less than half.
        let top: f32 = rng.random_range(0.5..0.9);
        let mut rest = [0f32; 3];
        for r in rest.iter_mut() {
            *r = rng.random_range(0.05..1.0);
        }
        let sum: f32 = rest.iter().sum();
        let mut p = [0f32; 4];
        let mut k = 0;
        for m in Move::ALL {
            if m == label {
                p[m.index()] = top;
            } else {
                p[m.index()] = (1.0 - top) * rest[k] / sum;
                k += 1;
            }
        }
        (label, p)
    }
}

impl HumanAgent for ScriptedHuman {
    fn act(&mut self, step: u64, state: &FullState) -> HumanOutput {
        let intent = shortest_path_move(state.obs.player, state.human_goal()).unwrap_or(Move::Left);
        let mut rng = copilot_protocol::seed::at_step(self.seed, step);
        let (a_fc, p_fc) = Self::decode(&mut rng, intent, self.acc_fc);
        let (a_bp, p_bp) = Self::decode(&mut rng, intent, self.acc_bp);
        HumanOutput {
            a_fc,
            a_bp,
            p_fc,
            p_bp,
            gives_input: state.invisible.is_some(),
            intent,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use copilot_protocol::geometry::{Observation, Pos};

    fn state() -> FullState {
        FullState {
            obs: Observation {
                player: Pos::new(8, 8),
                target: Pos::new(12, 9),
                size: 16,
            },
            invisible: None,
        }
    }

    #[test]
    fn accuracy_matches_and_posteriors_are_valid() {
        let mut h = ScriptedHuman::new(0.7, 0.5, 3);
        let n = 20_000u64;
        let (mut fc, mut bp) = (0, 0);
        for step in 0..n {
            let out = h.act(step, &state());
            assert_eq!(out.intent, Move::Right);
            fc += usize::from(out.a_fc == out.intent);
            bp += usize::from(out.a_bp == out.intent);
            for p in [out.p_fc, out.p_bp] {
                let s: f32 = p.iter().sum();
                assert!((s - 1.0).abs() < 1e-5);
            }
            assert_eq!(Move::argmax(&out.p_fc), out.a_fc);
            assert_eq!(Move::argmax(&out.p_bp), out.a_bp);
            assert!(!out.gives_input);
        }
        let (fc, bp) = (fc as f64 / n as f64, bp as f64 / n as f64);
        assert!((fc - 0.7).abs() < 0.02, "{fc}");
        assert!((bp - 0.5).abs() < 0.02, "{bp}");
    }

    #[test]
    fn goes_for_the_invisible_target_and_signals_input() {
        let mut s = state();
        s.invisible = Some(Pos::new(8, 2));
        let mut h = ScriptedHuman::new(1.0, 1.0, 0);
        let out = h.act(0, &s);
        assert_eq!(out.intent, Move::Up);
        assert_eq!(out.a_fc, Move::Up);
        assert!(out.gives_input);
    }

    #[test]
    fn a_steps_answer_does_not_depend_on_the_steps_before_it() {
        let mut first = ScriptedHuman::new(0.6, 0.6, 9);
        let answers: Vec<HumanOutput> = (0..50).map(|k| first.act(k, &state())).collect();
        // A fresh agent (a restart) asked from step 30 on, and one asked step 30 twice.
        let mut restarted = ScriptedHuman::new(0.6, 0.6, 9);
        for k in 30..50 {
            assert_eq!(restarted.act(k, &state()), answers[k as usize]);
        }
        let mut twice = ScriptedHuman::new(0.6, 0.6, 9);
        assert_eq!(twice.act(30, &state()), twice.act(30, &state()));
        // Answers still vary from step to step.
        assert!(answers.windows(2).any(|w| w[0] != w[1]));
    }
}
