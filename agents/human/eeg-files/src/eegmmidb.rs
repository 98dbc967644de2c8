//! PhysioNet EEG Motor Movement/Imagery Database (Schalk et al. 2004), EDF+ files
//! `SxxxRyy.edf`, 64 channels at 160 Hz, annotations T0 (rest), T1, T2 (about 4.1 s each).
//!
//! Only the imagery runs are read: runs 4, 8, 12 (imagined left/right fist) and 6, 10, 14
//! (imagined both fists/both feet). Classes to moves:
//! runs 4/8/12 T1 left fist -> Left (0), T2 right fist -> Right (1);
//! runs 6/10/14 T1 both fists -> Up (2), T2 both feet -> Down (3).
//!
//! Trial window: relative to the annotation onset, by default 0..4 s (640 samples, the
//! imagery period minus its ragged last 0.1-0.2 s). Channel names are cleaned of the dots that
//! pad them to four characters ("C3.." -> "C3"); a subset can be chosen by name.
//!
//! The rest (T0) periods between the trials are read on request ([`read_rest_with`]) with the
//! same window and channels, labelled by the kind of their run ([`run_kind_label`]), for the
//! run-kind control (`copilot_human::run_kind`).

use super::edf::{self, EdfFile};
use super::{check_epoch_budget, check_finite, read_bytes, window_start, IoError, Window};
use crate::{TrialOrigin, Trials};
use std::path::{Path, PathBuf};

/// The imagery runs and whether each is a fists/feet run (else left/right fist).
pub const RUNS: [(u8, bool); 6] = [
    (4, false),
    (6, true),
    (8, false),
    (10, true),
    (12, false),
    (14, true),
];

pub const DEFAULT_WINDOW: Window = Window {
    offset_s: 0.0,
    length_s: 4.0,
};

#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    pub window: Window,
    /// Channel subset by cleaned name (case-insensitive), in the order given; None = all 64.
    pub channels: Option<Vec<String>>,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            window: DEFAULT_WINDOW,
            channels: None,
        }
    }
}

/// Annotation text -> class (move) index for a run.
pub fn class_of(annotation: &str, fists_feet_run: bool) -> Option<u8> {
    match (annotation.trim(), fists_feet_run) {
        ("T1", false) => Some(0),
        ("T2", false) => Some(1),
        ("T1", true) => Some(2),
        ("T2", true) => Some(3),
        _ => None,
    }
}

/// "Fc5." -> "Fc5", "C3.." -> "C3".
pub fn clean_label(l: &str) -> String {
    l.trim().trim_end_matches('.').to_string()
}

/// Reads the six imagery runs of the subject in `dir` with default options.
pub fn read_subject(dir: &Path) -> Result<Trials, IoError> {
    read_subject_with(dir, &Options::default())
}

/// The file of run `run` in `dir`: the one name ending in `R{run:02}.edf`.
pub fn run_file(dir: &Path, run: u8) -> Result<PathBuf, IoError> {
    let entries = std::fs::read_dir(dir).map_err(|source| IoError::Open {
        path: dir.to_path_buf(),
        source,
    })?;
    let suffix = format!("R{run:02}.edf");
    let mut found: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.ends_with(&suffix))
        })
        .collect();
    found.sort();
    match found.len() {
        1 => Ok(found.remove(0)),
        0 => Err(IoError::NotFound {
            path: dir.to_path_buf(),
            detail: format!("no file *{suffix} (imagery run {run}) in this folder"),
        }),
        _ => Err(IoError::NotFound {
            path: dir.to_path_buf(),
            detail: format!(
                "several files end in {suffix}: {found:?}; keep one subject per folder"
            ),
        }),
    }
}

pub fn read_subject_with(dir: &Path, opts: &Options) -> Result<Trials, IoError> {
    Ok(read_subject_with_origins(dir, opts)?.0)
}

/// [`read_subject_with`] and each trial's run (4, 6, ..., 14) and cue onset in its run's file
/// (the T1/T2 annotation's onset).
pub fn read_subject_with_origins(
    dir: &Path,
    opts: &Options,
) -> Result<(Trials, Vec<TrialOrigin>), IoError> {
    let mut all: Option<Trials> = None;
    let mut origins = Vec::new();
    for (run, ff) in RUNS {
        let path = run_file(dir, run)?;
        let bytes = read_bytes(&path)?;
        let (t, o) = epochs_from_bytes(&bytes, opts, &path, "T1/T2", u32::from(run), |text| {
            class_of(text, ff)
        })?;
        origins.extend(o);
        all = Some(match all {
            None => t,
            Some(acc) => append(acc, t, path)?,
        });
    }
    let all = all.ok_or_else(|| IoError::NotFound {
        path: dir.to_path_buf(),
        detail: "no imagery runs".into(),
    })?;
    Ok((all, origins))
}

/// The trials of one run held in memory; `fists_feet_run` is true for runs 6/10/14.
pub fn run_from_bytes(
    bytes: &[u8],
    fists_feet_run: bool,
    opts: &Options,
    src: &Path,
) -> Result<Trials, IoError> {
    let (t, _) = epochs_from_bytes(bytes, opts, src, "T1/T2", 0, |text| {
        class_of(text, fists_feet_run)
    })?;
    Ok(t)
}

/// Label of a rest (T0) period by the kind of its run: 0 for a left/right-fist run (4/8/12),
/// 1 for a fists/feet run (6/10/14).
pub fn run_kind_label(fists_feet_run: bool) -> u8 {
    u8::from(fists_feet_run)
}

/// The rest (T0) periods of one run held in memory, epoched with the same window and channels
/// as the imagery trials, each labelled [`run_kind_label`]`(fists_feet_run)`.
pub fn rest_from_bytes(
    bytes: &[u8],
    fists_feet_run: bool,
    opts: &Options,
    src: &Path,
) -> Result<Trials, IoError> {
    let label = run_kind_label(fists_feet_run);
    let (t, _) = epochs_from_bytes(bytes, opts, src, "T0", 0, |text| {
        (text.trim() == "T0").then_some(label)
    })?;
    Ok(t)
}

/// The rest (T0) periods of the six imagery runs of the subject in `dir`, labelled by run kind
/// ([`run_kind_label`]), in run order 4, 6, 8, 10, 12, 14.
pub fn read_rest_with(dir: &Path, opts: &Options) -> Result<Trials, IoError> {
    let mut all: Option<Trials> = None;
    for (run, ff) in RUNS {
        let path = run_file(dir, run)?;
        let bytes = read_bytes(&path)?;
        let t = rest_from_bytes(&bytes, ff, opts, &path)?;
        all = Some(match all {
            None => t,
            Some(acc) => append(acc, t, path)?,
        });
    }
    all.ok_or_else(|| IoError::NotFound {
        path: dir.to_path_buf(),
        detail: "no imagery runs".into(),
    })
}

/// `acc` followed by the trials of `t` (read from `path`), which must have the same shape.
fn append(mut acc: Trials, t: Trials, path: PathBuf) -> Result<Trials, IoError> {
    if let Some(detail) = shape_difference(&acc, &t) {
        return Err(IoError::Inconsistent { path, detail });
    }
    acc.data.extend_from_slice(&t.data);
    acc.labels.extend_from_slice(&t.labels);
    Ok(acc)
}

/// What differs between the trials of a run (`t`) and those of the earlier runs (`acc`), naming
/// the field: the first differing channel label (its index, found and expected), the channel
/// count, the sampling rate or the epoch length. `None`: the same shape.
fn shape_difference(acc: &Trials, t: &Trials) -> Option<String> {
    if let Some((i, (found, expected))) = t
        .channels
        .iter()
        .zip(&acc.channels)
        .enumerate()
        .find(|(_, (f, e))| f != e)
    {
        return Some(format!(
            "channel {} is labelled {found:?}, the earlier runs' channel {} {expected:?}",
            i + 1,
            i + 1
        ));
    }
    if t.channels.len() != acc.channels.len() {
        return Some(format!(
            "{} channels, the earlier runs {}",
            t.channels.len(),
            acc.channels.len()
        ));
    }
    if t.fs != acc.fs {
        return Some(format!(
            "sampling rate {} Hz, the earlier runs {} Hz",
            t.fs, acc.fs
        ));
    }
    if t.n_samples != acc.n_samples {
        return Some(format!(
            "epochs of {} samples, the earlier runs' of {}",
            t.n_samples, acc.n_samples
        ));
    }
    None
}

/// The epochs of every annotation `label_of` maps to a label, with their origins in run `run`;
/// `what` names the annotations in the error when there is none.
fn epochs_from_bytes(
    bytes: &[u8],
    opts: &Options,
    src: &Path,
    what: &str,
    run: u32,
    label_of: impl Fn(&str) -> Option<u8>,
) -> Result<(Trials, Vec<TrialOrigin>), IoError> {
    let f = edf::parse(bytes, src)?;
    let eeg: Vec<usize> = (0..f.signals.len())
        .filter(|&s| !f.signals[s].annotation)
        .collect();
    if eeg.is_empty() {
        return Err(IoError::Channels {
            path: src.to_path_buf(),
            detail: "no EEG signal".into(),
        });
    }
    let names: Vec<String> = eeg
        .iter()
        .map(|&s| clean_label(&f.signals[s].label))
        .collect();
    let sel: Vec<(usize, String)> = match &opts.channels {
        None => eeg.iter().copied().zip(names.iter().cloned()).collect(),
        Some(want) => want
            .iter()
            .map(|w| {
                names
                    .iter()
                    .position(|n| n.eq_ignore_ascii_case(w.trim()))
                    .map(|i| (eeg[i], names[i].clone()))
                    .ok_or_else(|| IoError::Channels {
                        path: src.to_path_buf(),
                        detail: format!("channel {w:?} not in the recording; it has {names:?}"),
                    })
            })
            .collect::<Result<_, _>>()?,
    };
    if sel.is_empty() {
        return Err(IoError::Config {
            path: src.to_path_buf(),
            detail: "empty channel selection".into(),
        });
    }
    let spr = f.signals[sel[0].0].spr;
    if spr == 0 {
        return Err(IoError::Inconsistent {
            path: src.to_path_buf(),
            detail: format!(
                "signal {} has 0 samples per data record: the header is corrupt",
                sel[0].1
            ),
        });
    }
    if sel.iter().any(|(s, _)| f.signals[*s].spr != spr) {
        return Err(IoError::Inconsistent {
            path: src.to_path_buf(),
            detail: "selected channels have different sampling rates".into(),
        });
    }
    let fs = spr as f64 / f.record_duration;
    let scale: Vec<f64> = sel
        .iter()
        .map(|(s, n)| {
            f.signals[*s].to_microvolts().unwrap_or_else(|| {
                tracing::warn!(file = %src.display(), channel = %n, unit = %f.signals[*s].unit,
                    "unknown unit, assuming microvolts");
                1.0
            })
        })
        .collect();
    let (off, len) = opts.window.samples(fs, src)?;
    let total = f.n_samples(sel[0].0);
    // Onsets come from the file's annotations (any finite number of seconds, +-1e308 included):
    // the window is placed with checked arithmetic.
    let fits = |onset: f64| window_start(onset * fs, off, len, total);
    let n_fit = f
        .annotations
        .iter()
        .filter(|a| label_of(&a.text).is_some() && fits(a.onset).is_some())
        .count();
    let values = check_epoch_budget(n_fit, sel.len(), len, total, src)?;
    let mut data = Vec::with_capacity(values);
    let mut labels = Vec::with_capacity(n_fit);
    let mut origins = Vec::with_capacity(n_fit);
    let mut dropped = 0usize;
    for a in &f.annotations {
        let Some(class) = label_of(&a.text) else {
            continue;
        };
        let Some(start) = fits(a.onset) else {
            dropped += 1;
            continue;
        };
        for (k, (s, name)) in sel.iter().enumerate() {
            for i in start..start + len {
                let v = sample(&f, *s, i, src)? * scale[k];
                data.push(check_finite(v, src, name, i)?);
            }
        }
        labels.push(class);
        // The window fits, so the onset is within the window's offset (|off| <= 1e12 samples)
        // of a sample of the recording: the cast is exact.
        origins.push(TrialOrigin {
            run,
            onset_sample: (a.onset * fs).round() as i64,
            onset_s: a.onset,
        });
    }
    if dropped > 0 {
        tracing::warn!(file = %src.display(), dropped, "trials whose window leaves the recording dropped");
    }
    if labels.is_empty() {
        return Err(IoError::NotFound {
            path: src.to_path_buf(),
            detail: format!("no {what} trial in this run"),
        });
    }
    let t = Trials {
        fs,
        channels: sel.into_iter().map(|(_, n)| n).collect(),
        n_samples: len,
        data,
        labels,
    };
    Ok((t, origins))
}

fn sample(f: &EdfFile<'_>, s: usize, i: usize, src: &Path) -> Result<f64, IoError> {
    f.physical(s, i).ok_or_else(|| IoError::Truncated {
        path: src.to_path_buf(),
        detail: format!("sample {i} of {} is past the data", f.signals[s].label),
    })
}
