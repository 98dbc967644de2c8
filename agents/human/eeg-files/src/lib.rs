//! Readers and writers for the recorded motor-imagery datasets, and their discovery on disk.
//! Each reader produces a [`Trials`] (`copilot_protocol::trials`, the arrays the decoder takes) whose
//! class index is the grid move it drives (Left = 0, Right = 1, Up = 2, Down = 3).
//!
//! # Imagery to moves
//!
//! | dataset | Left (0) | Right (1) | Up (2) | Down (3) |
//! |---|---|---|---|---|
//! | Kaya 2018 HaLT (`kaya`) | left hand (marker 1) | right hand (2) | left leg (4) | right leg (6) |
//! | BCI IV 2a (`bci2a`) | left hand (769 / label 1) | right hand (770 / 2) | tongue (772 / 4) | feet (771 / 3) |
//! | EEGMMIDB (`eegmmidb`) | left fist (runs 4/8/12, T1) | right fist (4/8/12, T2) | both fists (6/10/14, T1) | both feet (6/10/14, T2) |
//!
//! Hands drive the horizontal moves because their lateralised mu/beta desynchronisation is
//! the most separable pair; the remaining two classes share the vertical axis.
//!
//! Every parser has a `&[u8]` entry point (used by the fuzz targets in `fuzz/`) and never
//! panics: any malformed input becomes an [`IoError`] naming the file and the problem.

pub mod bci2a;
pub mod discover;
pub mod edf;
pub mod edf_writer;
pub mod eegmmidb;
pub mod error;
pub mod gdf;
pub mod gdf_writer;
pub mod kaya;
pub mod mat5;
pub mod mat5_writer;

pub mod peer;

pub use copilot_protocol::trials::{TrialOrigin, Trials, N_CLASSES};
pub use error::IoError;

use std::path::Path;

/// A trial window relative to an event, in seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Window {
    /// Start of the window after the event onset (may be negative).
    pub offset_s: f64,
    /// Length of the window.
    pub length_s: f64,
}

impl Window {
    /// The window in samples at `fs`: (offset, length), both rounded to the nearest sample.
    pub(crate) fn samples(&self, fs: f64, src: &Path) -> Result<(i64, usize), IoError> {
        if !(self.offset_s.is_finite() && self.length_s.is_finite() && self.length_s > 0.0) {
            return Err(IoError::Config {
                path: src.to_path_buf(),
                detail: format!(
                    "trial window offset {} s, length {} s: the length must be positive and both finite",
                    self.offset_s, self.length_s
                ),
            });
        }
        let off = (self.offset_s * fs).round();
        let len = (self.length_s * fs).round();
        if !(1.0..=1e8).contains(&len) || off.abs() > 1e12 {
            return Err(IoError::Config {
                path: src.to_path_buf(),
                detail: format!(
                    "trial window offset {} s, length {} s at {fs} Hz gives {len} samples",
                    self.offset_s, self.length_s
                ),
            });
        }
        Ok((off as i64, len as usize))
    }
}

/// Refuses epochings whose output would dwarf the recording (trial windows overlapping many
/// times over, as corrupt event tables produce), so a small bad file cannot exhaust memory.
/// Returns the number of values the trials hold (`n_trials * n_channels * len`), for the
/// output's capacity: it is at most 4x the recording plus 1 Mi, so it fits in memory.
pub(crate) fn check_epoch_budget(
    n_trials: usize,
    n_channels: usize,
    len: usize,
    recording_samples: usize,
    src: &Path,
) -> Result<usize, IoError> {
    // u128 and saturating: no product of three usizes can make this check itself overflow.
    let out = (n_trials as u128)
        .saturating_mul(n_channels as u128)
        .saturating_mul(len as u128);
    let budget = (4 * n_channels as u128)
        .saturating_mul(recording_samples as u128)
        .saturating_add(1 << 20);
    match usize::try_from(out) {
        Ok(values) if out <= budget => Ok(values),
        _ => Err(IoError::Inconsistent {
            path: src.to_path_buf(),
            detail: format!(
                "{n_trials} trials of {len} samples would hold {out} values, more than 4x the \
                 recording ({recording_samples} samples per channel): the trial windows overlap \
                 too much (corrupt markers or events?)"
            ),
        }),
    }
}

/// The first sample of the trial window of an event at sample `at` (fractional, as a
/// position converted between rates or an onset in seconds times the rate gives), when the
/// window `[at + off, at + off + len)` lies inside the recording's `0..total` samples; None
/// when it does not. Every value here can come from a corrupt file (an event at 2^32 - 1, an
/// event rate of 1e-45 Hz that puts it at 1e54, an onset of -1e308 s), so nothing is cast or
/// added unchecked: a position that is not finite or beyond 2^53 never fits.
pub(crate) fn window_start(at: f64, off: i64, len: usize, total: usize) -> Option<usize> {
    let at = at.round();
    if !(at.is_finite() && at.abs() <= (1u64 << 53) as f64) {
        return None;
    }
    let start = (at as i64).checked_add(off)?;
    let start = usize::try_from(start).ok()?;
    let end = start.checked_add(len)?;
    (end <= total).then_some(start)
}

/// Read a whole file, naming it in the error.
pub(crate) fn read_bytes(path: &Path) -> Result<Vec<u8>, IoError> {
    std::fs::read(path).map_err(|source| IoError::Open {
        path: path.to_path_buf(),
        source,
    })
}

/// Checks a value that went into a trial, so NaN/Inf never reaches the decoder.
pub(crate) fn check_finite(
    v: f64,
    src: &Path,
    channel: &str,
    sample: usize,
) -> Result<f32, IoError> {
    let f = v as f32;
    if f.is_finite() {
        Ok(f)
    } else {
        Err(IoError::NonFinite {
            path: src.to_path_buf(),
            channel: channel.to_string(),
            sample,
            value: v,
        })
    }
}

/// Cursor over little/big-endian binary data that reports truncation instead of panicking.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Bytes<'a> {
    pub data: &'a [u8],
    pub big_endian: bool,
}

impl<'a> Bytes<'a> {
    pub fn le(data: &'a [u8]) -> Self {
        Bytes {
            data,
            big_endian: false,
        }
    }

    /// `len` bytes at `at`, or None when they run past the end.
    pub fn get(&self, at: usize, len: usize) -> Option<&'a [u8]> {
        let end = at.checked_add(len)?;
        self.data.get(at..end)
    }

    fn arr<const N: usize>(&self, at: usize) -> Option<[u8; N]> {
        let s = self.get(at, N)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        if self.big_endian {
            a.reverse();
        }
        Some(a)
    }

    pub fn u8(&self, at: usize) -> Option<u8> {
        self.data.get(at).copied()
    }
    pub fn u16(&self, at: usize) -> Option<u16> {
        self.arr::<2>(at).map(u16::from_le_bytes)
    }
    pub fn i16(&self, at: usize) -> Option<i16> {
        self.arr::<2>(at).map(i16::from_le_bytes)
    }
    pub fn u32(&self, at: usize) -> Option<u32> {
        self.arr::<4>(at).map(u32::from_le_bytes)
    }
    pub fn i32(&self, at: usize) -> Option<i32> {
        self.arr::<4>(at).map(i32::from_le_bytes)
    }
    pub fn u64(&self, at: usize) -> Option<u64> {
        self.arr::<8>(at).map(u64::from_le_bytes)
    }
    pub fn i64(&self, at: usize) -> Option<i64> {
        self.arr::<8>(at).map(i64::from_le_bytes)
    }
    pub fn f32(&self, at: usize) -> Option<f32> {
        self.arr::<4>(at).map(f32::from_le_bytes)
    }
    pub fn f64(&self, at: usize) -> Option<f64> {
        self.arr::<8>(at).map(f64::from_le_bytes)
    }
}

/// Fixed-width text field: Latin-1/ASCII, trailing spaces and NULs trimmed.
pub(crate) fn text(field: &[u8]) -> String {
    let s: String = field.iter().map(|&b| b as char).collect();
    s.trim_end_matches(['\0', ' ']).trim_start().to_string()
}

#[cfg(test)]
mod tests;
