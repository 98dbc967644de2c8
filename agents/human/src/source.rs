//! The simulated EEG source: the human's brain and amplifier. It alone sees the full state;
//! for each step it "performs" a recorded calibration trial of the intended class (drawn as the
//! replayed human draws it, [`TrialDraw`]) and emits that trial's window of raw EEG. The
//! decoder downstream sees only the EEG.

use crate::error::HumanError;
use crate::online::{Decoded, OnlineDecoder};
use crate::replay::{intent, to_move, TrialDraw};
use crate::trials_of::RecipeTrials;
use copilot_decoder::calibration::Calibration;
use copilot_decoder::DecoderError;
use copilot_decoder::Trials;
use copilot_protocol::agent::{HumanAgent, HumanOutput};
use copilot_protocol::geometry::{FullState, Move};

/// One step's window, as the source emits it.
#[derive(Debug, Clone, Copy)]
pub struct StepWindow<'a> {
    /// The calibration trial performed.
    pub trial: usize,
    /// `channels x samples`, channel-major.
    pub samples: &'a [f32],
    pub intent: Move,
    pub gives_input: bool,
}

/// The recorded trials of a calibration, ready to be streamed.
#[derive(Debug, Clone)]
pub struct EegSource {
    trials: Trials,
    draw: TrialDraw,
}

impl EegSource {
    /// Re-reads the calibration's trials through its recipe and checks they are the ones it
    /// was calibrated on (same count, labels, channels and length). `seed`: the human's seed.
    pub fn new(cal: &Calibration, seed: u64) -> Result<EegSource, HumanError> {
        let recipe = cal
            .provenance
            .recipe
            .as_ref()
            .ok_or_else(|| DecoderError::BadTrials {
                what: "calibration".into(),
                detail: "it does not record how its trials were made, so no source can stream \
                     them; calibrate from a dataset with `copilot calibrate`"
                    .into(),
            })?;
        let trials = recipe.stream_trials()?;
        let labels: Vec<u8> = cal.trials.iter().map(|t| t.label).collect();
        let same = trials.labels == labels
            && trials.channels == cal.channels
            && trials.n_samples == cal.n_samples
            && trials.fs == cal.fs;
        if !same {
            return Err(DecoderError::BadTrials {
                what: "EEG source".into(),
                detail: format!(
                    "the recording now gives {} trials of {} channels x {} samples at {} Hz; \
                     the calibration has {} of {} x {} at {} Hz (the files changed since it \
                     was made: calibrate again)",
                    trials.n_trials(),
                    trials.n_channels(),
                    trials.n_samples,
                    trials.fs,
                    labels.len(),
                    cal.channels.len(),
                    cal.n_samples,
                    cal.fs
                ),
            }
            .into());
        }
        Ok(EegSource {
            draw: TrialDraw::new(&labels, seed)?,
            trials,
        })
    }

    pub fn channels(&self) -> &[String] {
        &self.trials.channels
    }

    pub fn fs(&self) -> f64 {
        self.trials.fs
    }

    /// Samples per channel of a window.
    pub fn window_samples(&self) -> usize {
        self.trials.n_samples
    }

    /// The window the human produces at `step` in `state`.
    pub fn window(&self, step: u64, state: &FullState) -> StepWindow<'_> {
        let intent = intent(state);
        let trial = self.draw.pick(step, intent);
        let per = self.trials.n_channels() * self.trials.n_samples;
        StepWindow {
            trial,
            samples: &self.trials.data[trial * per..(trial + 1) * per],
            intent,
            gives_input: state.invisible.is_some(),
        }
    }
}

/// A run of consecutive samples of one trial: `len` samples from `offset`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Segment {
    pub trial: usize,
    pub offset: usize,
    pub len: usize,
}

/// What the source streams at one step of a paced run.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamBlock {
    /// The samples, oldest first (empty when none fell due this step).
    pub segments: Vec<Segment>,
    /// The trial the newest streamed sample belongs to.
    pub trial: usize,
    pub intent: Move,
    pub gives_input: bool,
}

impl StreamBlock {
    pub fn samples(&self) -> usize {
        self.segments.iter().map(|s| s.len).sum()
    }
}

/// The source of a paced run: the recording at its own sampling rate. Step `s` streams the
/// samples due in its period, `floor(fs (s + 1) / rate) - floor(fs s / rate)` (a function of the
/// step, so the same for any timing); the first step also streams one whole window before
/// them (the amplifier ran before the run started, and the decoder needs a full window).
///
/// What the human performs: the trial it is in the middle of, as long as it still intends that
/// trial's class; when the intent changes, or the trial's samples run out, it starts a new
/// trial of the intended class (drawn for that step, as the replayed human draws).
#[derive(Debug, Clone)]
pub struct StreamPlayer {
    fs: f64,
    rate: f64,
    /// The trial being performed and the next sample of it.
    current: Option<(usize, usize)>,
    /// The trial of the newest sample streamed.
    newest: usize,
}

impl StreamPlayer {
    /// Fails unless `rate` and the source's rate are positive and finite.
    pub fn new(source: &EegSource, rate_hz: f64) -> Result<StreamPlayer, HumanError> {
        let fs = source.fs();
        if !(rate_hz.is_finite() && rate_hz > 0.0 && fs.is_finite() && fs > 0.0) {
            return Err(DecoderError::Config(format!(
                "a step rate of {rate_hz} Hz and a sampling rate of {fs} Hz: both must be positive"
            ))
            .into());
        }
        Ok(StreamPlayer {
            fs,
            rate: rate_hz,
            current: None,
            newest: 0,
        })
    }

    /// Samples streamed by the end of step `s` (not counting the priming window).
    fn due(&self, s: u64) -> u64 {
        (self.fs * s as f64 / self.rate).floor() as u64
    }

    /// The block of `step` in `state`.
    pub fn step(&mut self, source: &EegSource, step: u64, state: &FullState) -> StreamBlock {
        let intent = intent(state);
        let n = source.window_samples();
        let mut todo = (self.due(step + 1) - self.due(step)) as usize;
        if self.current.is_none() {
            todo += n;
        }
        let class_of = |t: usize| source.trials.labels.get(t).copied();
        let mut segments = Vec::new();
        loop {
            let (t, off) = match self.current {
                Some((t, off)) if off < n && class_of(t) == Some(intent.index() as u8) => (t, off),
                _ => (source.draw.pick(step, intent), 0),
            };
            if todo == 0 {
                self.current = Some((t, off));
                break;
            }
            let len = todo.min(n - off);
            segments.push(Segment {
                trial: t,
                offset: off,
                len,
            });
            todo -= len;
            self.current = Some((t, off + len));
            self.newest = t;
        }
        StreamBlock {
            segments,
            trial: self.newest,
            intent,
            gives_input: state.invisible.is_some(),
        }
    }
}

impl EegSource {
    /// Channel-major samples of trial `t` (`channels x window_samples`).
    pub fn trial(&self, t: usize) -> &[f32] {
        let per = self.trials.n_channels() * self.trials.n_samples;
        &self.trials.data[t * per..(t + 1) * per]
    }
}

/// The human's answer from a decoded window. `intent`: the block's (`None`: 255, unknown, a
/// live stream). A HumanFrame's intent is always a move (255 is out of range on the wire), so
/// an unknown intent is sent as the decoders' fused move `a_pp` (docs/PROTOCOL.md,
/// EegBlockHeader): a live run's intent figures then measure agreement with the decoder, never
/// a bias towards one move (it used to be Left).
pub fn output(d: &Decoded, intent: Option<Move>, gives_input: bool) -> HumanOutput {
    let mut out = HumanOutput {
        a_fc: to_move(d.a_fc),
        a_bp: to_move(d.a_bp),
        p_fc: d.p_fc,
        p_bp: d.p_bp,
        gives_input,
        intent: Move::Left,
    };
    out.intent = intent.unwrap_or_else(|| out.a_pp());
    out
}

/// The source and the online decoder in one process: what the EEG source and the online human
/// processes compute together, without the transport. Equal to the replayed human step for
/// step (tested), which is what makes an online run reproduce an offline one.
#[derive(Debug, Clone)]
pub struct OnlineHuman {
    source: EegSource,
    decoder: OnlineDecoder,
}

impl OnlineHuman {
    pub fn new(cal: &Calibration, seed: u64) -> Result<OnlineHuman, HumanError> {
        Ok(OnlineHuman {
            source: EegSource::new(cal, seed)?,
            decoder: OnlineDecoder::new(cal)?,
        })
    }
}

impl HumanAgent for OnlineHuman {
    fn act(&mut self, step: u64, state: &FullState) -> HumanOutput {
        let w = self.source.window(step, state);
        match self.decoder.decode(w.samples, Some(w.trial)) {
            Ok(d) => output(&d, Some(w.intent), w.gives_input),
            // Unreachable for a source built from the same calibration (same shapes, finite
            // samples); a uniform posterior on Left keeps the step well-formed regardless.
            Err(e) => {
                tracing::error!(error = %e, step, "decoding the EEG window");
                let p = [0.25; 4];
                output(
                    &Decoded {
                        a_fc: 0,
                        a_bp: 0,
                        p_fc: p,
                        p_bp: p,
                    },
                    Some(w.intent),
                    w.gives_input,
                )
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::Preset;
    use crate::trials_of::RecordingOf;
    use crate::ReplayHuman;
    use copilot_decoder::calibration::{calibrate, Provenance};
    use copilot_decoder::cv::DecoderConfig;
    use copilot_decoder::recipe::{Recipe, Recording};
    use copilot_decoder::Threads;
    use copilot_protocol::geometry::{Observation, Pos};

    #[test]
    fn a_paced_stream_plays_the_recording_at_its_own_rate() {
        let recipe = Recipe::plain(Recording::synthetic(Preset::Kaya, 2, 4));
        let trials = recipe.trials(Threads::ONE).unwrap();
        let prov = Provenance {
            recipe: Some(recipe),
            ..Provenance::default()
        };
        let cal = calibrate(&trials, &DecoderConfig::default(), 5, prov, Threads::ONE).unwrap();
        let src = EegSource::new(&cal, 7).unwrap();
        let n = src.window_samples();
        // 200 Hz at 30 steps/s: 6.67 samples per step.
        let mut p = StreamPlayer::new(&src, 30.0).unwrap();
        let state = |x: i32| FullState {
            obs: Observation {
                player: Pos::new(x, 5),
                target: Pos::new(15, 5),
                size: 16,
            },
            invisible: None,
        };
        let mut total = 0;
        let mut prev: Option<StreamBlock> = None;
        for step in 0..120u64 {
            let b = p.step(&src, step, &state(3));
            total += b.samples();
            // Contiguous: a trial is played from where it stopped, whole trials in between.
            if let (Some(a), Some(first)) = (&prev, b.segments.first()) {
                let last = a.segments.last().unwrap();
                if first.trial == last.trial {
                    assert_eq!(first.offset, last.offset + last.len);
                } else {
                    assert_eq!((first.offset, last.offset + last.len), (0, n));
                }
            }
            assert_eq!(cal.trials[b.trial].label, Move::Right.index() as u8);
            prev = Some(b);
        }
        assert_eq!(total, n + (200.0 * 120.0 / 30.0) as usize);
        // A new intent starts a new trial of its class at once.
        let b = p.step(&src, 120, &state(15));
        assert_eq!(b.intent, Move::Left);
        assert_eq!(b.segments[0].offset, 0);
        assert_eq!(cal.trials[b.trial].label, Move::Left.index() as u8);
        assert!(StreamPlayer::new(&src, 0.0).is_err());
    }

    #[test]
    fn the_online_human_equals_the_replayed_one_step_for_step() {
        let recipe = Recipe::plain(Recording::synthetic(Preset::Kaya, 3, 11));
        let trials = recipe.trials(Threads::ONE).unwrap();
        let prov = Provenance {
            recipe: Some(recipe),
            ..Provenance::default()
        };
        let cal = calibrate(&trials, &DecoderConfig::default(), 5, prov, Threads::ONE).unwrap();
        let mut online = OnlineHuman::new(&cal, 42).unwrap();
        let mut replay = ReplayHuman::new(&cal, 42).unwrap();
        for step in 0..300u64 {
            let x = (step % 16) as i32;
            let state = FullState {
                obs: Observation {
                    player: Pos::new(x, (step / 16 % 16) as i32),
                    target: Pos::new(15 - x, 3),
                    size: 16,
                },
                invisible: (step % 3 == 0).then(|| Pos::new(2, 2)),
            };
            assert_eq!(
                online.act(step, &state),
                replay.act(step, &state),
                "step {step}"
            );
        }
    }
}
