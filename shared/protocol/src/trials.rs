//! The common form of every dataset once epoched: equal-length trials with labels.
//! Every reader (synthetic, Kaya .mat, BCI IV 2a .gdf, EEGMMIDB .edf) produces a [`Trials`],
//! and the decoder takes them: the arrays between the dataset readers (copilot-eeg-files), the
//! synthetic generator (copilot-human) and the decoder (copilot-decoder), which know nothing of
//! each other.

use serde::{Deserialize, Serialize};

/// Motor-imagery class, as the four moves of the grid consume them. The mapping from each
/// dataset's classes to these is documented in docs/DESIGN.md ("Imagery to moves").
pub const N_CLASSES: usize = 4;

/// Epoched EEG of one subject.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trials {
    /// Sampling rate in Hz.
    pub fs: f64,
    /// Channel labels, in the order of the data.
    pub channels: Vec<String>,
    /// Samples per trial.
    pub n_samples: usize,
    /// Trial-major, then channel, then sample: `data[(t * n_channels + c) * n_samples + s]`,
    /// in microvolts.
    pub data: Vec<f32>,
    /// Class index per trial, `0..N_CLASSES`, equal to the grid move index it drives.
    pub labels: Vec<u8>,
}

impl Trials {
    pub fn n_trials(&self) -> usize {
        self.labels.len()
    }

    pub fn n_channels(&self) -> usize {
        self.channels.len()
    }

    /// The samples of channel `c` of trial `t`.
    pub fn channel(&self, t: usize, c: usize) -> &[f32] {
        let n = self.n_samples;
        let start = (t * self.n_channels() + c) * n;
        &self.data[start..start + n]
    }
}

/// Where one epoch was cut from: its recording run and its cue in that run's recording. The
/// readers give one per trial, in trial order, beside the [`Trials`] (which stay as they are:
/// they are an artifact's payload); the calibration's leave-one-run-out folds and its
/// posteriors CSV use them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrialOrigin {
    /// The run as the dataset numbers it: EEGMMIDB the `Ryy` of the file (4, 6, ..., 14),
    /// BCI IV 2a the count of run markers (event 32766) up to the cue (1 for a file without
    /// them), Kaya 1 (a file is one recording).
    pub run: u32,
    /// The cue's sample index in the run's recording, at the trials' rate (rounded to the
    /// nearest sample; negative only for a cue annotated before the recording starts).
    pub onset_sample: i64,
    /// The cue's time in seconds from the start of the run's recording.
    pub onset_s: f64,
}
