//! The online decoder: the calibrated FC and BP decoders applied to one window of streamed EEG
//! at a time, inside the step loop.
//!
//! A window is `channels x samples` f32, channel-major, on the calibration's channels (the
//! EEG source streams those, [`crate::trials_of::RecipeTrials::stream_trials`]). The decoder band-passes
//! it as the calibration did, computes the FC and BP features of that one trial, z-scores them
//! with the calibration's statistics and takes each LDA's posterior.
//!
//! Which LDA: a window that replays calibration trial `i` (the source says so) is decoded by
//! the model of the fold that held `i` out, which is what the cross-validation did, so the
//! decoded outputs equal the calibration's stored out-of-fold outputs bit for bit and a run
//! with the online human equals the run that replays them. Any other window (a live stream)
//! is decoded by the LDA of all calibration trials.

use copilot_decoder::calibration::Calibration;
use copilot_decoder::cv;
use copilot_decoder::features::fc_bp_features;
use copilot_decoder::lda::LinearModel;
use copilot_decoder::model::FeatureModels;
use copilot_decoder::recipe::Recipe;
use copilot_decoder::scale::Standardiser;
use copilot_decoder::Threads;
use copilot_decoder::{DecoderError, Inconsistent};
use copilot_decoder::{Trials, N_CLASSES};
use nalgebra::DMatrix;

/// One feature set's decoder, ready to apply.
#[derive(Debug, Clone)]
struct SetDecoder {
    scale: Standardiser,
    folds: Vec<Option<LinearModel>>,
    all: LinearModel,
}

impl SetDecoder {
    fn new(m: &FeatureModels, what: &str) -> Result<SetDecoder, DecoderError> {
        let d = m.n_features();
        let bad = |e: Inconsistent| DecoderError::BadTrials {
            what: format!("calibration {what} decoder"),
            detail: e.to_string(),
        };
        m.validate().map_err(bad)?;
        let folds = m
            .folds
            .iter()
            .map(|f| f.as_ref().map(|f| f.to_model(d)).transpose())
            .collect::<Result<Vec<_>, Inconsistent>>()
            .map_err(bad)?;
        Ok(SetDecoder {
            scale: m.scale.clone(),
            folds,
            all: m.all.to_model(d).map_err(bad)?,
        })
    }

    /// The posterior of one feature row (`fold`: the held-out model to use).
    fn posterior(&self, features: &[f64], fold: Option<usize>) -> [f64; N_CLASSES] {
        let mut z = DMatrix::from_row_slice(1, features.len(), features);
        self.scale.apply(&mut z);
        let row: Vec<f64> = z.row(0).iter().copied().collect();
        let model = fold
            .and_then(|k| self.folds.get(k).and_then(Option::as_ref))
            .unwrap_or(&self.all);
        cv::posterior(model, &row)
    }
}

/// What the decoders make of one window: the same fields a calibration trial stores.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decoded {
    pub a_fc: u8,
    pub a_bp: u8,
    pub p_fc: [f32; N_CLASSES],
    pub p_bp: [f32; N_CLASSES],
}

/// The calibrated decoders of one subject, applied a window at a time.
#[derive(Debug, Clone)]
pub struct OnlineDecoder {
    recipe: Recipe,
    channels: Vec<String>,
    fs: f64,
    n_samples: usize,
    /// The fold each calibration trial was held out in.
    trial_fold: Vec<usize>,
    fc: SetDecoder,
    bp: SetDecoder,
}

impl OnlineDecoder {
    /// Fails for a calibration that does not record its recipe (made from trials nothing can
    /// re-read) or whose models are inconsistent.
    pub fn new(cal: &Calibration) -> Result<OnlineDecoder, DecoderError> {
        let recipe = cal
            .provenance
            .recipe
            .clone()
            .ok_or_else(|| DecoderError::BadTrials {
                what: "calibration".into(),
                detail: "it does not record how its trials were made (a calibration of hand-made \
                     trials); calibrate from a dataset with `copilot calibrate`"
                    .into(),
            })?;
        cal.validate().map_err(|e| DecoderError::BadTrials {
            what: "calibration".into(),
            detail: e.to_string(),
        })?;
        Ok(OnlineDecoder {
            recipe,
            channels: cal.channels.clone(),
            fs: cal.fs,
            n_samples: cal.n_samples,
            trial_fold: cal.trials.iter().map(|t| usize::from(t.fold)).collect(),
            fc: SetDecoder::new(&cal.models.fc, "FC")?,
            bp: SetDecoder::new(&cal.models.bp, "BP")?,
        })
    }

    /// Channels a window must carry, in order.
    pub fn n_channels(&self) -> usize {
        self.channels.len()
    }

    /// Samples per channel of a window.
    pub fn n_samples(&self) -> usize {
        self.n_samples
    }

    pub fn fs(&self) -> f64 {
        self.fs
    }

    /// Decode one window (`channels x samples`, channel-major). `trial`: the calibration
    /// trial it replays, if any (its fold's model decodes it; else the all-trials model).
    pub fn decode(&self, window: &[f32], trial: Option<usize>) -> Result<Decoded, DecoderError> {
        let want = self.n_channels() * self.n_samples;
        if window.len() != want {
            return Err(DecoderError::BadTrials {
                what: "EEG window".into(),
                detail: format!(
                    "{} samples, the decoder needs {} channels x {} samples = {want}",
                    window.len(),
                    self.n_channels(),
                    self.n_samples
                ),
            });
        }
        if let Some(i) = window.iter().position(|v| !v.is_finite()) {
            return Err(DecoderError::BadTrials {
                what: "EEG window".into(),
                detail: format!(
                    "non-finite sample on channel {}",
                    self.channels[i / self.n_samples]
                ),
            });
        }
        let t = Trials {
            fs: self.fs,
            channels: self.channels.clone(),
            n_samples: self.n_samples,
            data: window.to_vec(),
            labels: vec![0],
        };
        let t = self.recipe.filter(t, Threads::ONE)?;
        let (ffc, fbp) = fc_bp_features(&t, Threads::ONE);
        let fold = trial.and_then(|i| self.trial_fold.get(i).copied());
        let p_fc = self.fc.posterior(ffc.row(0), fold);
        let p_bp = self.bp.posterior(fbp.row(0), fold);
        Ok(Decoded {
            a_fc: cv::argmax(&p_fc),
            a_bp: cv::argmax(&p_bp),
            p_fc: p_fc.map(|v| v as f32),
            p_bp: p_bp.map(|v| v as f32),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::Preset;
    use crate::trials_of::{RecipeTrials, RecordingOf};
    use copilot_decoder::calibration::{calibrate, Provenance};
    use copilot_decoder::cv::DecoderConfig;
    use copilot_decoder::preprocess::BandPass;
    use copilot_decoder::recipe::Recording;

    fn calibrated(recipe: Recipe) -> (Calibration, Trials) {
        let stream = recipe.stream_trials().unwrap();
        let trials = recipe.filter(stream.clone(), Threads::ONE).unwrap();
        let prov = Provenance {
            recipe: Some(recipe),
            ..Provenance::default()
        };
        let cal = calibrate(&trials, &DecoderConfig::default(), 3, prov, Threads::ONE).unwrap();
        (cal, stream)
    }

    fn window(t: &Trials, i: usize) -> &[f32] {
        let per = t.n_channels() * t.n_samples;
        &t.data[i * per..(i + 1) * per]
    }

    #[test]
    fn every_calibration_trial_decodes_to_its_stored_output_bit_for_bit() {
        let recipe = Recipe {
            recording: Recording::synthetic(Preset::Kaya, 1, 9),
            window: None,
            channels: Some(vec!["C3".into(), "Cz".into(), "C4".into(), "Pz".into()]),
            bandpass: Some(BandPass {
                lo_hz: 8.0,
                hi_hz: 30.0,
                order: 2,
            }),
        };
        let (cal, stream) = calibrated(recipe);
        let d = OnlineDecoder::new(&cal).unwrap();
        for (i, t) in cal.trials.iter().enumerate() {
            let o = d.decode(window(&stream, i), Some(i)).unwrap();
            assert_eq!((o.a_fc, o.a_bp), (t.a_fc, t.a_bp), "trial {i}");
            assert_eq!(
                o.p_fc.map(f32::to_bits),
                t.p_fc.map(f32::to_bits),
                "trial {i}"
            );
            assert_eq!(
                o.p_bp.map(f32::to_bits),
                t.p_bp.map(f32::to_bits),
                "trial {i}"
            );
        }
        // Without the trial's identity the all-trials model decodes it: it has seen the
        // trial, so it is right at least as often as the held-out models.
        let live = (0..cal.trials.len())
            .filter(|&i| d.decode(window(&stream, i), None).unwrap().a_fc == cal.trials[i].label)
            .count();
        let held = cal.trials.iter().filter(|t| t.a_fc == t.label).count();
        assert!(live >= held, "all-trials {live} vs held-out {held}");
    }

    #[test]
    fn bad_windows_and_recipe_less_calibrations_are_refused() {
        let (cal, stream) = calibrated(Recipe::plain(Recording::synthetic(Preset::Kaya, 2, 4)));
        let d = OnlineDecoder::new(&cal).unwrap();
        let w = window(&stream, 0);
        let e = d.decode(&w[1..], None).unwrap_err().to_string();
        assert!(e.contains("the decoder needs"), "{e}");
        let mut nan = w.to_vec();
        nan[d.n_samples() + 3] = f32::NAN;
        let e = d.decode(&nan, None).unwrap_err().to_string();
        assert!(e.contains("non-finite sample on channel"), "{e}");
        let mut c = cal.clone();
        c.provenance.recipe = None;
        let e = OnlineDecoder::new(&c).unwrap_err().to_string();
        assert!(
            e.contains("does not record how its trials were made"),
            "{e}"
        );
        let mut c = cal;
        c.models.fc.all.coef.pop();
        assert!(OnlineDecoder::new(&c)
            .unwrap_err()
            .to_string()
            .contains("shapes"));
    }
}
