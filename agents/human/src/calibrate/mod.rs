//! `copilot calibrate` as a library: decode each subject of a dataset with stratified k-fold or
//! leave-one-run-out cross-validation (`copilot_decoder::cv`) and write one calibration
//! artifact per subject (what the EEG-driven human replays), with what a researcher needs to
//! judge the decoder (`copilot_decoder::diagnostics`: per-fold accuracies, the confusion
//! matrix, chance levels, kappa, per-class and balanced accuracy, the ITR, a label-permutation
//! test, the out-of-fold posteriors) and, for EEGMMIDB, the run-kind control
//! ([`crate::run_kind`]).
//!
//! Progress is reported through a callback, so the caller chooses how to show it (the CLI's
//! progress bar); printing and JSON are the caller's too.

mod subjects;

use crate::run_kind::{control_from_trials, RunKindControl, RunKindError};
use crate::synthetic::Preset;
use crate::trials_of::{RecipeTrials, RecordingOf};
use crate::HumanError;
use copilot_decoder::calibration::{self, Calibration, Provenance};
use copilot_decoder::cv::{self, CvScheme, DecoderConfig};
use copilot_decoder::diagnostics::{self, CsvTrials, Diagnostics, PermutationTest};
use copilot_decoder::preprocess::BandPass;
use copilot_decoder::recipe::{Recipe, Recording};
use copilot_decoder::{DecoderError, Threads, TrialOrigin, Trials};
use copilot_eeg_files::bci2a::Session;
use copilot_eeg_files::discover::{Dataset, DiscoverError};
use copilot_eeg_files::{eegmmidb, IoError};
use copilot_protocol::artifact::ArtifactError;
use std::path::{Path, PathBuf};
use std::time::Instant;
use subjects::Job;
use thiserror::Error;

/// One calibration: which recordings, how they are decoded, where the artifacts go.
#[derive(Debug, Clone)]
pub struct CalibrationRequest {
    /// The real dataset, or `None` for the synthetic generator's `preset`.
    pub dataset: Option<Dataset>,
    pub preset: Preset,
    /// Where a real dataset's recordings are.
    pub path: Option<PathBuf>,
    /// BCI IV 2a: which session's files.
    pub session: Session,
    /// Only these subjects (1-based), in this order; `None`: all.
    pub subjects: Option<Vec<u32>>,
    /// Seed of the fold assignment (and of the synthetic data).
    pub seed: u64,
    /// `decoder.folds` is the stratified folds' number; leave-one-run-out has one per run.
    pub decoder: DecoderConfig,
    pub cv: CvScheme,
    pub threads: Threads,
    /// Folder for the artifacts (one `<dataset>-sNN.calb` per subject).
    pub out: PathBuf,
    /// Label permutations of the permutation test (0: no test).
    pub permutations: u32,
    /// Collect every trial's out-of-fold posteriors as CSV.
    pub posteriors: bool,
    /// The trial window in seconds after the cue (default: the reader's).
    pub window: Option<(f64, f64)>,
    /// The channels the features use (default: all the reader keeps).
    pub channels: Option<Vec<String>>,
    pub bandpass: Option<BandPass>,
}

/// How far a calibration is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CalibrationProgress {
    /// The subjects are known; none is read yet.
    Started { subjects: usize },
    /// A subject's calibration begins.
    Subject { subject: u32 },
    /// Its permutation test begins.
    Permutations { subject: u32, n: u32 },
    /// A subject is done.
    SubjectDone,
}

/// Why one subject failed.
#[derive(Debug, Error)]
pub enum SubjectError {
    #[error(transparent)]
    Read(#[from] HumanError),
    #[error("applying {what}")]
    Preprocess {
        what: &'static str,
        #[source]
        source: DecoderError,
    },
    #[error(transparent)]
    Decode(#[from] DecoderError),
    #[error(transparent)]
    Io(#[from] IoError),
    #[error(transparent)]
    RunKind(#[from] RunKindError),
}

#[derive(Debug, Error)]
pub enum CalibrateError {
    /// Options that do not fit the data, said in the command's words.
    #[error("{0}")]
    Options(String),
    #[error("--window {start}:{end} for --dataset {dataset}")]
    Window {
        start: f64,
        end: f64,
        dataset: &'static str,
        #[source]
        source: HumanError,
    },
    #[error(transparent)]
    Discover(#[from] DiscoverError),
    #[error("cannot create {}", path.display())]
    CreateDir {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("subject {0}: no file to read")]
    NoFile(u32),
    #[error(transparent)]
    Recipe(HumanError),
    #[error("{dataset} subject {subject}")]
    Subject {
        dataset: String,
        subject: u32,
        #[source]
        source: Box<SubjectError>,
    },
    #[error(transparent)]
    Save(DecoderError),
    #[error("writing the posteriors CSV {}", path.display())]
    Posteriors {
        path: PathBuf,
        #[source]
        source: ArtifactError,
    },
}

/// Everything computed for one subject.
#[derive(Debug, Clone)]
pub struct SubjectCalibration {
    pub subject: u32,
    /// The artifact written.
    pub file: PathBuf,
    pub cal: Calibration,
    pub diag: Diagnostics,
    pub perm: Option<PermutationTest>,
    pub perm_secs: f64,
    /// Leave-one-run-out: the run each fold tests, fold order.
    pub fold_runs: Option<Vec<u32>>,
    /// The whole subject's seconds.
    pub secs: f64,
    /// EEGMMIDB only: the run-kind control.
    pub control: Option<RunKindControl>,
}

/// What a calibration gives.
#[derive(Debug, Clone)]
pub struct CalibrationOutcome {
    /// `synthetic-<preset>` or the real dataset's name.
    pub dataset: String,
    pub class_names: Vec<String>,
    pub subjects: Vec<SubjectCalibration>,
    /// Every trial's out-of-fold posteriors as CSV (only the header unless asked for).
    pub posteriors_csv: String,
    /// The band-pass the trials went through.
    pub bandpass: Option<BandPass>,
    /// Whether the reader places the window itself (else the epoch is cropped).
    pub window_placed_by_reader: bool,
}

impl CalibrationOutcome {
    /// Write [`CalibrationOutcome::posteriors_csv`] (atomically).
    pub fn write_posteriors(&self, path: &Path) -> Result<(), CalibrateError> {
        copilot_protocol::artifact::write_atomic(path, self.posteriors_csv.as_bytes()).map_err(
            |source| CalibrateError::Posteriors {
                path: path.to_path_buf(),
                source,
            },
        )
    }
}

/// Calibrate every subject of the request, writing one artifact each.
pub fn calibrate_subjects(
    req: &CalibrationRequest,
    progress: &mut dyn FnMut(CalibrationProgress),
) -> Result<CalibrationOutcome, CalibrateError> {
    check_window(req)?;
    if req.cv == CvScheme::LeaveOneRunOut && req.dataset.is_none() {
        return Err(CalibrateError::Options(
            "--cv grouped: the synthetic generator's trials come from no recording run, and \
             leave-one-run-out needs at least 2 (eegmmidb has 6 imagery runs, bci2a 6 per \
             session); use --cv stratified or a real dataset"
                .into(),
        ));
    }
    let jobs = subjects::jobs(req)?;
    let name = subjects::dataset_name(req);
    // 0700: a calibration is derived from a participant's EEG.
    copilot_protocol::artifact::create_private_dir_all(&req.out).map_err(|source| {
        CalibrateError::CreateDir {
            path: req.out.clone(),
            source,
        }
    })?;
    progress(CalibrationProgress::Started {
        subjects: jobs.len(),
    });
    let mut rows = Vec::new();
    let mut csv = format!("{}\n", diagnostics::csv_header(&subjects::class_names(req)));
    for job in &jobs {
        progress(CalibrationProgress::Subject {
            subject: job.subject,
        });
        rows.push(calibrate_one(req, &name, job, &mut csv, progress)?);
        progress(CalibrationProgress::SubjectDone);
    }
    let probe = recipe(req, &probe_job())?;
    let (_, window_placed_by_reader) = probe.trial_period().map_err(CalibrateError::Recipe)?;
    Ok(CalibrationOutcome {
        dataset: name,
        class_names: subjects::class_names(req),
        subjects: rows,
        posteriors_csv: csv,
        bandpass: probe.bandpass,
        window_placed_by_reader,
    })
}

/// A subject with a placeholder file: a recipe of the dataset before anything is read.
fn probe_job() -> Job {
    Job {
        subject: 1,
        files: vec![PathBuf::new()],
    }
}

fn subject_error(dataset: &str, subject: u32, source: SubjectError) -> CalibrateError {
    CalibrateError::Subject {
        dataset: dataset.to_string(),
        subject,
        source: Box::new(source),
    }
}

/// One subject: its trials, the cross-validation, the artifact, the diagnostics, the
/// permutation test and (EEGMMIDB) the run-kind control; its posteriors appended to `csv`.
fn calibrate_one(
    req: &CalibrationRequest,
    name: &str,
    job: &Job,
    csv: &mut String,
    progress: &mut dyn FnMut(CalibrationProgress),
) -> Result<SubjectCalibration, CalibrateError> {
    let t0 = Instant::now();
    let recipe = recipe(req, job)?;
    let ctx = |e: SubjectError| subject_error(name, job.subject, e);
    let (trials, origins) = load(req, &recipe).map_err(ctx)?;
    let class_names = subjects::class_names(req);
    let prov = Provenance {
        dataset: name.to_string(),
        subject: job.subject,
        files: job.files.iter().map(|f| f.display().to_string()).collect(),
        class_names: class_names.clone(),
        recipe: Some(recipe.clone()),
    };
    let seed = req.seed;
    let runs: Option<Vec<u32>> = match req.cv {
        CvScheme::Stratified => None,
        CvScheme::LeaveOneRunOut => Some(
            origins
                .as_ref()
                .ok_or_else(|| {
                    ctx(DecoderError::TooFewRuns {
                        detail: "these trials come from no recording".into(),
                    }
                    .into())
                })?
                .iter()
                .map(|o| o.run)
                .collect(),
        ),
    };
    let (fold, fold_runs) = match &runs {
        None => {
            let f = cv::stratified_folds(&trials.labels, req.decoder.folds, seed);
            (f.map_err(|e| ctx(e.into()))?, None)
        }
        Some(r) => {
            let f = cv::grouped_folds(&trials.labels, r).map_err(|e| ctx(e.into()))?;
            let mut distinct = r.clone();
            distinct.sort_unstable();
            distinct.dedup();
            (f, Some(distinct))
        }
    };
    // The artifact records the folds it has: one per run for leave-one-run-out.
    let cfg = DecoderConfig {
        folds: fold.iter().copied().max().map_or(0, |m| m + 1),
        ..req.decoder
    };
    let decoded =
        cv::decode_with_folds(&trials, &cfg, fold, req.threads).map_err(|e| ctx(e.into()))?;
    let cal =
        calibration::from_decode(&trials, &cfg, seed, prov, &decoded).map_err(|e| ctx(e.into()))?;
    let file = req.out.join(format!("{name}-s{:02}.calb", job.subject));
    cal.save(&file).map_err(CalibrateError::Save)?;
    // The ITR's trial duration: the window the decoder sees (see `diagnostics`).
    let trial_s = trials.n_samples as f64 / trials.fs;
    let diag =
        diagnostics::diagnose(&trials.labels, &decoded, trial_s).map_err(|e| ctx(e.into()))?;
    if req.posteriors {
        let rows = CsvTrials {
            subject: job.subject,
            labels: &trials.labels,
            class_names: &class_names,
            origins: origins.as_deref(),
        };
        csv.push_str(&diagnostics::posteriors_csv(&rows, &decoded).map_err(|e| ctx(e.into()))?);
    }
    let t_perm = Instant::now();
    let perm = match req.permutations {
        0 => None,
        n => {
            progress(CalibrationProgress::Permutations {
                subject: job.subject,
                n,
            });
            let s = &cal.summary;
            let observed = (s.fc, s.bp, s.fused);
            let test = diagnostics::permutation_test(
                &trials,
                &cfg,
                seed,
                observed,
                n as usize,
                runs.as_deref(),
                req.threads,
            );
            Some(test.map_err(|e| ctx(e.into()))?)
        }
    };
    let perm_secs = t_perm.elapsed().as_secs_f64();
    let control = match (req.dataset, job.files.first()) {
        (Some(Dataset::Eegmmidb), Some(dir)) => {
            Some(run_kind(req, &recipe, dir, &trials).map_err(ctx)?)
        }
        _ => None,
    };
    Ok(SubjectCalibration {
        subject: job.subject,
        file,
        cal,
        diag,
        perm,
        perm_secs,
        fold_runs,
        secs: t0.elapsed().as_secs_f64(),
        control,
    })
}

/// The recipe of a subject's trials: the recording, then the window, the channels and the
/// band-pass (`copilot_decoder::recipe`, which the artifact stores).
fn recipe(req: &CalibrationRequest, job: &Job) -> Result<Recipe, CalibrateError> {
    let recording = match (req.dataset, job.files.first()) {
        (None, _) => Recording::synthetic(req.preset, job.subject, req.seed),
        (Some(kind), Some(f)) => Recording::of(kind, f, req.session == Session::Evaluation),
        (Some(_), None) => return Err(CalibrateError::NoFile(job.subject)),
    };
    Ok(Recipe {
        recording,
        window: req.window,
        channels: req.channels.clone(),
        bandpass: req.bandpass,
    })
}

/// Checks the window against the dataset's trial before anything is read.
fn check_window(req: &CalibrationRequest) -> Result<(), CalibrateError> {
    if let Some((start, end)) = req.window {
        recipe(req, &probe_job())?
            .check_window()
            .map_err(|source| CalibrateError::Window {
                start,
                end,
                dataset: subjects::option_name(req.dataset),
                source,
            })?;
    }
    Ok(())
}

/// The channels, the window and the band-pass applied: the trials the features see, and each
/// one's run and onset (none for the synthetic generator).
fn load(
    req: &CalibrationRequest,
    recipe: &Recipe,
) -> Result<(Trials, Option<Vec<TrialOrigin>>), SubjectError> {
    let (raw, origins) = recipe.raw_trials_with_origins()?;
    let what = match (&recipe.channels, &recipe.bandpass) {
        (Some(_), None) => "--channels",
        (None, Some(_)) => "--bandpass",
        _ => "--channels / --bandpass",
    };
    let t = recipe
        .preprocess(raw, req.threads)
        .map_err(|source| SubjectError::Preprocess { what, source })?;
    Ok((t, origins))
}

/// The EEGMMIDB run-kind control on the same window, channels and filter as the calibration
/// (`imagery` is the calibration's preprocessed trials).
fn run_kind(
    req: &CalibrationRequest,
    recipe: &Recipe,
    dir: &Path,
    imagery: &Trials,
) -> Result<RunKindControl, SubjectError> {
    let options = eegmmidb::Options {
        window: recipe.reader_window(eegmmidb::DEFAULT_WINDOW),
        channels: None,
    };
    let rest = eegmmidb::read_rest_with(dir, &options)?;
    let rest = recipe.preprocess(rest, req.threads)?;
    Ok(control_from_trials(
        &rest,
        imagery,
        &req.decoder,
        req.seed,
        req.threads,
    )?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn request(out: &Path) -> CalibrationRequest {
        CalibrationRequest {
            dataset: None,
            preset: Preset::Kaya,
            path: None,
            session: Session::Training,
            subjects: Some(vec![2]),
            seed: 4,
            decoder: DecoderConfig::default(),
            cv: CvScheme::Stratified,
            threads: Threads::ONE,
            out: out.to_path_buf(),
            permutations: 0,
            posteriors: true,
            window: None,
            channels: None,
            bandpass: None,
        }
    }

    #[test]
    fn a_synthetic_subject_is_calibrated_with_its_progress() {
        let dir = tempfile::tempdir().unwrap();
        let mut seen = Vec::new();
        let got = calibrate_subjects(&request(dir.path()), &mut |p| seen.push(p)).unwrap();
        assert_eq!(
            seen,
            [
                CalibrationProgress::Started { subjects: 1 },
                CalibrationProgress::Subject { subject: 2 },
                CalibrationProgress::SubjectDone,
            ]
        );
        assert_eq!(got.dataset, "synthetic-kaya");
        let s = &got.subjects[0];
        assert_eq!(s.file, dir.path().join("synthetic-kaya-s02.calb"));
        assert_eq!(Calibration::load(&s.file).unwrap(), s.cal);
        assert!(s.perm.is_none() && s.control.is_none());
        let rows = got.posteriors_csv.lines().count();
        assert_eq!(rows, 1 + s.cal.summary.n_trials);
        assert!(!got.window_placed_by_reader);
    }

    #[test]
    fn unknown_subjects_and_missing_paths_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let mut req = request(dir.path());
        req.subjects = Some(vec![13]);
        let e = calibrate_subjects(&req, &mut |_| {})
            .unwrap_err()
            .to_string();
        assert!(e.contains("subject 13 not available"), "{e}");
        req.dataset = Some(Dataset::Bci2a);
        let e = calibrate_subjects(&req, &mut |_| {})
            .unwrap_err()
            .to_string();
        assert_eq!(e, "--dataset bci2a needs --path: where the recordings are");
    }
}
