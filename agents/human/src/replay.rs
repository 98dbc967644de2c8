//! The EEG-driven human agent: it replays a subject's calibration, so the decoded commands
//! carry that subject's real confusion structure and posterior shapes.
//!
//! Each step it intends the shortest-path move towards the target it sees (the invisible one
//! when present), draws with its seeded RNG one calibration trial whose true class is that
//! move, and reports that trial's out-of-fold `a_fc`, `a_bp` and posteriors.
//!
//! # Mapping
//!
//! Class index == [`Move`] index (Left 0, Right 1, Up 2, Down 3). Per dataset:
//!
//! | dataset | Left (0) | Right (1) | Up (2) | Down (3) |
//! |---|---|---|---|---|
//! | synthetic `kaya` | left hand | right hand | left leg | right leg |
//! | synthetic `bci2a` | left hand | right hand | tongue | feet |
//! | Kaya 2018 HaLT | left hand (marker 1) | right hand (2) | left leg (4) | right leg (6) |
//! | BCI IV 2a | left hand (769) | right hand (770) | tongue (772) | feet (771) |
//! | EEGMMIDB | left fist (runs 4/8/12 T1) | right fist (4/8/12 T2) | both fists (6/10/14 T1) | both feet (6/10/14 T2) |
//!
//! Why: the hands give the best-separated pair (lateralised mu/beta desynchronisation over C4
//! and C3), so they drive the horizontal axis, the one the grid uses most; the feet (or right
//! leg) drive Down, and the remaining class drives Up. The two leg classes of Kaya are barely
//! separable, so Up/Down errors dominate there, as in the paper.

use copilot_decoder::calibration::{Calibration, TrialOutput};
use copilot_decoder::DecoderError;
use copilot_protocol::agent::{HumanAgent, HumanOutput};
use copilot_protocol::geometry::{shortest_path_move, FullState, Move};
use copilot_protocol::seed;
use rand::Rng;

/// Which calibration trial the human "performs" at a step: one of the intended class, drawn
/// from the step's own seeded stream, so any process asked about a step draws the same trial.
/// The replayed human and the EEG source draw through this one function.
#[derive(Debug, Clone)]
pub struct TrialDraw {
    /// Trial indices per class (= move index).
    by_class: [Vec<usize>; 4],
    seed: u64,
}

impl TrialDraw {
    /// Fails when the labels have no trial of some class: every move must be expressible.
    pub fn new(labels: &[u8], seed_: u64) -> Result<TrialDraw, DecoderError> {
        let mut by_class: [Vec<usize>; 4] = Default::default();
        for (i, &l) in labels.iter().enumerate() {
            match by_class.get_mut(l as usize) {
                Some(v) => v.push(i),
                None => {
                    return Err(DecoderError::BadTrials {
                        what: "calibration".into(),
                        detail: format!("trial {i} has class {l} outside 0..4"),
                    })
                }
            }
        }
        if let Some(m) = Move::ALL.iter().find(|m| by_class[m.index()].is_empty()) {
            return Err(DecoderError::BadTrials {
                what: "calibration".into(),
                detail: format!(
                    "no trial of class {} (move {m}); the replayed human needs all four classes",
                    m.index()
                ),
            });
        }
        Ok(TrialDraw {
            by_class,
            seed: seed_,
        })
    }

    /// The trial performed at `step` when the human intends `intent`.
    pub fn pick(&self, step: u64, intent: Move) -> usize {
        let pool = &self.by_class[intent.index()];
        let mut rng = seed::at_step(self.seed, step);
        pool[rng.random_range(0..pool.len())]
    }
}

/// The move the simulated human intends in `state`: the shortest path towards the target it
/// sees (the invisible one when present).
pub fn intent(state: &FullState) -> Move {
    shortest_path_move(state.obs.player, state.human_goal()).unwrap_or(Move::Left)
}

#[derive(Debug, Clone)]
pub struct ReplayHuman {
    trials: Vec<TrialOutput>,
    draw: TrialDraw,
}

impl ReplayHuman {
    /// Fails when the calibration has no trial of some class: every move must be expressible.
    pub fn new(cal: &Calibration, seed_: u64) -> Result<ReplayHuman, DecoderError> {
        let labels: Vec<u8> = cal.trials.iter().map(|t| t.label).collect();
        Ok(ReplayHuman {
            trials: cal.trials.clone(),
            draw: TrialDraw::new(&labels, seed_)?,
        })
    }
}

pub(crate) fn to_move(i: u8) -> Move {
    Move::from_index(i as usize).unwrap_or(Move::Left)
}

impl HumanAgent for ReplayHuman {
    fn act(&mut self, step: u64, state: &FullState) -> HumanOutput {
        let intent = intent(state);
        let t = self.trials[self.draw.pick(step, intent)];
        HumanOutput {
            a_fc: to_move(t.a_fc),
            a_bp: to_move(t.a_bp),
            p_fc: t.p_fc,
            p_bp: t.p_bp,
            gives_input: state.invisible.is_some(),
            intent,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use copilot_decoder::calibration::{AccuracySummary, Provenance};
    use copilot_decoder::cv::DecoderConfig;
    use copilot_decoder::model::{DecoderModels, FeatureModels, StoredLda};
    use copilot_decoder::scale::Standardiser;
    use copilot_protocol::geometry::{Observation, Pos};

    /// Models of no features (for tests of code that never decodes).
    fn empty_models() -> DecoderModels {
        let lda = StoredLda {
            classes: vec![0, 1, 2, 3],
            center: vec![],
            coef: vec![],
            bias: vec![0.0; 4],
        };
        let f = FeatureModels {
            scale: Standardiser {
                mean: vec![],
                sd: vec![],
            },
            folds: vec![Some(lda.clone())],
            all: lda,
        };
        DecoderModels {
            fc: f.clone(),
            bp: f,
        }
    }

    fn cal(labels: &[u8]) -> Calibration {
        let trials = labels
            .iter()
            .enumerate()
            .map(|(i, &l)| {
                // Trials of one class decode to different moves so draws are traceable.
                let a = ((l as usize + i / 4) % 4) as u8;
                let mut p = [0.1f32; 4];
                p[a as usize] = 0.7;
                TrialOutput {
                    label: l,
                    fold: 0,
                    a_fc: a,
                    a_bp: a,
                    a_pp: a,
                    p_fc: p,
                    p_bp: p,
                }
            })
            .collect();
        Calibration {
            provenance: Provenance::default(),
            seed: 0,
            channels: vec![],
            fs: 1.0,
            n_samples: 1,
            software_version: String::new(),
            decoder: DecoderConfig::default(),
            trials,
            summary: AccuracySummary {
                n_trials: labels.len(),
                trials_per_class: [0; 4],
                fc: 0.0,
                bp: 0.0,
                fused: 0.0,
            },
            models: empty_models(),
        }
    }

    #[test]
    fn replays_trials_of_the_intended_class_deterministically() {
        let labels: Vec<u8> = (0..40).map(|i| (i % 4) as u8).collect();
        let c = cal(&labels);
        let state = FullState {
            obs: Observation {
                player: Pos::new(5, 5),
                target: Pos::new(5, 1),
                size: 16,
            },
            invisible: Some(Pos::new(9, 5)),
        };
        let mut h = ReplayHuman::new(&c, 3).unwrap();
        let mut h2 = ReplayHuman::new(&c, 3).unwrap();
        let mut seen = std::collections::HashSet::new();
        for step in 0..200 {
            let o = h.act(step, &state);
            assert_eq!(o, h2.act(step, &state));
            // A fresh process asked this step alone answers the same.
            assert_eq!(o, ReplayHuman::new(&c, 3).unwrap().act(step, &state));
            assert_eq!(o.intent, Move::Right);
            assert!(o.gives_input);
            // The output is one of the Right-class trials' stored outputs.
            let t = c
                .trials
                .iter()
                .find(|t| t.label == 1 && to_move(t.a_fc) == o.a_fc && t.p_fc == o.p_fc);
            assert!(t.is_some());
            seen.insert(o.a_fc);
        }
        assert!(seen.len() > 1, "draws vary across the class's trials");
    }

    #[test]
    fn a_missing_class_is_an_error() {
        let e = ReplayHuman::new(&cal(&[0, 1, 3, 0]), 0).unwrap_err();
        assert!(e.to_string().contains("move up"), "{e}");
    }
}
