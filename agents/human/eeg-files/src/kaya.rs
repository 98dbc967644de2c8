//! Kaya et al. 2018 ("A large electroencephalographic motor imagery dataset for
//! electroencephalographic brain computer interfaces"), HaLT paradigm, MATLAB level-5 files.
//!
//! Each file holds a struct `o` with (at least) `data` (nS x 22, microvolts), `marker`
//! (nS x 1), `sampFreq`, `chnames` (cell of 22 strings) and `nS`; fields are found by name,
//! so extra fields (`id`, `tag`, `binsuV`, ...) are ignored.
//!
//! Markers: 1 left hand, 2 right hand, 3 passive, 4 left leg, 5 tongue, 6 right leg,
//! 0 blank, 91/92/99 non-task. A trial starts at a sample where the marker changes to one of
//! the four used codes and lasts [`TRIAL_S`] seconds; a trial that would run past the end of
//! the recording is dropped (logged). Classes map to moves as
//! left hand (1) -> Left (0), right hand (2) -> Right (1), left leg (4) -> Up (2),
//! right leg (6) -> Down (3).
//!
//! The paper's 19 channels are kept by name, in [`CHANNELS`] order (A1, A2 and X5 dropped).
//! Memory: [`read_file`] holds the struct's bytes once (inflated if the file is compressed,
//! never the compressed copy too) plus the extracted trials; the full 22-channel recording is
//! never converted.

use super::mat5::{self, MatArray, Numeric, MX_DOUBLE, MX_SINGLE};
use super::{check_epoch_budget, check_finite, IoError};
use crate::{TrialOrigin, Trials};
use std::path::Path;

/// The paper's 19 channels, in the paper's order.
pub const CHANNELS: [&str; 19] = [
    "Fp1", "Fp2", "F3", "F4", "C3", "C4", "P3", "P4", "O1", "O2", "F7", "F8", "T3", "T4", "T5",
    "T6", "Fz", "Cz", "Pz",
];

/// Trial length in seconds, as in the paper.
pub const TRIAL_S: f64 = 1.0;

/// Marker code -> class (move) index.
pub fn class_of_marker(m: f64) -> Option<u8> {
    match m {
        1.0 => Some(0),
        2.0 => Some(1),
        4.0 => Some(2),
        6.0 => Some(3),
        _ => None,
    }
}

/// Reads one Kaya HaLT recording.
pub fn read_file(path: &Path) -> Result<Trials, IoError> {
    Ok(read_file_with_origins(path)?.0)
}

/// [`read_file`] and each trial's origin: run 1 (a file is one recording) and the sample where
/// its marker starts.
pub fn read_file_with_origins(path: &Path) -> Result<(Trials, Vec<TrialOrigin>), IoError> {
    from_vars(&mat5::parse_file(path)?, path)
}

fn fmt(src: &Path, detail: String) -> IoError {
    IoError::Format {
        path: src.to_path_buf(),
        format: "Kaya HaLT (struct o)",
        detail,
    }
}

fn numeric<'v, 'a>(
    o: &'v MatArray<'a>,
    name: &str,
    src: &Path,
) -> Result<&'v Numeric<'a>, IoError> {
    match o.field(name) {
        Some(MatArray::Numeric(n)) if !n.complex => Ok(n),
        Some(MatArray::Numeric(_)) => Err(fmt(src, format!("field o.{name} is complex"))),
        Some(other) => Err(fmt(
            src,
            format!(
                "field o.{name} is a {}, expected a numeric array",
                other.kind()
            ),
        )),
        None => Err(IoError::NotFound {
            path: src.to_path_buf(),
            detail: format!("struct o has no field '{name}'"),
        }),
    }
}

fn scalar(o: &MatArray<'_>, name: &str, src: &Path) -> Result<f64, IoError> {
    let n = numeric(o, name, src)?;
    match n.scalar() {
        Some(v) if v.is_finite() => Ok(v),
        Some(v) => Err(fmt(src, format!("field o.{name} is {v}"))),
        None => Err(fmt(
            src,
            format!(
                "field o.{name} should be a scalar, has dimensions {:?}",
                n.dims
            ),
        )),
    }
}

fn channel_names(o: &MatArray<'_>, src: &Path) -> Result<Vec<String>, IoError> {
    match o.field("chnames") {
        Some(MatArray::Cell { items, .. }) => items
            .iter()
            .enumerate()
            .map(|(k, it)| {
                it.as_text().map(|s| s.trim().to_string()).ok_or_else(|| {
                    fmt(
                        src,
                        format!("o.chnames{{{}}} is a {}, expected text", k + 1, it.kind()),
                    )
                })
            })
            .collect(),
        Some(c @ MatArray::Char { .. }) => Ok(c
            .as_text()
            .unwrap_or_default()
            .lines()
            .map(|l| l.trim().to_string())
            .collect()),
        Some(other) => Err(fmt(
            src,
            format!(
                "o.chnames is a {}, expected a cell of strings",
                other.kind()
            ),
        )),
        None => Err(IoError::NotFound {
            path: src.to_path_buf(),
            detail: "struct o has no field 'chnames'".into(),
        }),
    }
}

/// Parses a Kaya recording held in memory; `src` names it in errors.
pub fn from_bytes(bytes: &[u8], src: &Path) -> Result<Trials, IoError> {
    Ok(from_vars(&mat5::parse(bytes, src)?, src)?.0)
}

fn from_vars(
    vars: &[mat5::Variable<'_>],
    src: &Path,
) -> Result<(Trials, Vec<TrialOrigin>), IoError> {
    let o = mat5::find(vars, "o").ok_or_else(|| IoError::NotFound {
        path: src.to_path_buf(),
        detail: format!(
            "no variable 'o' (variables: {:?}); is this a Kaya 2018 HaLT file?",
            vars.iter().map(|v| v.name.as_str()).collect::<Vec<_>>()
        ),
    })?;
    match o {
        MatArray::Struct { dims, .. }
            if dims.iter().try_fold(1usize, |n, &d| n.checked_mul(d)) == Some(1) => {}
        other => {
            return Err(fmt(
                src,
                format!("variable o is a {}, expected a 1x1 struct", other.kind()),
            ))
        }
    }

    let fs = scalar(o, "sampFreq", src)?;
    if !(fs > 0.0 && fs <= 1e6) {
        return Err(fmt(
            src,
            format!("o.sampFreq = {fs} Hz is not a sampling rate"),
        ));
    }
    let ns_field = scalar(o, "nS", src)?;
    let names = channel_names(o, src)?;
    let data = numeric(o, "data", src)?;
    if data.class != MX_DOUBLE && data.class != MX_SINGLE {
        return Err(fmt(
            src,
            format!("o.data has class {}, expected double or single", data.class),
        ));
    }
    let marker = numeric(o, "marker", src)?;

    let (rows, cols) = match data.dims.as_slice() {
        [r, c] => (*r, *c),
        d => {
            return Err(fmt(
                src,
                format!("o.data has dimensions {d:?}, expected nS x 22"),
            ))
        }
    };
    if ns_field != rows as f64 {
        return Err(IoError::Inconsistent {
            path: src.to_path_buf(),
            detail: format!("o.nS = {ns_field} but o.data has {rows} rows"),
        });
    }
    if cols != names.len() {
        return Err(IoError::Inconsistent {
            path: src.to_path_buf(),
            detail: format!(
                "o.data has {cols} columns but o.chnames lists {} channels",
                names.len()
            ),
        });
    }
    if marker.len() != rows {
        return Err(IoError::Inconsistent {
            path: src.to_path_buf(),
            detail: format!(
                "o.marker has {} values but o.data has {rows} samples",
                marker.len()
            ),
        });
    }

    let mut cols_sel = Vec::with_capacity(CHANNELS.len());
    for want in CHANNELS {
        match names.iter().position(|n| n.eq_ignore_ascii_case(want)) {
            Some(i) => cols_sel.push(i),
            None => {
                return Err(IoError::Channels {
                    path: src.to_path_buf(),
                    detail: format!(
                        "channel {want} missing; the file has {names:?} and the paper's 19 channels are {CHANNELS:?}"
                    ),
                })
            }
        }
    }

    // fs is in (0, 1e6], so this is at most 1e6; below 0.5 Hz it rounds to no sample at all.
    let len = (TRIAL_S * fs).round() as usize;
    if len == 0 {
        return Err(fmt(
            src,
            format!("o.sampFreq = {fs} Hz gives trials of {TRIAL_S} s without a single sample"),
        ));
    }
    let mut onsets = Vec::new();
    let mut prev = f64::NAN;
    for i in 0..rows {
        let m = marker.get(i).unwrap_or(f64::NAN);
        if m != prev {
            if let Some(class) = class_of_marker(m) {
                onsets.push((i, class));
            }
        }
        prev = m;
    }
    let total = onsets.len();
    onsets.retain(|&(i, _)| i.checked_add(len).is_some_and(|end| end <= rows));
    if onsets.len() < total {
        tracing::warn!(
            file = %src.display(),
            dropped = total - onsets.len(),
            "trials running past the end of the recording dropped"
        );
    }
    if onsets.is_empty() {
        return Err(IoError::NotFound {
            path: src.to_path_buf(),
            detail:
                "no trial: o.marker never changes to 1, 2, 4 or 6 (left/right hand, left/right leg)"
                    .into(),
        });
    }

    let nch = CHANNELS.len();
    let values = check_epoch_budget(onsets.len(), nch, len, rows, src)?;
    let mut out = Vec::with_capacity(values);
    let mut labels = Vec::with_capacity(onsets.len());
    for &(start, class) in &onsets {
        for (k, &c) in cols_sel.iter().enumerate() {
            for s in start..start + len {
                let at = c.checked_mul(rows).and_then(|x| x.checked_add(s));
                let v = at
                    .and_then(|at| data.get(at))
                    .ok_or_else(|| IoError::Truncated {
                        path: src.to_path_buf(),
                        detail: format!("o.data ends before sample {s} of channel {}", CHANNELS[k]),
                    })?;
                out.push(check_finite(v, src, CHANNELS[k], s)?);
            }
        }
        labels.push(class);
    }
    let origins = onsets
        .iter()
        .map(|&(start, _)| TrialOrigin {
            run: 1,
            // start + len <= rows, a count of samples in memory: far below 2^63.
            onset_sample: start as i64,
            onset_s: start as f64 / fs,
        })
        .collect();
    let t = Trials {
        fs,
        channels: CHANNELS.iter().map(|s| s.to_string()).collect(),
        n_samples: len,
        data: out,
        labels,
    };
    Ok((t, origins))
}
