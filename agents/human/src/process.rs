//! `copilot-human`: the human (EEG) agent process. Answers every full state with the decoded
//! commands of its decoder.
//!
//! The `copilot-human` binary and `copilot role human` (what the default launch files start, so one
//! build of `copilot` runs every process) both call [`main`].

use crate::online::OnlineDecoder;
use crate::replay::ReplayHuman;
use crate::ScriptedHuman;
use anyhow::Context;
use anyhow::Result;
use clap::{Parser, ValueEnum};
use copilot_decoder::calibration::Calibration;
use copilot_ipc::{self as ipc, RoleArgs};
use copilot_protocol::agent::HumanAgent;
use copilot_protocol::frames::{HumanFrame, Role, StateFrame};
use copilot_protocol::seed;
use copilot_protocol::services;

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Mode {
    /// A fixed-accuracy simulated decoder (no EEG needed).
    Scripted,
    /// Replays the out-of-fold decoder outputs of a calibration artifact (`copilot calibrate`):
    /// each step draws a calibration trial of the intended class.
    Replay,
    /// Decodes raw EEG in the loop: reads the EEG source's blocks (`copilot role eeg`) into a
    /// ring buffer and, at the end of each window, runs the calibration artifact's FC and BP
    /// decoders on it. Sees no state, only EEG.
    Online,
}

/// Why a `--accuracy`-style value is not a probability.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProbabilityError {
    #[error("'{0}' is not a number")]
    NotANumber(String),
    #[error("{0} is not a probability in [0, 1]")]
    OutOfRange(f64),
}

fn probability(s: &str) -> Result<f64, ProbabilityError> {
    let v: f64 = s
        .parse()
        .map_err(|_| ProbabilityError::NotANumber(s.to_string()))?;
    if (0.0..=1.0).contains(&v) {
        Ok(v)
    } else {
        Err(ProbabilityError::OutOfRange(v))
    }
}

#[derive(Parser)]
#[command(
    name = "copilot-human",
    version,
    about = "The human (EEG) agent process of a copilot run"
)]
pub struct Args {
    #[command(flatten)]
    role: RoleArgs,
    #[arg(long, value_enum, default_value_t = Mode::Scripted)]
    mode: Mode,
    /// Scripted mode: accuracy of the FC decoder.
    #[arg(long, default_value_t = 0.7, value_parser = probability)]
    acc_fc: f64,
    /// Scripted mode: accuracy of the band-power decoder.
    #[arg(long, default_value_t = 0.6, value_parser = probability)]
    acc_bp: f64,
    /// Replay and online modes: the calibration artifact (CALB) to draw trials from / whose
    /// decoders to run.
    #[arg(long)]
    artifact: Option<std::path::PathBuf>,
}

/// Runs the process with arguments already parsed (`copilot role human` and the `copilot-human`
/// binary both end here).
pub fn run(a: Args) -> Result<()> {
    ipc::init_role_process();
    let run_id = a.role.run.run_id();
    let mut agent: Box<dyn HumanAgent> = match a.mode {
        Mode::Scripted => Box::new(ScriptedHuman::new(
            a.acc_fc,
            a.acc_bp,
            seed::derive(a.role.seed, "human"),
        )),
        Mode::Online => return serve_online(&a),
        Mode::Replay => {
            let path = a
                .artifact
                .as_ref()
                .context("--mode replay needs --artifact FILE (a calibration artifact from `copilot calibrate`)")?;
            let cal = Calibration::load(path)
                .with_context(|| format!("loading the calibration artifact {}", path.display()))?;
            Box::new(
                ReplayHuman::new(&cal, seed::derive(a.role.seed, "human")).with_context(|| {
                    format!("using the calibration artifact {}", path.display())
                })?,
            )
        }
    };
    ipc::serve::serve::<StateFrame, HumanFrame>(
        &a.role.run,
        Role::Human,
        &services::STATE,
        &services::HUMAN,
        a.role.wait,
        |f| {
            let s = f.full_state(run_id)?;
            Ok(HumanFrame::new(
                run_id,
                f.header.step,
                &agent.act(f.header.step, &s),
            ))
        },
    )?;
    Ok(())
}

/// `--mode online`: the artifact's decoders on the EEG source's blocks.
fn serve_online(a: &Args) -> Result<()> {
    let path = a.artifact.as_ref().context(
        "--mode online needs --artifact FILE (the calibration artifact the EEG source streams)",
    )?;
    let cal = Calibration::load(path)
        .with_context(|| format!("loading the calibration artifact {}", path.display()))?;
    let decoder = OnlineDecoder::new(&cal)
        .with_context(|| format!("using the decoders of {}", path.display()))?;
    crate::online_process::serve(&a.role, decoder)
}

/// The process's entry point: parses the command line of `copilot-human`.
pub fn main() -> Result<()> {
    run(Args::parse())
}
