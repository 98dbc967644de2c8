//! BCI Competition IV dataset 2a (Graz; Tangermann et al. 2012): 9 subjects, files
//! `A0sT.gdf` (training session) and `A0sE.gdf` (evaluation session), 25 channels at 250 Hz
//! of which the 22 EEG channels are kept (the 3 `EOG-*` channels dropped).
//!
//! Events: 768 trial start (t = 0 s, fixation cross), 769/770/771/772 cue left hand / right
//! hand / feet / tongue (t = 2 s, cue shown for 1.25 s), 783 cue of unknown class (evaluation
//! files), 1023 rejected trial, 32766 new run. The evaluation labels come from the separate
//! `A0sE.mat` (variable `classlabel`, 1..4 in the same order), looked up beside the GDF file or
//! in a `true_labels/` folder beside it.
//!
//! Trial window: relative to the cue onset; the default [`DEFAULT_WINDOW`] starts 1.0 s after
//! the cue (t = 3 s, when the paradigm's motor-imagery period begins) and lasts 3.0 s (to
//! t = 6 s, when the cross disappears): 750 samples at 250 Hz. Trials marked rejected (1023)
//! are kept, as in the competition's evaluation (all 288 trials count); their number is logged.
//!
//! Classes to moves: left hand -> Left (0), right hand -> Right (1), tongue -> Up (2),
//! feet -> Down (3).

use super::gdf::{self, GdfFile};
use super::mat5::{self, MatArray};
use super::{check_epoch_budget, check_finite, read_bytes, window_start, IoError, Window};
use crate::{TrialOrigin, Trials};
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Session {
    /// `A0sT.gdf`: cues carry their class.
    Training,
    /// `A0sE.gdf`: cues are 783, labels from `A0sE.mat`.
    Evaluation,
}

impl Session {
    fn letter(self) -> char {
        match self {
            Session::Training => 'T',
            Session::Evaluation => 'E',
        }
    }
}

/// 3 s of imagery from 1 s after the cue (t = 3..6 s of the trial).
pub const DEFAULT_WINDOW: Window = Window {
    offset_s: 1.0,
    length_s: 3.0,
};

pub const EV_TRIAL_START: u16 = 768;
pub const EV_LEFT: u16 = 769;
pub const EV_RIGHT: u16 = 770;
pub const EV_FEET: u16 = 771;
pub const EV_TONGUE: u16 = 772;
pub const EV_UNKNOWN_CUE: u16 = 783;
pub const EV_REJECTED: u16 = 1023;
pub const EV_NEW_RUN: u16 = 32766;

/// The labels of the 22 EEG channels in the competition files, and their 10-20 names (from
/// the dataset description's montage figure).
const FILE_LABELS: [&str; 22] = [
    "EEG-Fz", "EEG-0", "EEG-1", "EEG-2", "EEG-3", "EEG-4", "EEG-5", "EEG-C3", "EEG-6", "EEG-Cz",
    "EEG-7", "EEG-C4", "EEG-8", "EEG-9", "EEG-10", "EEG-11", "EEG-12", "EEG-13", "EEG-14",
    "EEG-Pz", "EEG-15", "EEG-16",
];
pub const CHANNELS: [&str; 22] = [
    "Fz", "FC3", "FC1", "FCz", "FC2", "FC4", "C5", "C3", "C1", "Cz", "C2", "C4", "C6", "CP3",
    "CP1", "CPz", "CP2", "CP4", "P1", "Pz", "P2", "POz",
];

/// Cue event type -> class (move) index.
pub fn class_of_cue(typ: u16) -> Option<u8> {
    match typ {
        EV_LEFT => Some(0),
        EV_RIGHT => Some(1),
        EV_TONGUE => Some(2),
        EV_FEET => Some(3),
        _ => None,
    }
}

/// `classlabel` value (1 left, 2 right, 3 feet, 4 tongue) -> class (move) index.
pub fn class_of_label(v: f64) -> Option<u8> {
    match v {
        1.0 => Some(0),
        2.0 => Some(1),
        3.0 => Some(3),
        4.0 => Some(2),
        _ => None,
    }
}

/// Reads one subject's session. `path` is the `A0s{T,E}.gdf` file, or a folder holding
/// exactly one GDF file of that session.
pub fn read_subject(path: &Path, session: Session, window: Window) -> Result<Trials, IoError> {
    Ok(read_subject_with_origins(path, session, window)?.0)
}

/// [`read_subject`] and each trial's origin: its run (the count of run markers, event 32766,
/// at or before its cue; 1 in a file without them) and its cue's sample.
pub fn read_subject_with_origins(
    path: &Path,
    session: Session,
    window: Window,
) -> Result<(Trials, Vec<TrialOrigin>), IoError> {
    let gdf_path = if path.is_dir() {
        single_gdf(path, session)?
    } else {
        path.to_path_buf()
    };
    read_gdf(&gdf_path, session, window)
}

/// Reads subject `subject` (1..=9) of `session` from a folder holding the competition files.
pub fn read_subject_n(
    dir: &Path,
    subject: u8,
    session: Session,
    window: Window,
) -> Result<Trials, IoError> {
    Ok(read_gdf(
        &dir.join(format!("A{subject:02}{}.gdf", session.letter())),
        session,
        window,
    )?
    .0)
}

fn single_gdf(dir: &Path, session: Session) -> Result<PathBuf, IoError> {
    let entries = std::fs::read_dir(dir).map_err(|source| IoError::Open {
        path: dir.to_path_buf(),
        source,
    })?;
    let suffix = format!("{}.gdf", session.letter());
    let mut found: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.len() == 8 && n.starts_with('A') && n.ends_with(&suffix))
        })
        .collect();
    found.sort();
    match found.len() {
        1 => Ok(found.remove(0)),
        0 => Err(IoError::NotFound {
            path: dir.to_path_buf(),
            detail: format!("no A0?{suffix} file in this folder"),
        }),
        _ => Err(IoError::NotFound {
            path: dir.to_path_buf(),
            detail: format!(
                "{} files match A0?{suffix} ({found:?}); pass one file, or use read_subject_n",
                found.len()
            ),
        }),
    }
}

fn labels_path(gdf_path: &Path) -> Result<PathBuf, IoError> {
    let stem = gdf_path
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("A01E");
    let name = format!("{stem}.mat");
    let dir = gdf_path.parent().unwrap_or(Path::new("."));
    let candidates = [dir.join(&name), dir.join("true_labels").join(&name)];
    candidates
        .iter()
        .find(|p| p.is_file())
        .cloned()
        .ok_or_else(|| IoError::NotFound {
            path: gdf_path.to_path_buf(),
            detail: format!(
                "evaluation labels not found: looked for {:?}; download the true labels (A0sE.mat) of BCI IV 2a",
                candidates
            ),
        })
}

fn read_gdf(
    gdf_path: &Path,
    session: Session,
    window: Window,
) -> Result<(Trials, Vec<TrialOrigin>), IoError> {
    let bytes = read_bytes(gdf_path)?;
    match session {
        Session::Training => from_gdf_with_labels(&bytes, None, session, window, gdf_path),
        Session::Evaluation => {
            let lp = labels_path(gdf_path)?;
            let lb = read_bytes(&lp)?;
            let labels = labels_from_bytes(&lb, &lp)?;
            from_gdf_with_labels(&bytes, Some(&labels), session, window, gdf_path)
        }
    }
}

/// The `classlabel` vector of an `A0sE.mat` file, as class (move) indices.
pub fn labels_from_bytes(bytes: &[u8], src: &Path) -> Result<Vec<u8>, IoError> {
    let vars = mat5::parse(bytes, src)?;
    let n = match mat5::find(&vars, "classlabel") {
        Some(MatArray::Numeric(n)) => n,
        Some(other) => {
            return Err(IoError::Format {
                path: src.to_path_buf(),
                format: "BCI IV 2a labels",
                detail: format!(
                    "classlabel is a {}, expected a numeric vector",
                    other.kind()
                ),
            })
        }
        None => {
            return Err(IoError::NotFound {
                path: src.to_path_buf(),
                detail: "no variable 'classlabel'".into(),
            })
        }
    };
    (0..n.len())
        .map(|i| {
            let v = n.get(i).unwrap_or(f64::NAN);
            class_of_label(v).ok_or_else(|| IoError::Format {
                path: src.to_path_buf(),
                format: "BCI IV 2a labels",
                detail: format!("classlabel({}) = {v}, expected 1, 2, 3 or 4", i + 1),
            })
        })
        .collect()
}

/// Parses a session held in memory. For [`Session::Evaluation`], `labels` holds the bytes of
/// the `A0sE.mat` file.
pub fn from_bytes(
    gdf_bytes: &[u8],
    labels: Option<&[u8]>,
    session: Session,
    window: Window,
    src: &Path,
) -> Result<Trials, IoError> {
    let l = match labels {
        Some(b) => Some(labels_from_bytes(b, src)?),
        None => None,
    };
    Ok(from_gdf_with_labels(gdf_bytes, l.as_deref(), session, window, src)?.0)
}

fn from_gdf_with_labels(
    gdf_bytes: &[u8],
    labels: Option<&[u8]>,
    session: Session,
    window: Window,
    src: &Path,
) -> Result<(Trials, Vec<TrialOrigin>), IoError> {
    let g = gdf::parse(gdf_bytes, src)?;
    let sel: Vec<usize> = (0..g.channels.len())
        .filter(|&c| !g.channels[c].label.to_ascii_uppercase().starts_with("EOG"))
        .collect();
    if sel.len() != 22 {
        return Err(IoError::Channels {
            path: src.to_path_buf(),
            detail: format!(
                "{} non-EOG channels ({:?}); BCI IV 2a has 22 EEG channels",
                sel.len(),
                sel.iter()
                    .map(|&c| g.channels[c].label.as_str())
                    .collect::<Vec<_>>()
            ),
        });
    }
    let labels_in_file: Vec<&str> = sel.iter().map(|&c| g.channels[c].label.as_str()).collect();
    let channels: Vec<String> = if labels_in_file == FILE_LABELS {
        CHANNELS.iter().map(|s| s.to_string()).collect()
    } else {
        labels_in_file
            .iter()
            .map(|l| l.strip_prefix("EEG-").unwrap_or(l).to_string())
            .collect()
    };
    let spr = g.channels[sel[0]].spr;
    if spr == 0 {
        return Err(IoError::Inconsistent {
            path: src.to_path_buf(),
            detail: format!(
                "channel {} has 0 samples per data record: the header is corrupt",
                g.channels[sel[0]].label
            ),
        });
    }
    if sel.iter().any(|&c| g.channels[c].spr != spr) {
        return Err(IoError::Inconsistent {
            path: src.to_path_buf(),
            detail: "EEG channels have different sampling rates".into(),
        });
    }
    let fs = spr as f64 / g.record_duration;
    let scale: Vec<f64> = sel
        .iter()
        .map(|&c| {
            g.channels[c].to_microvolts().unwrap_or_else(|| {
                tracing::warn!(file = %src.display(), channel = %g.channels[c].label,
                    unit = %g.channels[c].unit, "unknown unit, assuming microvolts");
                1.0
            })
        })
        .collect();

    let to_sample = |pos: u64| -> f64 {
        if g.event_rate > 0.0 && (g.event_rate - fs).abs() > 1e-9 {
            pos as f64 * fs / g.event_rate
        } else {
            pos as f64
        }
    };
    let mut cues: Vec<(u64, u16)> = g
        .events
        .iter()
        .filter(|e| match session {
            Session::Training => class_of_cue(e.typ).is_some(),
            Session::Evaluation => e.typ == EV_UNKNOWN_CUE,
        })
        .map(|e| (e.pos, e.typ))
        .collect();
    cues.sort_by_key(|c| c.0);
    if cues.is_empty() {
        let hint = match session {
            Session::Training => {
                "no cue events 769-772; an evaluation file (A0sE) needs Session::Evaluation"
            }
            Session::Evaluation => {
                "no cue events 783; a training file (A0sT) needs Session::Training"
            }
        };
        return Err(IoError::NotFound {
            path: src.to_path_buf(),
            detail: hint.into(),
        });
    }
    let classes: Vec<u8> = match session {
        Session::Training => cues.iter().filter_map(|c| class_of_cue(c.1)).collect(),
        Session::Evaluation => {
            let l = labels.ok_or_else(|| IoError::NotFound {
                path: src.to_path_buf(),
                detail: "evaluation session needs the A0sE.mat labels".into(),
            })?;
            if l.len() != cues.len() {
                return Err(IoError::Inconsistent {
                    path: src.to_path_buf(),
                    detail: format!(
                        "{} unknown-class cues (783) but the labels file has {} labels",
                        cues.len(),
                        l.len()
                    ),
                });
            }
            l.to_vec()
        }
    };
    let rejected = g.events.iter().filter(|e| e.typ == EV_REJECTED).count();
    if rejected > 0 {
        tracing::info!(file = %src.display(), rejected, "trials marked rejected (1023) kept");
    }

    let (off, len) = window.samples(fs, src)?;
    let total = g.n_samples(sel[0]);
    // Cue positions come from the file: an event at 2^32 - 1 or an event-table rate of
    // 1e-45 Hz puts the window anywhere up to infinity, so it is placed with checked arithmetic.
    let fits = |pos: u64| window_start(to_sample(pos), off, len, total);
    let n_fit = cues.iter().filter(|c| fits(c.0).is_some()).count();
    let values = check_epoch_budget(n_fit, sel.len(), len, total, src)?;
    let mut data = Vec::with_capacity(values);
    let mut out_labels = Vec::with_capacity(n_fit);
    let mut origins = Vec::with_capacity(n_fit);
    let mut run_marks: Vec<u64> = g
        .events
        .iter()
        .filter(|e| e.typ == EV_NEW_RUN)
        .map(|e| e.pos)
        .collect();
    run_marks.sort_unstable();
    let mut dropped = 0usize;
    for (&(pos, _), &class) in cues.iter().zip(&classes) {
        let Some(start) = fits(pos) else {
            dropped += 1;
            continue;
        };
        let marks = run_marks.partition_point(|&m| m <= pos);
        // The window fits: `window_start` checked the rounded onset is within 2^53.
        let onset = to_sample(pos).round();
        origins.push(TrialOrigin {
            run: if run_marks.is_empty() {
                1
            } else {
                u32::try_from(marks).unwrap_or(u32::MAX)
            },
            onset_sample: onset as i64,
            onset_s: onset / fs,
        });
        for (k, &c) in sel.iter().enumerate() {
            for s in start..start + len {
                let v = physical(&g, c, s, src)? * scale[k];
                data.push(check_finite(v, src, &g.channels[c].label, s)?);
            }
        }
        out_labels.push(class);
    }
    if dropped > 0 {
        tracing::warn!(file = %src.display(), dropped, "trials whose window leaves the recording dropped");
    }
    if out_labels.is_empty() {
        return Err(IoError::NotFound {
            path: src.to_path_buf(),
            detail: format!("no trial window fits in the recording ({dropped} dropped)"),
        });
    }
    let t = Trials {
        fs,
        channels,
        n_samples: len,
        data,
        labels: out_labels,
    };
    Ok((t, origins))
}

fn physical(g: &GdfFile<'_>, c: usize, s: usize, src: &Path) -> Result<f64, IoError> {
    g.physical(c, s).ok_or_else(|| IoError::Truncated {
        path: src.to_path_buf(),
        detail: format!(
            "sample {s} of channel {} is past the data",
            g.channels[c].label
        ),
    })
}
