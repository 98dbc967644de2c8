//! How a calibration's trials are made from their source, stored in the calibration artifact:
//! the recording (a reader and its files, or the synthetic generator and its seed), the trial
//! window, the channels and the band-pass.
//!
//! Why it is stored: the EEG source role re-reads the same trials to stream them
//! (`copilot_human::trials_of`: the reader's epochs in the window, every channel the reader
//! keeps), and the online decoder applies the same channel selection and band-pass to each
//! window it receives ([`Recipe::preprocess`]), so an online decode of a calibration trial
//! sees the very samples the calibration's features saw.
//!
//! This crate only describes the recording and applies the array steps (selection, band-pass):
//! reading the recording into trials is copilot-human's (`copilot_human::trials_of`), which
//! knows the readers and the generator.

use crate::error::DecoderError;
use crate::parallel::Threads;
use crate::preprocess::{self, BandPass};
use crate::Trials;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Where the trials come from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Recording {
    /// The embedded generator: `copilot_human::synthetic::generate(preset, subject, seed)`,
    /// `preset` by its name.
    Synthetic {
        preset: String,
        subject: u32,
        seed: u64,
    },
    /// A Kaya 2018 HaLT `.mat` file.
    Kaya { file: PathBuf },
    /// A BCI IV 2a `.gdf` file; `evaluation`: the `E` session (labels from its `.mat`).
    Bci2a { file: PathBuf, evaluation: bool },
    /// An EEGMMIDB subject folder (`S001`).
    Eegmmidb { dir: PathBuf },
}

/// A calibration's trials, from the recording to the features' input.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Recipe {
    pub recording: Recording,
    /// Seconds after the cue (`None`: the dataset's default window).
    pub window: Option<(f64, f64)>,
    /// Channels the features use, by name (`None`: every channel the reader keeps).
    pub channels: Option<Vec<String>>,
    pub bandpass: Option<BandPass>,
}

impl Recipe {
    /// The recording's trials as its reader gives them: default window, every channel, no
    /// band-pass.
    pub fn plain(recording: Recording) -> Recipe {
        Recipe {
            recording,
            window: None,
            channels: None,
            bandpass: None,
        }
    }

    /// The channel selection (`channels`), a copy of the named channels.
    pub fn select(&self, t: Trials) -> Result<Trials, DecoderError> {
        match &self.channels {
            Some(names) => preprocess::select_channels(&t, names),
            None => Ok(t),
        }
    }

    /// The band-pass (`bandpass`), per trial and channel.
    pub fn filter(&self, t: Trials, threads: Threads) -> Result<Trials, DecoderError> {
        match &self.bandpass {
            Some(bp) => preprocess::bandpass(&t, bp, threads),
            None => Ok(t),
        }
    }

    /// The channel selection, then the band-pass: what the features see of raw trials.
    pub fn preprocess(&self, t: Trials, threads: Threads) -> Result<Trials, DecoderError> {
        self.filter(self.select(t)?, threads)
    }
}
