//! The artifacts `copilot run` uses when none are given: TD3 and blocker weights trained on the
//! embedded defaults and a calibrated synthetic (Kaya-like) EEG subject. Each is made once and
//! cached under the cache directory, keyed by everything that determines it, so the README's
//! main command works on a fresh machine and is fast from the second run on.

use crate::cache;
use copilot_blocker::{BlockerConfig, BlockerProgress, BlockerSummary, BlockerWeights};
use copilot_decoder::calibration::Provenance;
use copilot_decoder::recipe::{Recipe, Recording};
use copilot_decoder::{calibrate, Calibration, DecoderConfig, Threads};
use copilot_env::EnvVariant;
use copilot_human::synthetic::Preset;
use copilot_human::trials_of::{RecipeTrials, RecordingOf};
use copilot_protocol::seed;
use copilot_td3::{DqnConfig, DqnWeights, Progress, Td3Config, Td3Weights, TrainSummary};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Master seed of the default artifacts (independent of a run's seed, so every run reuses them).
pub const ARTIFACT_SEED: u64 = 1;

#[derive(Debug, Error)]
pub enum DefaultsError {
    #[error("preparing the default {what}: {detail}")]
    Prepare { what: String, detail: String },
}

fn err(what: &str) -> impl Fn(String) -> DefaultsError + '_ {
    move |detail| DefaultsError::Prepare {
        what: what.to_string(),
        detail,
    }
}

/// The default TD3 weights of `variant` (trained on first use, with a progress bar on a
/// terminal when `show_progress`: attempt, updates, the last validation, the attempt's ETA).
pub fn prepare_td3(
    cache: &Path,
    variant: EnvVariant,
    show_progress: bool,
    say: &mut dyn FnMut(String),
) -> Result<PathBuf, DefaultsError> {
    let v = variant.name();
    let cfg = Td3Config::default();
    let mut shown = TrainingProgress::new(
        show_progress,
        cfg.total_steps,
        cfg.max_attempts,
        &format!("TD3 {v}"),
    );
    let td3 = cached_td3(cache, variant, ARTIFACT_SEED, &cfg, &mut |p| {
        shown.update(p)
    })?;
    shown.bar.finish_and_clear();
    let td3_weights = td3.path;
    match td3.trained {
        None => say(format!("TD3 ({v}): cached {}", td3_weights.display())),
        Some(s) => say(format!(
            "TD3 ({v}): trained on the embedded defaults, {} env steps, {} attempt(s), {:.1} s -> {}",
            s.env_steps,
            s.attempts,
            s.train_seconds,
            td3_weights.display()
        )),
    }
    Ok(td3_weights)
}

/// A progress bar for a training phase; hidden unless `show` and stderr is a terminal.
pub fn training_bar(show: bool, len: u64, what: &str) -> indicatif::ProgressBar {
    use std::io::IsTerminal as _;
    if !show || !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let b = indicatif::ProgressBar::new(len);
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{prefix:>12} [{bar:30}] {pos}/{len} {msg} ({elapsed}, ETA {eta})",
    ) {
        b.set_style(style.progress_chars("=> "));
    }
    b.set_prefix(what.to_string());
    b
}

/// The progress of one training on a terminal: the attempt (each counts its environment steps
/// from 0 again), the updates and the last validation.
pub struct TrainingProgress {
    pub bar: indicatif::ProgressBar,
    attempt: u32,
    max_attempts: u32,
    last: u64,
}

impl TrainingProgress {
    pub fn new(show: bool, len: u64, max_attempts: u32, what: &str) -> TrainingProgress {
        TrainingProgress {
            bar: training_bar(show, len, what),
            attempt: 1,
            max_attempts,
            last: 0,
        }
    }

    pub fn update(&mut self, p: &Progress) {
        if p.env_steps < self.last {
            self.attempt += 1;
        }
        self.last = p.env_steps;
        self.bar.set_length(p.total_steps);
        self.bar.set_position(p.env_steps);
        self.bar
            .set_message(progress_message(self.attempt, self.max_attempts, p));
    }
}

/// "env steps of attempt 2/32, 41000 updates, validation 61.0 of the oracle's 62.5 targets per 1000 (0.98)".
pub fn progress_message(attempt: u32, max_attempts: u32, p: &Progress) -> String {
    let val = p
        .last_point
        .map(|c| {
            let ratio = if c.oracle_per_1000 > 0.0 {
                c.visible_per_1000 / c.oracle_per_1000
            } else {
                0.0
            };
            format!(
                ", validation {:.1} of the oracle's {:.1} targets per 1000 ({ratio:.2}), {} fails",
                c.visible_per_1000, c.oracle_per_1000, c.fails
            )
        })
        .unwrap_or_default();
    format!(
        "env steps of attempt {attempt}/{max_attempts}, {} updates{val}",
        p.updates
    )
}

/// The default blocker weights of `variant` (trained on first use).
pub fn prepare_blocker(
    cache: &Path,
    variant: EnvVariant,
    say: &mut dyn FnMut(String),
) -> Result<PathBuf, DefaultsError> {
    let v = variant.name();
    let blocker = cached_blocker(
        cache,
        variant,
        ARTIFACT_SEED,
        &BlockerConfig::default(),
        &mut |_| {},
    )?;
    let blocker_weights = blocker.path;
    match blocker.trained {
        None => say(format!(
            "blocker ({v}): cached {}",
            blocker_weights.display()
        )),
        Some(s) => say(format!(
            "blocker ({v}): trained, recall {:.3}, false-block rate {:.4} -> {}",
            s.verification.recall,
            s.verification.false_block_rate,
            blocker_weights.display()
        )),
    }
    Ok(blocker_weights)
}

/// The default calibrated synthetic EEG subject (calibrated on first use).
pub fn prepare_calibration(
    cache: &Path,
    subject: u32,
    say: &mut dyn FnMut(String),
) -> Result<PathBuf, DefaultsError> {
    let dcfg = DecoderConfig::default();
    let SyntheticCalibration {
        path: calibration,
        gen_seed,
        cv_seed,
    } = synthetic_calibration(cache, "kaya", subject, ARTIFACT_SEED, &dcfg);
    let (_, made) = cache::load_or_make(
        &calibration,
        Calibration::load,
        || {
            let info = Preset::Kaya.info();
            if subject == 0 || subject as usize > info.n_subjects {
                return Err(err("calibration")(format!(
                    "subject {subject} does not exist in the synthetic Kaya-like set: choose 1..={}",
                    info.n_subjects
                )));
            }
            let recipe = Recipe::plain(Recording::synthetic(Preset::Kaya, subject, gen_seed));
            let trials = recipe
                .trials(Threads::ONE)
                .map_err(|e| err("calibration")(e.to_string()))?;
            let prov = Provenance {
                dataset: "synthetic-kaya".into(),
                subject,
                files: Vec::new(),
                class_names: info.class_names.iter().map(|c| c.to_string()).collect(),
                recipe: Some(recipe),
            };
            let cal = calibrate(&trials, &dcfg, cv_seed, prov, Threads::available())
                .map_err(|e| err("calibration")(e.to_string()))?;
            Ok((cal, ()))
        },
        |cal, p| cal.save(p).map_err(|e| err("calibration")(e.to_string())),
    )?;
    say(match made {
        None => format!("EEG subject {subject}: cached {}", calibration.display()),
        Some(()) => format!(
            "EEG subject {subject}: calibrated (synthetic Kaya-like) -> {}",
            calibration.display()
        ),
    });
    Ok(calibration)
}

/// The EEGMMIDB subject folder the tree ships (`tests/data/eegmmidb/S001`, PhysioNet, ODC-By):
/// the online human's default recording. Looked up under the current directory, then under
/// the checkout this binary was built from; `None` when neither has it.
pub fn tree_eegmmidb_subject() -> Option<PathBuf> {
    const REL: &str = "tests/data/eegmmidb/S001";
    let built_from = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(REL);
    [PathBuf::from(REL), built_from]
        .into_iter()
        .find(|p| p.join("S001R04.edf").is_file())
}

/// The calibration of an EEGMMIDB subject folder `dir` (made on first use, as `copilot
/// calibrate --dataset eegmmidb --path DIR --seed 1` makes it): cached under a key of every
/// file's name, length and CRC-32, so an edited recording is calibrated again.
pub fn prepare_eegmmidb_calibration(
    cache: &Path,
    dir: &Path,
    say: &mut dyn FnMut(String),
) -> Result<PathBuf, DefaultsError> {
    let dcfg = DecoderConfig::default();
    let fail = err("EEGMMIDB calibration");
    let subject = eegmmidb_subject_number(dir).ok_or_else(|| {
        fail(format!(
            "{}: not an EEGMMIDB subject folder (its name must be SNNN, e.g. S001)",
            dir.display()
        ))
    })?;
    let dir = dir
        .canonicalize()
        .map_err(|e| fail(format!("{}: {e}", dir.display())))?;
    let fingerprint = folder_fingerprint(&dir).map_err(|e| fail(e.to_string()))?;
    let tag = cache::key(&format!(
        "eegmmidb|{}|{fingerprint}|{ARTIFACT_SEED}|{dcfg:?}|{}",
        dir.display(),
        env!("CARGO_PKG_VERSION")
    ));
    let calibration = cache.join(format!("calibration/eegmmidb-s{subject:02}-{tag}.calb"));
    let (_, made) = cache::load_or_make(
        &calibration,
        Calibration::load,
        || {
            let recipe = Recipe::plain(Recording::Eegmmidb { dir: dir.clone() });
            let trials = recipe
                .trials(Threads::available())
                .map_err(|e| fail(format!("{}: {e}", dir.display())))?;
            let prov = Provenance {
                dataset: "eegmmidb".into(),
                subject,
                files: vec![dir.display().to_string()],
                class_names: ["left fist", "right fist", "both fists", "both feet"]
                    .map(String::from)
                    .to_vec(),
                recipe: Some(recipe),
            };
            let cal = calibrate(&trials, &dcfg, ARTIFACT_SEED, prov, Threads::available())
                .map_err(|e| fail(e.to_string()))?;
            Ok((cal, ()))
        },
        |cal, p| cal.save(p).map_err(|e| fail(e.to_string())),
    )?;
    say(match made {
        None => format!(
            "EEG subject S{subject:03}: cached {}",
            calibration.display()
        ),
        Some(()) => format!(
            "EEG subject S{subject:03}: calibrated from {} -> {}",
            dir.display(),
            calibration.display()
        ),
    });
    Ok(calibration)
}

/// `S001` -> 1.
fn eegmmidb_subject_number(dir: &Path) -> Option<u32> {
    let name = dir.file_name()?.to_str()?;
    let digits = name.strip_prefix('S')?;
    if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    digits.parse().ok().filter(|&n| n > 0)
}

/// A file or folder that could not be read, with the path.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {source}")]
struct FileError {
    path: String,
    source: std::io::Error,
}

impl FileError {
    fn at(path: &Path, source: std::io::Error) -> FileError {
        FileError {
            path: path.display().to_string(),
            source,
        }
    }
}

/// Every file's name, length and CRC-32, in name order.
fn folder_fingerprint(dir: &Path) -> Result<String, FileError> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| FileError::at(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    let mut out = String::new();
    for f in files {
        let bytes = std::fs::read(&f).map_err(|e| FileError::at(&f, e))?;
        let name = f
            .file_name()
            .map(|n| n.to_string_lossy())
            .unwrap_or_default();
        out.push_str(&format!(
            "{name}:{}:{:08x};",
            bytes.len(),
            crc32fast::hash(&bytes)
        ));
    }
    Ok(out)
}

/// Where a synthetic subject's calibration is cached, and the seeds it is made from.
pub struct SyntheticCalibration {
    pub path: PathBuf,
    /// Seed of the synthetic trials of the whole preset.
    pub gen_seed: u64,
    /// Seed of the subject's fold assignment.
    pub cv_seed: u64,
}

/// The cache file of synthetic subject `subject` (1-based) of preset `name` under `master`:
/// `copilot run`'s default human and subject `subject` of `copilot reproduce` with the same
/// master seed are one file, made once.
pub fn synthetic_calibration(
    cache: &Path,
    name: &str,
    subject: u32,
    master: u64,
    dcfg: &DecoderConfig,
) -> SyntheticCalibration {
    let gen_seed = seed::derive(master, &format!("synthetic:{name}"));
    let cv_seed = seed::derive_index(
        master,
        &format!("cv:{name}"),
        u64::from(subject.saturating_sub(1)),
    );
    let tag = cache::key(&format!(
        "{name}|{subject}|{gen_seed}|{cv_seed}|{dcfg:?}|{}",
        env!("CARGO_PKG_VERSION")
    ));
    SyntheticCalibration {
        path: cache.join(format!("calibration/{name}-s{subject:02}-{tag}.calb")),
        gen_seed,
        cv_seed,
    }
}

/// The TD3 training seed of `variant` under a master seed.
pub fn td3_seed(master: u64, variant: EnvVariant) -> u64 {
    copilot_td3::training_seed(master, variant)
}

/// The blocker training seed of `variant` under a master seed.
pub fn blocker_seed(master: u64, variant: EnvVariant) -> u64 {
    seed::derive(master, &format!("blocker:{}", variant.name()))
}

/// An artifact found in or added to the cache.
pub struct Cached<W, S> {
    pub weights: W,
    pub path: PathBuf,
    /// The summary of the training made now (`None`: loaded from the cache).
    pub trained: Option<S>,
}

/// A TD3 artifact found in or added to the cache.
pub type CachedTd3 = Cached<Td3Weights, TrainSummary>;
/// A blocker artifact found in or added to the cache.
pub type CachedBlocker = Cached<BlockerWeights, BlockerSummary>;
/// A Double-DQN artifact found in or added to the cache.
pub type CachedDqn = Cached<DqnWeights, TrainSummary>;

/// Load `path`, or `train` and save there (see [`cache::load_or_make`]).
fn cache_or_train<W, S, LE: std::fmt::Display, TE: std::fmt::Display, SE: std::fmt::Display>(
    path: PathBuf,
    what: &str,
    load: impl FnOnce(&Path) -> Result<W, LE>,
    train: impl FnOnce() -> Result<(W, S), TE>,
    save: impl FnOnce(&W, &Path) -> Result<(), SE>,
) -> Result<Cached<W, S>, DefaultsError> {
    let (weights, trained) = cache::load_or_make(
        &path,
        load,
        || train().map_err(|e| err(what)(e.to_string())),
        |w, p| save(w, p).map_err(|e| err(what)(e.to_string())),
    )?;
    Ok(Cached {
        weights,
        path,
        trained,
    })
}

/// The cache file `<kind>-<variant>-<key>.<ext>` of an artifact trained from `seed` with
/// `cfg`: the key covers everything that determines it, the crate version included.
fn cache_path(
    cache: &Path,
    (kind, ext): (&str, &str),
    variant: EnvVariant,
    seed: u64,
    cfg: &dyn std::fmt::Debug,
) -> PathBuf {
    let v = variant.name();
    let key = format!("{kind}|{v}|{seed}|{cfg:?}|{}", env!("CARGO_PKG_VERSION"));
    cache.join(format!("{kind}-{v}-{}.{ext}", cache::key(&key)))
}

/// Where the TD3 weights for `variant` trained with `cfg` from `master` are cached.
pub fn td3_cache_path(cache: &Path, variant: EnvVariant, master: u64, cfg: &Td3Config) -> PathBuf {
    cache_path(
        cache,
        ("td3", "td3w"),
        variant,
        td3_seed(master, variant),
        cfg,
    )
}

/// Where the Double-DQN control's weights are cached (same training seed as TD3's: the control
/// sees the same worlds).
pub fn dqn_cache_path(cache: &Path, variant: EnvVariant, master: u64, cfg: &DqnConfig) -> PathBuf {
    cache_path(
        cache,
        ("dqn", "dqnw"),
        variant,
        td3_seed(master, variant),
        cfg,
    )
}

/// Where the blocker weights are cached.
pub fn blocker_cache_path(
    cache: &Path,
    variant: EnvVariant,
    master: u64,
    cfg: &BlockerConfig,
) -> PathBuf {
    let seed = blocker_seed(master, variant);
    cache_path(cache, ("blocker", "blkw"), variant, seed, cfg)
}

/// The TD3 weights for `variant` trained with `cfg` from `master`: loaded from `cache` if a
/// file keyed by everything that determines them is there, else trained and saved. `copilot run`,
/// `copilot train` and `copilot reproduce` all come through here, so one master seed gives one
/// agent.
pub fn cached_td3(
    cache: &Path,
    variant: EnvVariant,
    master: u64,
    cfg: &Td3Config,
    progress: &mut dyn FnMut(&Progress),
) -> Result<CachedTd3, DefaultsError> {
    cache_or_train(
        td3_cache_path(cache, variant, master, cfg),
        &format!("TD3 weights ({})", variant.name()),
        Td3Weights::load,
        || copilot_td3::train_td3_with(cfg, variant, td3_seed(master, variant), progress),
        Td3Weights::save,
    )
}

/// The Double-DQN control's weights, cached like [`cached_td3`].
pub fn cached_dqn(
    cache: &Path,
    variant: EnvVariant,
    master: u64,
    cfg: &DqnConfig,
    progress: &mut dyn FnMut(&Progress),
) -> Result<CachedDqn, DefaultsError> {
    cache_or_train(
        dqn_cache_path(cache, variant, master, cfg),
        &format!("DQN weights ({})", variant.name()),
        DqnWeights::load,
        || copilot_td3::train_dqn_with(cfg, variant, td3_seed(master, variant), progress),
        DqnWeights::save,
    )
}

/// The blocker weights for `variant`, cached like [`cached_td3`].
pub fn cached_blocker(
    cache: &Path,
    variant: EnvVariant,
    master: u64,
    cfg: &BlockerConfig,
    progress: &mut dyn FnMut(&BlockerProgress),
) -> Result<CachedBlocker, DefaultsError> {
    cache_or_train(
        blocker_cache_path(cache, variant, master, cfg),
        &format!("blocker weights ({})", variant.name()),
        BlockerWeights::load,
        || {
            copilot_blocker::train_blocker_with(
                cfg,
                variant,
                blocker_seed(master, variant),
                progress,
            )
        },
        BlockerWeights::save,
    )
}

#[cfg(test)]
mod shared_cache_tests {
    use super::*;

    /// `copilot run`'s default subject is subject 1 of the study's Kaya-like set under master
    #[test]
    fn eegmmidb_subject_folders_are_numbered_by_name() {
        assert_eq!(eegmmidb_subject_number(Path::new("/d/S001")), Some(1));
        assert_eq!(eegmmidb_subject_number(Path::new("S109")), Some(109));
        for bad in ["S000", "S", "s001", "S01x", "R04"] {
            assert_eq!(eegmmidb_subject_number(Path::new(bad)), None, "{bad}");
        }
    }

    #[test]
    fn the_tree_ships_the_default_eegmmidb_subject() {
        let dir = tree_eegmmidb_subject().expect("tests/data/eegmmidb/S001 in the checkout");
        assert!(dir.join("S001R04.edf").is_file());
    }

    #[test]
    fn a_changed_recording_changes_the_fingerprint() {
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join("a.edf"), b"abc").unwrap();
        let one = folder_fingerprint(d.path()).unwrap();
        assert_eq!(one, folder_fingerprint(d.path()).unwrap());
        std::fs::write(d.path().join("a.edf"), b"abd").unwrap();
        assert_ne!(one, folder_fingerprint(d.path()).unwrap());
        assert!(folder_fingerprint(&d.path().join("missing")).is_err());
    }

    /// seed 1: the same file, so neither calibrates what the other already did.
    #[test]
    fn the_default_subject_is_the_studys_first_subject() {
        let cache = Path::new("/c");
        let dcfg = DecoderConfig::default();
        let run = synthetic_calibration(cache, "kaya", 1, ARTIFACT_SEED, &dcfg);
        assert_eq!(run.cv_seed, seed::derive_index(1, "cv:kaya", 0));
        assert_eq!(run.gen_seed, seed::derive(1, "synthetic:kaya"));
        assert!(run.path.starts_with("/c/calibration"));
        let other = synthetic_calibration(cache, "kaya", 2, ARTIFACT_SEED, &dcfg);
        assert_ne!(run.path, other.path);
        assert_ne!(run.cv_seed, other.cv_seed);
    }
}

#[cfg(test)]
mod progress_tests {
    use super::*;

    #[test]
    fn the_progress_line_names_the_attempt_updates_and_validation() {
        let p = Progress {
            env_steps: 5000,
            total_steps: 60_000,
            updates: 41_000,
            last_point: Some(copilot_td3::CurvePoint {
                updates: 40_000,
                env_steps: 4000,
                train_seconds: 3.0,
                visible_per_1000: 61.0,
                oracle_per_1000: 62.5,
                fails: 0,
                closer_per_1000: 900.0,
            }),
        };
        let m = progress_message(2, 32, &p);
        assert_eq!(
            m,
            "env steps of attempt 2/32, 41000 updates, validation 61.0 of the oracle's 62.5 targets per 1000 (0.98), 0 fails"
        );
        let none = Progress {
            last_point: None,
            ..p
        };
        assert_eq!(
            progress_message(1, 32, &none),
            "env steps of attempt 1/32, 41000 updates"
        );
        // Off a terminal (as in tests) the bar is hidden.
        assert!(training_bar(true, 10, "x").is_hidden());
    }
}
