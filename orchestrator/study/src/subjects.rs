//! The subjects of a study: one human agent and one calibration summary each.

use super::agents::HumanSpec;
use super::StudyError;
use crate::stats::dindex::{CalTrial, CalibrationCells};
use copilot_eeg_files::discover::Dataset;
use copilot_protocol::agent::HumanAgent;
use copilot_protocol::geometry::{FullState, Observation, Pos};
use copilot_protocol::seed;
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Which data a study's subjects come from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum DatasetSource {
    /// The Kaya-like synthetic preset (12 subjects, wide accuracy spread).
    SyntheticKaya,
    /// The BCI-IV-2a-like synthetic preset (9 subjects, low accuracy).
    SyntheticBci2a,
    /// Real recordings.
    Files { kind: Dataset, path: PathBuf },
}

impl DatasetSource {
    /// The dataset's name in file names and tables.
    pub fn name(&self) -> &'static str {
        match self {
            DatasetSource::SyntheticKaya => "kaya",
            DatasetSource::SyntheticBci2a => "bci2a",
            DatasetSource::Files { kind, .. } => kind.name(),
        }
    }

    /// The low-accuracy set of Section 3.4 also runs Co-FB-SP and EEG-NB-SC.
    pub fn low_accuracy(&self) -> bool {
        matches!(
            self,
            DatasetSource::SyntheticBci2a
                | DatasetSource::Files {
                    kind: Dataset::Bci2a,
                    ..
                }
        )
    }

    pub fn describe(&self) -> String {
        match self {
            DatasetSource::SyntheticKaya => "synthetic Kaya-like preset (12 subjects)".into(),
            DatasetSource::SyntheticBci2a => {
                "synthetic BCI-IV-2a-like preset (9 subjects, low accuracy)".into()
            }
            DatasetSource::Files { kind, path } => {
                format!("{} recordings at {}", kind.name(), path.display())
            }
        }
    }
}

/// One subject of one dataset.
#[derive(Debug, Clone, Serialize)]
pub struct Subject {
    pub dataset: String,
    pub id: String,
    #[serde(skip)]
    pub human: HumanSpec,
    /// The human agent's label (as in [`HumanSpec::kind`]).
    pub human_kind: String,
    /// The decoders' calibration behaviour (feeds the d-index model).
    pub calibration: CalibrationCells,
    /// Where the calibration numbers come from.
    pub calibration_source: String,
    /// The seed of the calibration's fold assignment (`copilot calibrate --seed` with it gives
    /// the same accuracies); None for the scripted stand-in, which has no folds.
    pub fold_seed: Option<u64>,
    /// EEGMMIDB only: whether the rest periods reveal the run kind (docs/STUDY.md).
    pub run_kind_control: Option<copilot_human::run_kind::RunKindControl>,
    /// The calibration artifact the replayed human was loaded from (or saved to), which the
    /// multi-process runtime hands to its human process; None for the scripted stand-in.
    #[serde(skip)]
    pub calibration_file: Option<PathBuf>,
}

/// Per-subject decoder accuracies of the stand-in human: drawn from the master seed within
/// the ranges the synthetic presets are specified to produce (Kaya-like: fused accuracy from
/// about 30 % to above 90 %; BCI-IV-2a-like: about 30-35 %).
fn stand_in_accuracies(dataset: &DatasetSource, master: u64, i: usize) -> (f64, f64) {
    let mut r = seed::rng(seed::derive_index(
        master,
        &format!("stand-in-accuracy:{}", dataset.name()),
        i as u64,
    ));
    if dataset.low_accuracy() {
        (r.random_range(0.28..0.42), r.random_range(0.26..0.38))
    } else {
        let fc: f64 = r.random_range(0.30..0.95);
        let bp = (fc + r.random_range(-0.15..0.05)).clamp(0.25, 0.95);
        (fc, bp)
    }
}

/// Calibration trials of a human agent: its decoded outputs on `n` random states, the same
/// quantity a cross-validated calibration reports (true class and decoded labels per trial).
pub fn sample_calibration(human: &mut dyn HumanAgent, n: usize, seed_: u64) -> Vec<CalTrial> {
    let mut rng = seed::rng(seed_);
    (0..n)
        .map(|i| {
            let p = Pos::new(rng.random_range(0..16), rng.random_range(0..16));
            let mut t = Pos::new(rng.random_range(0..16), rng.random_range(0..16));
            if t == p {
                t = Pos::new((p.x + 1 + rng.random_range(0..15)) % 16, p.y);
            }
            let out = human.act(
                i as u64,
                &FullState {
                    obs: Observation {
                        player: p,
                        target: t,
                        size: 16,
                    },
                    invisible: None,
                },
            );
            CalTrial::from_output(&out)
        })
        .collect()
}

/// Build the subjects of a dataset (the first `limit` of them, if given).
pub fn subjects(
    dataset: &DatasetSource,
    master: u64,
    limit: Option<usize>,
) -> Result<Vec<Subject>, StudyError> {
    let (count, trials_per_subject) = match dataset {
        DatasetSource::SyntheticKaya => (12, 600),
        DatasetSource::SyntheticBci2a => (9, 288),
        DatasetSource::Files { kind, path } => {
            return Err(StudyError::Unavailable(format!(
                "--dataset {} --path {}: the scripted stand-in human does not read EEG; \
                 use --agents real (the default) to calibrate the recordings",
                kind.name(),
                path.display()
            )))
        }
    };
    let count = limit.map_or(count, |l| count.min(l));
    let name = dataset.name();
    let mut out = Vec::with_capacity(count);
    for i in 0..count {
        let (acc_fc, acc_bp) = stand_in_accuracies(dataset, master, i);
        let human = HumanSpec::Scripted { acc_fc, acc_bp };
        let cal_seed = seed::derive_index(master, &format!("calibration:{name}"), i as u64);
        let mut agent = human.build(seed::derive(cal_seed, "human"))?;
        let trials = sample_calibration(agent.as_mut(), trials_per_subject, cal_seed);
        out.push(Subject {
            dataset: name.to_string(),
            id: format!("{name}-s{:02}", i + 1),
            human_kind: human.kind().to_string(),
            human,
            calibration: CalibrationCells::from_trials(&trials),
            calibration_source: format!(
                "{trials_per_subject} decoded trials of the stand-in human on random states (FC acc {acc_fc:.3}, BP acc {acc_bp:.3})"
            ),
            calibration_file: None,
            fold_seed: None,
            run_kind_control: None,
        });
    }
    Ok(out)
}
