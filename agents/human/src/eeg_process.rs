//! `copilot-eeg`: the EEG source process. Plays the simulated human's brain and amplifier: it
//! reads the full state, performs a recorded trial of the intended class and publishes that
//! trial's window of raw EEG as one block on `eeg/block`, written straight into the loaned
//! shared memory. The online human (`copilot role human --mode online`) decodes it.
//!
//! With `--source lsl` (feature `lsl`) it is a live source instead: it pulls a Lab Streaming
//! Layer stream and publishes blocks of `--block-samples` samples as they arrive
//! (`crate::lsl_source` documents the header fields of a live block).
//!
//! The `copilot-eeg` binary and `copilot role eeg` both call [`main`]/[`run`].

use crate::source::{EegSource, StreamPlayer};
use anyhow::{Context, Result};
use clap::Parser;
use copilot_decoder::calibration::Calibration;
use copilot_ipc::block::{write_interleaved, BlockSender};
use copilot_ipc::serve::run_loop;
use copilot_ipc::{self as ipc, now_ns, Receiver, RoleArgs};
use copilot_protocol::eeg::{flags, EegBlockHeader, MAX_BLOCK_SAMPLES, MAX_CHANNELS};
use copilot_protocol::frames::{Role, StateFrame};
use copilot_protocol::seed;
use copilot_protocol::services;

/// Where the EEG comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Source {
    /// The simulated human: per state, one recorded trial window of the calibration artifact.
    Recording,
    /// A live Lab Streaming Layer stream (`--stream`), re-published block by block.
    Lsl,
}

#[derive(Parser)]
// Without the `lsl` feature the live source's options are parsed but never read.
#[cfg_attr(not(feature = "lsl"), allow(dead_code))]
#[command(
    name = "copilot-eeg",
    version,
    about = "The EEG source process of a copilot run: streams the recorded trials of a calibration as the simulated human performs them, or a live Lab Streaming Layer stream"
)]
pub struct Args {
    #[command(flatten)]
    role: RoleArgs,
    /// Where the EEG comes from: `recording` (the calibration's trials, needs --artifact) or
    /// `lsl` (a live stream, needs --stream and a build with the `lsl` feature).
    #[arg(long, value_enum, default_value = "recording")]
    source: Source,
    /// The calibration artifact (`copilot calibrate`) whose recording is streamed; the online
    /// human must decode with the same artifact. Required with `--source recording`.
    #[arg(long, required_if_eq("source", "recording"))]
    artifact: Option<std::path::PathBuf>,
    /// `--source recording`: the step rate of a paced run in Hz; the recording is then
    /// streamed at its own sampling rate (fs / rate samples per step, after one window that
    /// primes the stream). 0 (the default): lockstep, one whole window per step.
    #[arg(long, default_value_t = 0.0, value_parser = step_rate)]
    step_rate: f64,
    /// `--source lsl`: the name of the LSL stream to pull (the `name` of its stream info).
    #[arg(long, required_if_eq("source", "lsl"))]
    stream: Option<String>,
    /// `--source lsl`: how long to look for the stream before giving up, in seconds.
    #[arg(long, default_value_t = 10.0)]
    resolve_timeout_s: f64,
    /// `--source lsl`: samples per channel in each published block (1 to 8192); every block
    /// ends a window (`WINDOW_END`), so this is also how often the online human decodes.
    #[arg(long, default_value_t = 16)]
    block_samples: u32,
    /// `--source lsl`: the liblsl shared library to load (default: $PYLSL_LIB, the system's
    /// liblsl.so, then the pinned venv's pylsl wheel).
    #[arg(long)]
    liblsl: Option<std::path::PathBuf>,
}

/// Runs the process with arguments already parsed.
pub fn run(a: Args) -> Result<()> {
    match a.source {
        Source::Recording => {
            let artifact = a.artifact.clone().context(
                "--source recording needs --artifact FILE (a `copilot calibrate` artifact)",
            )?;
            run_recording(&a, &artifact)
        }
        Source::Lsl => run_lsl(&a),
    }
}

#[cfg(feature = "lsl")]
fn run_lsl(a: &Args) -> Result<()> {
    let live = crate::lsl_source::LiveArgs {
        stream: a
            .stream
            .clone()
            .context("--source lsl needs --stream NAME (the LSL stream's name)")?,
        resolve_timeout_s: a.resolve_timeout_s,
        block_samples: a.block_samples,
        liblsl: a.liblsl.clone(),
    };
    crate::lsl_source::run(&a.role, &live)
}

#[cfg(not(feature = "lsl"))]
fn run_lsl(_: &Args) -> Result<()> {
    anyhow::bail!(
        "--source lsl: this binary was built without LSL support: build with --features \
         copilot-human/lsl (e.g. `cargo build --bin copilot --features copilot-human/lsl`; \
         liblsl itself is loaded at run time, e.g. from the pylsl wheel)"
    )
}

/// `--step-rate`: a finite rate of 0 (lockstep) or more.
fn step_rate(s: &str) -> Result<f64, StepRateError> {
    let v: f64 = s
        .parse()
        .map_err(|_| StepRateError::NotANumber(s.to_string()))?;
    if v.is_finite() && v >= 0.0 {
        Ok(v)
    } else {
        Err(StepRateError::OutOfRange(v))
    }
}

/// Why a `--step-rate` value is not a rate.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StepRateError {
    #[error("'{0}' is not a number")]
    NotANumber(String),
    #[error("{0}: give a step rate in Hz, or 0 for lockstep")]
    OutOfRange(f64),
}

/// The simulated source: one recorded window of `artifact`'s recording per state (lockstep),
/// or the recording at its own sampling rate (`--step-rate`).
fn run_recording(a: &Args, artifact: &std::path::Path) -> Result<()> {
    ipc::init_role_process();
    let run_id = a.role.run.run_id();
    let cal = Calibration::load(artifact)
        .with_context(|| format!("loading the calibration artifact {}", artifact.display()))?;
    // The same seed as the replayed human: the source performs the trials it would replay.
    let source = EegSource::new(&cal, seed::derive(a.role.seed, "human"))
        .with_context(|| format!("streaming the recording of {}", artifact.display()))?;
    let channels = u16::try_from(source.channels().len())
        .ok()
        .filter(|&c| c > 0 && c <= MAX_CHANNELS)
        .with_context(|| {
            format!(
                "{} channels: a block carries 1 to {MAX_CHANNELS}",
                source.channels().len()
            )
        })?;
    let samples = u32::try_from(source.window_samples())
        .ok()
        .filter(|&s| s > 0 && s <= MAX_BLOCK_SAMPLES)
        .with_context(|| {
            format!(
                "{} samples per window: a block carries 1 to {MAX_BLOCK_SAMPLES}",
                source.window_samples()
            )
        })?;
    let mut player = match a.step_rate {
        r if r > 0.0 => Some(StreamPlayer::new(&source, r)?),
        _ => None,
    };
    // The largest block: one window (lockstep), or the priming window plus one step's samples.
    let most = match player {
        None => source.window_samples(),
        Some(_) => {
            let per_step = (source.fs() / a.step_rate).ceil() as usize + 1;
            let most = source.window_samples().saturating_add(per_step);
            if most > MAX_BLOCK_SAMPLES as usize {
                anyhow::bail!(
                    "--step-rate {}: {per_step} samples per step at {} Hz; a block carries at most                      {MAX_BLOCK_SAMPLES} with the window: raise the step rate",
                    a.step_rate,
                    source.fs()
                );
            }
            most
        }
    };
    let len = usize::from(channels) * most;
    let node = ipc::open_node(&a.role.run, Role::Eeg)?;
    let rx = Receiver::<StateFrame>::open(&node, &a.role.run, &services::STATE)?;
    let tx = BlockSender::open(&node, &a.role.run, &services::EEG, len)?;
    let mut last: Option<(u64, u64)> = None;
    let mut first_sample = 0u64;
    run_loop(
        &a.role.run,
        Role::Eeg,
        rx.listener(),
        a.role.wait,
        || {
            let mut newest = None;
            rx.drain(|f: StateFrame| {
                if last != Some((f.header.step, f.header.sent_ns)) {
                    newest = Some((f, now_ns()));
                }
            })?;
            if let Some((f, _)) = &newest {
                last = Some((f.header.step, f.header.sent_ns));
            }
            Ok(newest)
        },
        || tx.refresh(),
        |(f, t_recv)| {
            let state = match f.full_state(run_id) {
                Ok(s) => s,
                Err(e) => {
                    tracing::warn!(step = f.header.step, reason = %e, "state frame rejected");
                    return Ok(());
                }
            };
            let ch = usize::from(channels);
            let n = source.window_samples();
            if let Some(p) = player.as_mut() {
                let b = p.step(&source, f.header.step, &state);
                let count = b.samples();
                let fl = flags::WINDOW_END | if b.gives_input { flags::GIVES_INPUT } else { 0 };
                let mut h = EegBlockHeader::new(
                    run_id,
                    f.header.step,
                    first_sample,
                    source.fs(),
                    channels,
                    // At most `most` (checked above), which fits a u32.
                    u32::try_from(count).unwrap_or(u32::MAX),
                    fl,
                    Some(b.intent),
                    u32::try_from(b.trial).ok(),
                );
                h.header.answers_ns = f.header.sent_ns;
                h.header.received_ns = t_recv;
                tx.send_with(h, count * ch, |dst| {
                    let mut at = 0;
                    for seg in &b.segments {
                        let end = (at + seg.len) * ch;
                        if let Some(part) = dst.get_mut(at * ch..end) {
                            write_interleaved(part, source.trial(seg.trial), ch, n, seg.offset);
                        }
                        at += seg.len;
                    }
                })?;
                first_sample = first_sample.saturating_add(count as u64);
                return Ok(());
            }
            let w = source.window(f.header.step, &state);
            let fl = flags::WINDOW_END | if w.gives_input { flags::GIVES_INPUT } else { 0 };
            let trial = u32::try_from(w.trial).ok();
            let mut h = EegBlockHeader::new(
                run_id,
                f.header.step,
                first_sample,
                source.fs(),
                channels,
                samples,
                fl,
                Some(w.intent),
                trial,
            );
            h.header.answers_ns = f.header.sent_ns;
            h.header.received_ns = t_recv;
            tx.send_with(h, ch * n, |dst| write_interleaved(dst, w.samples, ch, n, 0))?;
            first_sample = first_sample.saturating_add(u64::from(samples));
            Ok(())
        },
    )?;
    Ok(())
}

/// The process's entry point: parses the command line of `copilot-eeg`.
pub fn main() -> Result<()> {
    run(Args::parse())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(args: &[&str]) -> Result<Args, clap::Error> {
        Args::try_parse_from(std::iter::once("copilot-eeg").chain(args.iter().copied()))
    }

    #[test]
    fn the_artifact_is_required_only_for_the_recording() {
        // clap does not apply `required_if_eq` to a defaulted --source: `run` says it.
        let a = parse(&["--run", "r"]).unwrap();
        let e = run(a).unwrap_err().to_string();
        assert!(e.contains("--source recording needs --artifact"), "{e}");
        assert!(parse(&["--run", "r", "--source", "recording"]).is_err());
        assert!(parse(&["--run", "r", "--artifact", "a.cal"]).is_ok());
        assert!(
            parse(&["--run", "r", "--source", "lsl"]).is_err(),
            "lsl needs --stream"
        );
        let a = parse(&["--run", "r", "--source", "lsl", "--stream", "EEG"]).unwrap();
        assert_eq!(a.source, Source::Lsl);
        assert_eq!(a.block_samples, 16);
        assert!(a.artifact.is_none());
    }

    #[cfg(not(feature = "lsl"))]
    #[test]
    fn without_the_feature_the_live_source_says_how_to_get_it() {
        let a = parse(&["--run", "r", "--source", "lsl", "--stream", "EEG"]).unwrap();
        let e = run(a).unwrap_err().to_string();
        assert!(
            e.contains("built without LSL support: build with --features copilot-human/lsl"),
            "{e}"
        );
    }
}
