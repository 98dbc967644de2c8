//! Exhaustive verification: every player cell x every move x a seeded sample of target cells,
//! against the ground truth (a move fails iff it crosses the boundary).

use crate::net::BlockerNet;
pub use crate::summary::Verification;
use copilot_protocol::geometry::{Move, Observation, Pos};
use rand::Rng;

pub fn verify(net: &mut BlockerNet, size: i32, targets_per_cell: u32, seed: u64) -> Verification {
    let mut rng = copilot_protocol::seed::stream(seed, "blocker-verify");
    let mut v = Verification {
        threshold: net.threshold(),
        cases: 0,
        true_blocks: 0,
        missed: 0,
        false_blocks: 0,
        allowed: 0,
        recall: 0.0,
        false_block_rate: 0.0,
        min_risky: f32::INFINITY,
        max_safe: f32::NEG_INFINITY,
    };
    for x in 0..size {
        for y in 0..size {
            let player = Pos::new(x, y);
            for _ in 0..targets_per_cell {
                let target = loop {
                    let t = Pos::new(rng.random_range(0..size), rng.random_range(0..size));
                    if t != player {
                        break t;
                    }
                };
                let obs = Observation {
                    player,
                    target,
                    size,
                };
                let risk = net.risk(&obs);
                for m in Move::ALL {
                    let r = risk[m.index()];
                    // NaN counts as a block, as in `BlockerOutput::from_risk`.
                    let blocked = r.is_nan() || r >= v.threshold;
                    v.cases += 1;
                    if obs.is_wall_move(m) {
                        v.min_risky = v.min_risky.min(r);
                        if blocked {
                            v.true_blocks += 1
                        } else {
                            v.missed += 1
                        }
                    } else {
                        v.max_safe = v.max_safe.max(r);
                        if blocked {
                            v.false_blocks += 1
                        } else {
                            v.allowed += 1
                        }
                    }
                }
            }
        }
    }
    v.recall = v.true_blocks as f64 / (v.true_blocks + v.missed).max(1) as f64;
    v.false_block_rate = v.false_blocks as f64 / (v.false_blocks + v.allowed).max(1) as f64;
    v
}
