//! The real agents of the study: EEG subjects calibrated with the human crate's 10-fold
//! decoder (synthetic presets or recordings), and TD3 (or the DQN control) plus the learned
//! blocker trained once per environment variant. Every artifact is cached under the cache
//! directory, keyed by everything that determines it, so a second run skips the work.

use super::agents::{BlockerSpec, HumanSpec, MachineSide, MachineSpec, VariantFiles};
use super::subjects::{DatasetSource, Subject};
use super::{bar, StudyError, Training};
use crate::cache;
use crate::defaults;
use crate::stats::dindex::{CalTrial, CalibrationCells};
use copilot_blocker::BlockerNet;
use copilot_decoder::calibration::Provenance;
use copilot_decoder::recipe::{Recipe, Recording};
use copilot_decoder::{calibrate, Calibration, DecoderConfig, Threads, Trials};
use copilot_eeg_files::bci2a::Session;
use copilot_eeg_files::discover::{self, Dataset};
use copilot_env::EnvVariant;
use copilot_human::synthetic::{self, Preset};
use copilot_human::trials_of::{RecipeTrials, RecordingOf};
use copilot_human::ReplayHuman;
use copilot_protocol::geometry::Move;
use copilot_protocol::seed;
use copilot_td3::{DqnPolicy, Td3Policy};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Which policy fills the TD3 role.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MachineChoice {
    Td3,
    /// The Double-DQN control implementation of the TD3 role (never reported as TD3).
    Dqn,
    /// The shortest-path oracle stand-in, with the exact wall blocker.
    Oracle,
}

fn move_of(i: u8) -> Move {
    Move::from_index(usize::from(i)).unwrap_or(Move::Left)
}

fn cells_of(cal: &Calibration) -> CalibrationCells {
    let trials: Vec<CalTrial> = cal
        .trials
        .iter()
        .map(|t| CalTrial {
            intent: move_of(t.label),
            a_fc: move_of(t.a_fc),
            a_bp: move_of(t.a_bp),
            a_pp: move_of(t.a_pp),
        })
        .collect();
    CalibrationCells::from_trials(&trials)
}

/// Load a cached calibration, or compute and cache it; `true`: it was cached.
fn cached_calibration(
    path: &Path,
    make: impl FnOnce() -> Result<Calibration, StudyError>,
) -> Result<(Calibration, bool), StudyError> {
    let (c, made) = cache::load_or_make(
        path,
        Calibration::load,
        || make().map(|c| (c, ())),
        |c, p| {
            c.save(p).map_err(|e| StudyError::Write {
                path: p.to_path_buf(),
                detail: e.to_string(),
            })
        },
    )?;
    Ok((c, made.is_none()))
}

fn subject_from(
    dataset: &str,
    n: u32,
    cal: Calibration,
    cached: bool,
    file: &Path,
) -> Result<Subject, StudyError> {
    // Refuse a calibration the replayed human cannot use before any run starts.
    ReplayHuman::new(&cal, 0)
        .map_err(|e| StudyError::Unavailable(format!("{dataset} subject {n}: {e}")))?;
    let s = &cal.summary;
    let source = format!(
        "10-fold out-of-fold decoding of {} trials (FC {:.3}, BP {:.3}, fused {:.3}){}",
        s.n_trials,
        s.fc,
        s.bp,
        s.fused,
        if cached { ", loaded from cache" } else { "" }
    );
    let fold_seed = Some(cal.seed);
    Ok(Subject {
        fold_seed,
        run_kind_control: None,
        dataset: dataset.to_string(),
        id: format!("{dataset}-s{n:02}"),
        calibration: cells_of(&cal),
        human_kind: HumanSpec::replay_kind().to_string(),
        human: HumanSpec::Replay(Arc::new(cal)),
        calibration_source: source,
        calibration_file: Some(file.to_path_buf()),
    })
}

fn calib_err<E: std::fmt::Display>(what: String) -> impl Fn(E) -> StudyError {
    move |e| StudyError::Unavailable(format!("{what}: {e}"))
}

/// The EEG subjects of a dataset (the first `limit` of them, if given), calibrated on `workers`
/// threads.
pub fn eeg_subjects(
    dataset: &DatasetSource,
    master: u64,
    cache: &Path,
    workers: usize,
    progress: bool,
    limit: Option<usize>,
) -> Result<Vec<Subject>, StudyError> {
    let name = dataset.name();
    let dcfg = DecoderConfig::default();
    match dataset {
        DatasetSource::SyntheticKaya | DatasetSource::SyntheticBci2a => {
            let preset = if dataset.low_accuracy() {
                Preset::Bci2a
            } else {
                Preset::Kaya
            };
            let info = preset.info();
            let n = limit.map_or(info.n_subjects, |l| info.n_subjects.min(l));
            let gen_seed = seed::derive(master, &format!("synthetic:{name}"));
            let pb = bar(progress, n as u64, &format!("calib {name}"));
            let next = std::sync::atomic::AtomicUsize::new(0);
            let slots: std::sync::Mutex<Vec<Option<Result<Subject, StudyError>>>> =
                std::sync::Mutex::new((0..n).map(|_| None).collect());
            std::thread::scope(|s| {
                for _ in 0..workers.max(1) {
                    s.spawn(|| loop {
                        let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        if i >= n {
                            break;
                        }
                        let subj = u32::try_from(i + 1).unwrap_or(u32::MAX);
                        let file =
                            defaults::synthetic_calibration(cache, name, subj, master, &dcfg);
                        let (path, cv_seed) = (file.path, file.cv_seed);
                        let r = cached_calibration(&path, || {
                            let recipe =
                                Recipe::plain(Recording::synthetic(preset, subj, gen_seed));
                            let trials = synthetic::generate(preset, subj, gen_seed);
                            calibrate(
                                &trials,
                                &dcfg,
                                cv_seed,
                                Provenance {
                                    dataset: format!("synthetic-{name}"),
                                    subject: subj,
                                    files: Vec::new(),
                                    class_names: info
                                        .class_names
                                        .iter()
                                        .map(|c| c.to_string())
                                        .collect(),
                                    recipe: Some(recipe),
                                },
                                // The workers already spread the subjects over the cores.
                                Threads::ONE,
                            )
                            .map_err(calib_err(format!(
                                "calibrating synthetic {name} subject {subj}"
                            )))
                        })
                        .and_then(|(c, cached)| subject_from(name, subj, c, cached, &path));
                        if let Ok(mut g) = slots.lock() {
                            g[i] = Some(r);
                        }
                        pb.inc(1);
                    });
                }
            });
            pb.finish();
            let slots = slots
                .into_inner()
                .map_err(|_| StudyError::Internal("a calibration thread panicked".into()))?;
            slots
                .into_iter()
                .map(|s| {
                    s.unwrap_or_else(|| Err(StudyError::Internal("calibration missing".into())))
                })
                .collect()
        }
        DatasetSource::Files { kind, path } => {
            let mut files = discover::subjects(*kind, path, Session::Training)
                .map_err(|e| StudyError::Unavailable(format!("--path: {e}")))?;
            if let Some(l) = limit {
                files.truncate(l);
            }
            let pb = bar(progress, files.len() as u64, &format!("calib {name}"));
            let mut out = Vec::new();
            for (i, rec) in files.iter().enumerate() {
                let (subj, f) = (rec.subject, &rec.path);
                let recipe = Recipe::plain(Recording::of(*kind, f, false));
                let trials: Trials = recipe
                    .raw_trials()
                    .map_err(|e| StudyError::Unavailable(format!("{}: {e}", f.display())))?;
                let cv_seed = seed::derive_index(master, &format!("cv:{name}"), i as u64);
                let tag = cache::key(&format!(
                    "{name}|{}|{cv_seed}|{dcfg:?}|{}",
                    f.display(),
                    env!("CARGO_PKG_VERSION")
                ));
                let cpath = cache.join(format!("calibration/{name}-s{subj:02}-{tag}.calb"));
                let (cal, cached) = cached_calibration(&cpath, || {
                    calibrate(
                        &trials,
                        &dcfg,
                        cv_seed,
                        Provenance {
                            dataset: name.to_string(),
                            subject: subj,
                            files: vec![f.display().to_string()],
                            class_names: Vec::new(),
                            recipe: Some(recipe.clone()),
                        },
                        Threads::available(),
                    )
                    .map_err(calib_err(format!("calibrating {}", f.display())))
                })?;
                let mut subject = subject_from(name, subj, cal, cached, &cpath)?;
                if *kind == Dataset::Eegmmidb {
                    // Same features, LDA and folds as the calibration (issue 13's control).
                    subject.run_kind_control = Some(
                        copilot_human::run_kind::run_kind_control(
                            f,
                            &dcfg,
                            cv_seed,
                            Threads::available(),
                        )
                        .map_err(|e| {
                            StudyError::Unavailable(format!(
                                "{}: run-kind control: {e}",
                                f.display()
                            ))
                        })?,
                    );
                }
                out.push(subject);
                pb.inc(1);
            }
            pb.finish();
            if out.is_empty() {
                return Err(StudyError::Unavailable(format!(
                    "{}: no {name} recordings found",
                    path.display()
                )));
            }
            Ok(out)
        }
    }
}

/// Train (or load from the cache) the TD3-role policy and the blocker for both variants.
pub fn machine_side(
    choice: MachineChoice,
    master: u64,
    cache: &Path,
    training: &Training,
    progress: bool,
) -> Result<MachineSide, StudyError> {
    if choice == MachineChoice::Oracle {
        return Ok(MachineSide::stand_ins());
    }
    let variants = [EnvVariant::Visible, EnvVariant::Invisible];
    let multi = indicatif::MultiProgress::new();
    if !progress {
        multi.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    type Trained = Result<TrainedVariant, StudyError>;
    let results: Vec<Trained> = std::thread::scope(|s| {
        let handles: Vec<_> = variants
            .iter()
            .map(|&v| {
                let multi = &multi;
                s.spawn(move || train_variant(choice, v, master, cache, training, multi, progress))
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join().unwrap_or_else(|_| {
                    Err(StudyError::Internal("a training thread panicked".into()))
                })
            })
            .collect()
    });
    let mut it = results.into_iter();
    let vis = it
        .next()
        .unwrap_or_else(|| Err(StudyError::Internal("no training result".into())))?;
    let inv = it
        .next()
        .unwrap_or_else(|| Err(StudyError::Internal("no training result".into())))?;
    let mut notes = vis.notes;
    notes.extend(inv.notes);
    let machine_files = VariantFiles {
        visible: vis.machine_file,
        invisible: inv.machine_file,
    };
    let blocker_files = VariantFiles {
        visible: vis.blocker_file,
        invisible: inv.blocker_file,
    };
    let (m_vis, b_vis, m_inv, b_inv) = (vis.machine, vis.blocker, inv.machine, inv.blocker);
    let machine = match (m_vis, m_inv) {
        (MachineAgentBox::Td3(v), MachineAgentBox::Td3(i)) => MachineSpec::Td3 {
            visible: Box::new(v),
            invisible: Box::new(i),
        },
        (MachineAgentBox::Dqn(v), MachineAgentBox::Dqn(i)) => MachineSpec::Dqn {
            visible: Box::new(v),
            invisible: Box::new(i),
        },
        _ => return Err(StudyError::Internal("mixed policies".into())),
    };
    Ok(MachineSide {
        machine,
        blocker: BlockerSpec::Net {
            visible: Box::new(b_vis),
            invisible: Box::new(b_inv),
        },
        notes,
        machine_files: Some(machine_files),
        blocker_files: Some(blocker_files),
    })
}

/// One variant's trained (or loaded) machine side and the files it came from.
struct TrainedVariant {
    machine: MachineAgentBox,
    blocker: BlockerNet,
    notes: Vec<String>,
    machine_file: PathBuf,
    blocker_file: PathBuf,
}

enum MachineAgentBox {
    Td3(Td3Policy),
    Dqn(DqnPolicy),
}

fn train_variant(
    choice: MachineChoice,
    v: EnvVariant,
    master: u64,
    cache: &Path,
    training: &Training,
    multi: &indicatif::MultiProgress,
    progress: bool,
) -> Result<TrainedVariant, StudyError> {
    let mut notes = Vec::new();
    let (machine, machine_file) = match choice {
        MachineChoice::Td3 | MachineChoice::Oracle => {
            let cfg = &training.td3;
            let pb = multi.add(bar(progress, cfg.total_steps, &format!("TD3 {}", v.name())));
            let got =
                defaults::cached_td3(cache, v, master, cfg, &mut |p| pb.set_position(p.env_steps))
                    .map_err(|e| StudyError::Unavailable(e.to_string()))?;
            pb.finish_and_clear();
            let path = got.path;
            notes.push(match &got.trained {
                None => format!("TD3 ({}) loaded from cache {}", v.name(), path.display()),
                Some(s) => format!(
                    "TD3 ({}) trained now: {} env steps in {} attempt(s), {:.1} s",
                    v.name(),
                    s.env_steps,
                    s.attempts,
                    s.train_seconds
                ),
            });
            let w = got.weights;
            let mut policy = Td3Policy::new(w);
            let cmp = copilot_td3::compare_with_oracle(&mut policy, v, 5, 1000);
            notes.push(format!(
                "TD3 ({}) greedy evaluation, 5 x 1000 steps: {:.1} visible targets per 1000 steps vs oracle {:.1} (ratio {:.2}), {} fails, quality bar {}",
                v.name(),
                cmp.agent.visible_per_1000(),
                cmp.oracle.visible_per_1000(),
                cmp.ratio,
                cmp.agent.fails,
                if cmp.meets_bar { "met" } else { "NOT met" }
            ));
            (MachineAgentBox::Td3(policy), path)
        }
        MachineChoice::Dqn => {
            let cfg = &training.dqn;
            let pb = multi.add(bar(progress, cfg.total_steps, &format!("DQN {}", v.name())));
            let got =
                defaults::cached_dqn(cache, v, master, cfg, &mut |p| pb.set_position(p.env_steps))
                    .map_err(|e| StudyError::Unavailable(e.to_string()))?;
            pb.finish_and_clear();
            let (w, path) = (got.weights, got.path);
            notes.push(format!(
                "DQN control ({}) in the TD3 role: NOT TD3",
                v.name()
            ));
            (MachineAgentBox::Dqn(DqnPolicy::new(w)), path)
        }
    };
    let got = defaults::cached_blocker(cache, v, master, &training.blocker, &mut |_| {})
        .map_err(|e| StudyError::Unavailable(e.to_string()))?;
    let path = got.path;
    notes.push(match &got.trained {
        None => format!("blocker ({}) loaded from cache", v.name()),
        Some(s) => format!(
            "blocker ({}) trained now: recall {:.3}, false-block rate {:.4} over {} exhaustive cases",
            v.name(),
            s.verification.recall,
            s.verification.false_block_rate,
            s.verification.cases
        ),
    });
    let bw = got.weights;
    Ok(TrainedVariant {
        machine,
        blocker: BlockerNet::new(bw),
        notes,
        machine_file,
        blocker_file: path,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The EEGMMIDB subject in the tree gets the run-kind control, and REPORT.md's calibration
    /// section shows it with its verdict.
    #[test]
    fn eegmmidb_subjects_carry_the_run_kind_control() {
        let dir = tempfile::tempdir().unwrap();
        let src = DatasetSource::Files {
            kind: Dataset::Eegmmidb,
            path: Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/eegmmidb/S001"),
        };
        let subjects = eeg_subjects(&src, 1, dir.path(), 1, false, None).unwrap();
        assert_eq!(subjects.len(), 1);
        let c = subjects[0].run_kind_control.clone().expect("the control");
        assert_eq!(
            c.run_kind.n_trials,
            c.run_kind.trials_per_class[0] + c.run_kind.trials_per_class[1]
        );
        assert!(!c.verdict.is_empty());
        assert_eq!(subjects[0].fold_seed, Some(c.seed));
        let analysis = crate::analysis::analyse("eegmmidb", false, &[], &subjects, &[], &[]);
        let d = crate::DatasetResults {
            source: src,
            subjects,
            rows: Vec::new(),
            values: Vec::new(),
            analysis,
        };
        let md = crate::report::calibration_table(&d);
        assert!(md.contains("Run-kind control, eegmmidb-s01"), "{md}");
        assert!(md.contains(&c.verdict), "{md}");
        assert!(md.contains("run kind from the rest (T0) periods"), "{md}");
    }
}
