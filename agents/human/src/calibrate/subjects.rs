//! Which subjects a calibration reads: the synthetic preset's, or those found under `--path`
//! for a real dataset, narrowed to `--subjects`; and the names that label their files.

use super::{CalibrateError, CalibrationRequest};
use copilot_eeg_files::discover::{self, Dataset};
use std::path::PathBuf;

/// One subject to load: its number and its recording (none for the synthetic generator).
pub(crate) struct Job {
    pub subject: u32,
    pub files: Vec<PathBuf>,
}

fn need_path(req: &CalibrationRequest, what: &str) -> Result<PathBuf, CalibrateError> {
    match &req.path {
        Some(p) if p.exists() => Ok(p.clone()),
        Some(p) => Err(CalibrateError::Options(format!(
            "--path {}: no such file or folder",
            p.display()
        ))),
        None => Err(CalibrateError::Options(format!(
            "--dataset {what} needs --path: where the recordings are"
        ))),
    }
}

/// Every subject of the dataset, or those asked for, in the order asked.
pub(crate) fn jobs(req: &CalibrationRequest) -> Result<Vec<Job>, CalibrateError> {
    let all: Vec<Job> = match req.dataset {
        None => {
            let n = req.preset.info().n_subjects as u32;
            (1..=n)
                .map(|subject| Job {
                    subject,
                    files: vec![],
                })
                .collect()
        }
        Some(real) => {
            let p = need_path(req, real.name())?;
            discover::subjects(real, &p, req.session)?
                .into_iter()
                .map(|s| Job {
                    subject: s.subject,
                    files: vec![s.path],
                })
                .collect()
        }
    };
    let Some(want) = &req.subjects else {
        return Ok(all);
    };
    let mut out = Vec::new();
    for &s in want {
        match all.iter().position(|j| j.subject == s) {
            Some(i) => out.push(Job {
                subject: s,
                files: all[i].files.clone(),
            }),
            None => {
                return Err(CalibrateError::Options(format!(
                    "--subjects: subject {s} not available; have {}",
                    all.iter()
                        .map(|j| j.subject.to_string())
                        .collect::<Vec<_>>()
                        .join(",")
                )))
            }
        }
    }
    Ok(out)
}

/// The dataset's name in the artifacts' file names: `synthetic-<preset>` or the real one's.
pub(crate) fn dataset_name(req: &CalibrationRequest) -> String {
    match req.dataset {
        None => format!("synthetic-{}", req.preset.name()),
        Some(real) => real.name().into(),
    }
}

/// The dataset's name in option errors (`--dataset synthetic`).
pub(crate) fn option_name(dataset: Option<Dataset>) -> &'static str {
    match dataset {
        None => "synthetic",
        Some(r) => r.name(),
    }
}

/// The four classes' names, in label order.
pub(crate) fn class_names(req: &CalibrationRequest) -> Vec<String> {
    let names: [&str; 4] = match req.dataset {
        None => req.preset.info().class_names,
        Some(Dataset::Kaya) => ["left hand", "right hand", "left leg", "right leg"],
        Some(Dataset::Bci2a) => ["left hand", "right hand", "tongue", "feet"],
        Some(Dataset::Eegmmidb) => ["left fist", "right fist", "both fists", "both feet"],
    };
    names.iter().map(|s| s.to_string()).collect()
}
