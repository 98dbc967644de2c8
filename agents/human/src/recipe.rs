//! How a calibration's trials are made from their source, stored in the calibration artifact:
//! the recording (a reader and its files, or the synthetic generator and its seed), the trial
//! window, the channels and the band-pass.
//!
//! Why it is stored: the EEG source role re-reads the same trials to stream them
//! ([`Recipe::raw_trials`]: the reader's epochs in the window, every channel the reader
//! keeps), and the online decoder applies the same channel selection and band-pass to each
//! window it receives ([`Recipe::preprocess`]), so an online decode of a calibration trial
//! sees the very samples the calibration's features saw.

use crate::error::HumanError;
use crate::io::discover::Dataset;
use crate::io::{bci2a, eegmmidb, kaya, Window};
use crate::parallel::Threads;
use crate::preprocess::{self, BandPass};
use crate::synthetic::{self, Preset};
use crate::trials::Trials;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The cued imagery period of an EEGMMIDB trial: every T1/T2 annotation of the imagery runs
/// lasts 4.1 s (S001: all 90).
pub const EEGMMIDB_TRIAL_S: f64 = 4.1;

/// The imagery period of a BCI IV 2a trial: from the cue (t = 2 s) until the fixation cross
/// disappears (t = 6 s).
pub const BCI2A_TRIAL_S: f64 = 4.0;

/// Where the trials come from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Recording {
    /// The embedded generator: `synthetic::generate(preset, subject, seed)`.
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

impl Recording {
    /// The recording of a real dataset's file or folder (`evaluation`: BCI IV 2a's `E`
    /// session; ignored by the other datasets).
    pub fn of(kind: Dataset, path: &Path, evaluation: bool) -> Recording {
        let path = path.to_path_buf();
        match kind {
            Dataset::Kaya => Recording::Kaya { file: path },
            Dataset::Bci2a => Recording::Bci2a {
                file: path,
                evaluation,
            },
            Dataset::Eegmmidb => Recording::Eegmmidb { dir: path },
        }
    }

    /// The synthetic generator's subject.
    pub fn synthetic(preset: Preset, subject: u32, seed: u64) -> Recording {
        Recording::Synthetic {
            preset: preset.name().into(),
            subject,
            seed,
        }
    }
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

    /// The trial period (seconds after the cue) a window must lie in, and whether the reader
    /// places the window itself (else the epoch it returns, which starts at the cue, is
    /// cropped).
    pub fn trial_period(&self) -> Result<(f64, bool), HumanError> {
        Ok(match &self.recording {
            Recording::Synthetic { preset, .. } => {
                let i = preset_of(preset)?.info();
                (i.n_samples as f64 / i.fs, false)
            }
            Recording::Kaya { .. } => (kaya::TRIAL_S, false),
            Recording::Bci2a { .. } => (BCI2A_TRIAL_S, true),
            Recording::Eegmmidb { .. } => (EEGMMIDB_TRIAL_S, true),
        })
    }

    /// Checks the window against the dataset's trial before anything is read.
    pub fn check_window(&self) -> Result<(), HumanError> {
        if let Some((start, end)) = self.window {
            let (trial_s, _) = self.trial_period()?;
            preprocess::check_window(start, end, trial_s)?;
        }
        Ok(())
    }

    /// The reader's epochs in the window, every channel it keeps: what the EEG source streams.
    pub fn raw_trials(&self) -> Result<Trials, HumanError> {
        self.check_window()?;
        let t = match &self.recording {
            Recording::Synthetic {
                preset,
                subject,
                seed,
            } => synthetic::generate(preset_of(preset)?, *subject, *seed),
            Recording::Kaya { file } => kaya::read_file(file)?,
            Recording::Bci2a { file, evaluation } => {
                let session = if *evaluation {
                    bci2a::Session::Evaluation
                } else {
                    bci2a::Session::Training
                };
                bci2a::read_subject(file, session, self.reader_window(bci2a::DEFAULT_WINDOW))?
            }
            Recording::Eegmmidb { dir } => eegmmidb::read_subject_with(
                dir,
                &eegmmidb::Options {
                    window: self.reader_window(eegmmidb::DEFAULT_WINDOW),
                    channels: None,
                },
            )?,
        };
        let (_, reader_places_window) = self.trial_period()?;
        Ok(match self.window {
            Some((start, end)) if !reader_places_window => preprocess::crop(&t, start, end)?,
            _ => t,
        })
    }

    /// The channel selection (`channels`), a copy of the named channels.
    pub fn select(&self, t: Trials) -> Result<Trials, HumanError> {
        match &self.channels {
            Some(names) => preprocess::select_channels(&t, names),
            None => Ok(t),
        }
    }

    /// The band-pass (`bandpass`), per trial and channel.
    pub fn filter(&self, t: Trials, threads: Threads) -> Result<Trials, HumanError> {
        match &self.bandpass {
            Some(bp) => preprocess::bandpass(&t, bp, threads),
            None => Ok(t),
        }
    }

    /// The channel selection, then the band-pass: what the features see of raw trials.
    pub fn preprocess(&self, t: Trials, threads: Threads) -> Result<Trials, HumanError> {
        self.filter(self.select(t)?, threads)
    }

    /// What the EEG source streams: the raw trials on the calibration's channels (an
    /// amplifier montage set to the decoder's channels). The decoder then only filters.
    pub fn stream_trials(&self) -> Result<Trials, HumanError> {
        self.select(self.raw_trials()?)
    }

    /// The calibration's trials: [`Recipe::stream_trials`] then [`Recipe::filter`] (the
    /// same as [`Recipe::preprocess`] of the raw trials: selection is a copy).
    pub fn trials(&self, threads: Threads) -> Result<Trials, HumanError> {
        self.filter(self.stream_trials()?, threads)
    }

    /// The window a reader that places it is given (`default`: the dataset's).
    pub fn reader_window(&self, default: Window) -> Window {
        match self.window {
            Some((start, end)) => Window {
                offset_s: start,
                length_s: end - start,
            },
            None => default,
        }
    }
}

fn preset_of(name: &str) -> Result<Preset, HumanError> {
    Preset::from_name(name).ok_or_else(|| {
        HumanError::Config(format!(
            "synthetic preset '{name}' is unknown: use kaya or bci2a"
        ))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn synthetic_recipes_make_the_generator_s_trials() {
        let r = Recipe {
            recording: Recording::Synthetic {
                preset: "kaya".into(),
                subject: 2,
                seed: 5,
            },
            window: None,
            channels: None,
            bandpass: None,
        };
        assert_eq!(
            r.trials(Threads::ONE).unwrap(),
            synthetic::generate(Preset::Kaya, 2, 5)
        );
        let bad = Recipe {
            recording: Recording::Synthetic {
                preset: "nope".into(),
                subject: 2,
                seed: 5,
            },
            ..r
        };
        assert!(bad.raw_trials().unwrap_err().to_string().contains("nope"));
    }
}
