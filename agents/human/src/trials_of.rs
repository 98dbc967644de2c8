//! A recipe's recording made into trials (files to arrays): the dataset readers
//! (copilot-eeg-files) or the synthetic generator ([`crate::synthetic`]), then the recipe's
//! window, channel selection and band-pass (copilot-decoder). The decoder only describes the
//! recording ([`Recipe`], stored in the calibration artifact) and takes arrays; this is where
//! the two meet.
//!
//! Bring [`RecipeTrials`] (and [`RecordingOf`] for [`Recording::of`] and
//! [`Recording::synthetic`]) into scope to call them as methods of the recipe.

use crate::error::HumanError;
use crate::synthetic::{self, Preset};
use copilot_decoder::preprocess;
use copilot_decoder::recipe::{Recipe, Recording};
use copilot_decoder::{DecoderError, Threads, TrialOrigin, Trials};
use copilot_eeg_files::discover::Dataset;
use copilot_eeg_files::{bci2a, eegmmidb, kaya, Window};
use std::path::Path;

/// The cued imagery period of an EEGMMIDB trial: every T1/T2 annotation of the imagery runs
/// lasts 4.1 s (S001: all 90).
pub const EEGMMIDB_TRIAL_S: f64 = 4.1;

/// The imagery period of a BCI IV 2a trial: from the cue (t = 2 s) until the fixation cross
/// disappears (t = 6 s).
pub const BCI2A_TRIAL_S: f64 = 4.0;

/// The recording of a real dataset or of the generator, as [`Recording`] associated functions.
pub trait RecordingOf {
    /// The recording of a real dataset's file or folder (`evaluation`: BCI IV 2a's `E`
    /// session; ignored by the other datasets).
    fn of(kind: Dataset, path: &Path, evaluation: bool) -> Recording;
    /// The synthetic generator's subject.
    fn synthetic(preset: Preset, subject: u32, seed: u64) -> Recording;
}

impl RecordingOf for Recording {
    fn of(kind: Dataset, path: &Path, evaluation: bool) -> Recording {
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

    fn synthetic(preset: Preset, subject: u32, seed: u64) -> Recording {
        Recording::Synthetic {
            preset: preset.name().into(),
            subject,
            seed,
        }
    }
}

/// The trials of a [`Recipe`]: its recording read (or generated), windowed, its channels
/// selected and band-passed.
pub trait RecipeTrials {
    /// The trial period (seconds after the cue) a window must lie in, and whether the reader
    /// places the window itself (else the epoch it returns, which starts at the cue, is
    /// cropped).
    fn trial_period(&self) -> Result<(f64, bool), HumanError>;
    /// Checks the window against the dataset's trial before anything is read.
    fn check_window(&self) -> Result<(), HumanError>;
    /// The reader's epochs in the window, every channel it keeps: what the EEG source streams.
    fn raw_trials(&self) -> Result<Trials, HumanError>;
    /// [`RecipeTrials::raw_trials`] and, for a real recording, each trial's run and cue onset
    /// (`None` for the synthetic generator, whose trials come from no recording).
    fn raw_trials_with_origins(&self) -> Result<(Trials, Option<Vec<TrialOrigin>>), HumanError>;
    /// What the EEG source streams: the raw trials on the calibration's channels (an
    /// amplifier montage set to the decoder's channels). The decoder then only filters.
    fn stream_trials(&self) -> Result<Trials, HumanError>;
    /// The calibration's trials: [`RecipeTrials::stream_trials`] then [`Recipe::filter`] (the
    /// same as [`Recipe::preprocess`] of the raw trials: selection is a copy).
    fn trials(&self, threads: Threads) -> Result<Trials, HumanError>;
    /// The window a reader that places it is given (`default`: the dataset's).
    fn reader_window(&self, default: Window) -> Window;
}

impl RecipeTrials for Recipe {
    fn trial_period(&self) -> Result<(f64, bool), HumanError> {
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

    fn check_window(&self) -> Result<(), HumanError> {
        if let Some((start, end)) = self.window {
            let (trial_s, _) = self.trial_period()?;
            preprocess::check_window(start, end, trial_s)?;
        }
        Ok(())
    }

    fn raw_trials(&self) -> Result<Trials, HumanError> {
        Ok(self.raw_trials_with_origins()?.0)
    }

    fn raw_trials_with_origins(&self) -> Result<(Trials, Option<Vec<TrialOrigin>>), HumanError> {
        self.check_window()?;
        let (t, origins) = match &self.recording {
            Recording::Synthetic {
                preset,
                subject,
                seed,
            } => (
                synthetic::generate(preset_of(preset)?, *subject, *seed),
                None,
            ),
            Recording::Kaya { file } => {
                let (t, o) = kaya::read_file_with_origins(file)?;
                (t, Some(o))
            }
            Recording::Bci2a { file, evaluation } => {
                let session = if *evaluation {
                    bci2a::Session::Evaluation
                } else {
                    bci2a::Session::Training
                };
                let window = self.reader_window(bci2a::DEFAULT_WINDOW);
                let (t, o) = bci2a::read_subject_with_origins(file, session, window)?;
                (t, Some(o))
            }
            Recording::Eegmmidb { dir } => {
                let options = eegmmidb::Options {
                    window: self.reader_window(eegmmidb::DEFAULT_WINDOW),
                    channels: None,
                };
                let (t, o) = eegmmidb::read_subject_with_origins(dir, &options)?;
                (t, Some(o))
            }
        };
        let (_, reader_places_window) = self.trial_period()?;
        // A crop keeps every trial in its order: the origins still line up.
        let t = match self.window {
            Some((start, end)) if !reader_places_window => preprocess::crop(&t, start, end)?,
            _ => t,
        };
        Ok((t, origins))
    }

    fn stream_trials(&self) -> Result<Trials, HumanError> {
        Ok(self.select(self.raw_trials()?)?)
    }

    fn trials(&self, threads: Threads) -> Result<Trials, HumanError> {
        Ok(self.filter(self.stream_trials()?, threads)?)
    }

    fn reader_window(&self, default: Window) -> Window {
        match self.window {
            Some((start, end)) => Window {
                offset_s: start,
                length_s: end - start,
            },
            None => default,
        }
    }
}

fn preset_of(name: &str) -> Result<Preset, DecoderError> {
    Preset::from_name(name).ok_or_else(|| {
        DecoderError::Config(format!(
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
