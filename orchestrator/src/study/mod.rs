//! The reproduction study: every scheme on every subject in both environments, the paper's
//! statistics, its figures and a report that puts our numbers beside the paper's.
//!
//! Phases: subjects (calibration) -> machine side (TD3 role, blocker) -> runs -> statistics ->
//! outputs. Each long phase shows a progress bar on stderr.

pub mod agents;
pub mod analysis;
pub mod report;
pub mod runner;
pub mod scores;
pub mod subjects;

use agents::MachineSide;
use analysis::{DatasetAnalysis, SubjectValue};
use runner::RunRow;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::time::Instant;
use subjects::{DatasetSource, Subject};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum StudyError {
    #[error("{0}")]
    Unavailable(String),
    #[error("invalid study configuration: {0}")]
    Config(String),
    #[error("writing {path}: {detail}")]
    Write { path: PathBuf, detail: String },
    #[error("internal error: {0}")]
    Internal(String),
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StudyConfig {
    pub datasets: Vec<DatasetSource>,
    pub master_seed: u64,
    pub seeds_per_subject: u32,
    pub steps: u64,
    pub out_dir: PathBuf,
    pub workers: usize,
    pub progress: bool,
}

impl StudyConfig {
    pub fn validate(&self) -> Result<(), StudyError> {
        if self.datasets.is_empty() {
            return Err(StudyError::Config("no dataset selected".into()));
        }
        if self.seeds_per_subject == 0 {
            return Err(StudyError::Config(
                "--seeds-per-subject must be at least 1".into(),
            ));
        }
        if self.steps == 0 {
            return Err(StudyError::Config("--steps must be at least 1".into()));
        }
        Ok(())
    }
}

/// One dataset's share of a study.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetResults {
    pub source: DatasetSource,
    pub subjects: Vec<Subject>,
    pub rows: Vec<RunRow>,
    pub values: Vec<SubjectValue>,
    pub analysis: DatasetAnalysis,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PhaseTime {
    pub phase: String,
    pub seconds: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StudyResults {
    pub config: StudyConfig,
    pub machine: MachineSide,
    pub datasets: Vec<DatasetResults>,
    pub claims: Vec<analysis::Claim>,
    pub timings: Vec<PhaseTime>,
}

impl StudyResults {
    /// The dataset of the main comparison (the first that is not the low-accuracy set).
    pub fn main_set(&self) -> Option<&DatasetResults> {
        self.datasets.iter().find(|d| !d.source.low_accuracy())
    }
    pub fn low_set(&self) -> Option<&DatasetResults> {
        self.datasets.iter().find(|d| d.source.low_accuracy())
    }
}

/// A progress bar for a phase of `len` units (hidden when progress is off or stderr is not a
/// terminal).
pub fn bar(show: bool, len: u64, what: &str) -> indicatif::ProgressBar {
    if !show {
        return indicatif::ProgressBar::hidden();
    }
    let b = indicatif::ProgressBar::new(len);
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{prefix:>12} [{bar:40}] {pos}/{len} {msg} ({elapsed})",
    ) {
        b.set_style(style.progress_chars("=> "));
    }
    b.set_prefix(what.to_string());
    b
}

/// Run the whole study (without writing outputs; see [`report::write_all`]).
pub fn run_study(cfg: &StudyConfig, machine: MachineSide) -> Result<StudyResults, StudyError> {
    cfg.validate()?;
    let mut timings = Vec::new();
    let t = Instant::now();
    let pb = bar(cfg.progress, cfg.datasets.len() as u64, "calibrating");
    let mut all_subjects = Vec::new();
    for d in &cfg.datasets {
        pb.set_message(d.name());
        all_subjects.push(subjects::subjects(d, cfg.master_seed)?);
        pb.inc(1);
    }
    pb.finish();
    timings.push(PhaseTime {
        phase: "subjects and calibration".into(),
        seconds: t.elapsed().as_secs_f64(),
    });

    let mut datasets = Vec::new();
    for (d, subj) in cfg.datasets.iter().zip(all_subjects) {
        let t = Instant::now();
        let schemes = runner::schemes_for(d.low_accuracy());
        let jobs = runner::jobs(subj.len(), &schemes, cfg.seeds_per_subject);
        let pb = bar(
            cfg.progress,
            jobs.len() as u64,
            &format!("runs {}", d.name()),
        );
        let rows = runner::run_all(
            &jobs,
            &subj,
            &machine,
            cfg.master_seed,
            cfg.steps,
            cfg.workers,
            &pb,
        )?;
        pb.finish();
        timings.push(PhaseTime {
            phase: format!(
                "runs {} ({} runs x {} steps)",
                d.name(),
                jobs.len(),
                cfg.steps
            ),
            seconds: t.elapsed().as_secs_f64(),
        });
        let t = Instant::now();
        let values = analysis::subject_values(&rows);
        let a = analysis::analyse(d.name(), d.low_accuracy(), &schemes, &subj, &rows, &values);
        timings.push(PhaseTime {
            phase: format!("statistics {}", d.name()),
            seconds: t.elapsed().as_secs_f64(),
        });
        datasets.push(DatasetResults {
            source: d.clone(),
            subjects: subj,
            rows,
            values,
            analysis: a,
        });
    }
    let main = datasets
        .iter()
        .find(|d| !d.source.low_accuracy())
        .map(|d| &d.analysis);
    let low = datasets
        .iter()
        .find(|d| d.source.low_accuracy())
        .map(|d| &d.analysis);
    let claims = analysis::claims(main, low);
    Ok(StudyResults {
        config: cfg.clone(),
        machine,
        datasets,
        claims,
        timings,
    })
}
