//! `copilot-eeg`: the EEG source process. Plays the simulated human's brain and amplifier: it
//! reads the full state, performs a recorded trial of the intended class and publishes that
//! trial's window of raw EEG as one block on `eeg/block`, written straight into the loaned
//! shared memory. The online human (`copilot role human --mode online`) decodes it.
//!
//! The `copilot-eeg` binary and `copilot role eeg` both call [`main`]/[`run`].

use crate::calibration::Calibration;
use crate::source::EegSource;
use anyhow::{Context, Result};
use clap::Parser;
use copilot_ipc::block::{write_interleaved, BlockSender};
use copilot_ipc::serve::run_loop;
use copilot_ipc::{self as ipc, now_ns, Receiver, RoleArgs};
use copilot_protocol::eeg::{flags, EegBlockHeader, MAX_BLOCK_SAMPLES, MAX_CHANNELS};
use copilot_protocol::frames::{Role, StateFrame};
use copilot_protocol::seed;
use copilot_protocol::services;

#[derive(Parser)]
#[command(
    name = "copilot-eeg",
    version,
    about = "The EEG source process of a copilot run: streams the recorded trials of a calibration as the simulated human performs them"
)]
pub struct Args {
    #[command(flatten)]
    role: RoleArgs,
    /// The calibration artifact (`copilot calibrate`) whose recording is streamed; the online
    /// human must decode with the same artifact.
    #[arg(long)]
    artifact: std::path::PathBuf,
}

/// Runs the process with arguments already parsed.
pub fn run(a: Args) -> Result<()> {
    ipc::init_role_process();
    let run_id = a.role.run.run_id();
    let cal = Calibration::load(&a.artifact)
        .with_context(|| format!("loading the calibration artifact {}", a.artifact.display()))?;
    // The same seed as the replayed human: the source performs the trials it would replay.
    let source = EegSource::new(&cal, seed::derive(a.role.seed, "human"))
        .with_context(|| format!("streaming the recording of {}", a.artifact.display()))?;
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
    let len = usize::from(channels) * source.window_samples();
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
            let n = source.window_samples();
            tx.send_with(h, len, |dst| {
                write_interleaved(dst, w.samples, usize::from(channels), n, 0)
            })?;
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
