//! `copilot conformance --role ROLE -- CMD ARGS...`: prove that an implementation of a role can
//! join a run (see `copilot_conformance`).

use anyhow::{bail, Result};
use clap::Args;
use copilot_conformance::{self as conformance, Options};
use copilot_protocol::frames::Role;
use copilot_protocol::services::RunName;
use copilot_runfile::json::write_json;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct ConformanceArgs {
    /// The role the command implements: td3, blocker, human or env.
    #[arg(long)]
    pub role: Role,
    /// Valid steps to drive before the bad-input checks.
    #[arg(long, default_value_t = 20, value_parser = super::output::step_count, allow_negative_numbers = true)]
    pub steps: u64,
    /// Longest wait for one answer (ms).
    #[arg(long, default_value_t = 2000)]
    pub timeout_ms: u64,
    /// How long a bad input must stay unanswered (ms).
    #[arg(long, default_value_t = 100)]
    pub quiet_ms: u64,
    /// Seed of the generated inputs and of the implementation (`{seed}`).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Run name (default conformance-<pid>); given to the command as `{run}` or `--run NAME`.
    #[arg(long)]
    pub run: Option<RunName>,
    /// Show the implementation's stderr.
    #[arg(long)]
    pub verbose: bool,
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// --role human: test an online human (it decodes EEG blocks, e.g. `copilot role human
    /// --mode online`): the suite plays the EEG source, with blocks of --calibration's montage.
    #[arg(long, requires = "calibration")]
    pub online: bool,
    /// --online: the calibration artifact (`copilot calibrate`) whose channels, sampling rate,
    /// window and trial count the blocks have (the one the human decodes with).
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// The implementation: program and arguments (`{run}` and `{seed}` are substituted; without
    /// `{run}`, `--run NAME` is appended).
    #[arg(last = true, required = true)]
    pub command: Vec<String>,
}

/// The montage of the blocks: the calibration's channels, rate, window and trials.
fn montage(calibration: Option<&std::path::Path>) -> Result<conformance::Montage> {
    let Some(p) = calibration else {
        bail!("--online needs --calibration FILE (the artifact the online human decodes with)");
    };
    let cal = copilot_decoder::Calibration::load(p)
        .map_err(|e| anyhow::anyhow!("--calibration {}: {e}", p.display()))?;
    let channels = u16::try_from(cal.channels.len())
        .ok()
        .filter(|&c| c > 0 && c <= copilot_protocol::eeg::MAX_CHANNELS);
    let samples = u32::try_from(cal.n_samples)
        .ok()
        .filter(|&s| s > 0 && s <= copilot_protocol::eeg::MAX_BLOCK_SAMPLES);
    let (Some(channels), Some(samples)) = (channels, samples) else {
        bail!(
            "--calibration {}: {} channels x {} samples do not fit an EEG block (1-{} channels, 1-{} samples)",
            p.display(),
            cal.channels.len(),
            cal.n_samples,
            copilot_protocol::eeg::MAX_CHANNELS,
            copilot_protocol::eeg::MAX_BLOCK_SAMPLES
        );
    };
    Ok(conformance::Montage {
        channels,
        fs: cal.fs,
        samples,
        trials: u32::try_from(cal.trials.len()).unwrap_or(u32::MAX),
    })
}

pub fn run(a: ConformanceArgs) -> Result<()> {
    if a.role == Role::Orchestrator {
        bail!("--role orchestrator: the suite tests env, human, td3 and blocker implementations");
    }
    let run = match a.run {
        Some(r) => r,
        None => RunName::new(&format!("conformance-{}", std::process::id()))?,
    };
    let mut o = Options::new(a.role, a.command, run);
    if a.online {
        if a.role != Role::Human {
            bail!("--online is for --role human (an online human decodes EEG blocks)");
        }
        o.online = Some(montage(a.calibration.as_deref())?);
    }
    o.steps = a.steps;
    o.timeout_ms = a.timeout_ms;
    o.quiet_ms = a.quiet_ms;
    o.seed = a.seed;
    o.show_stderr = a.verbose;
    let r = conformance::run(&o);
    outln!(
        "conformance of {} as {} (run {})",
        r.command.join(" "),
        r.role,
        r.run
    );
    for c in &r.checks {
        outln!(
            "  {:<4}  {:<28} {}",
            if c.passed { "pass" } else { "FAIL" },
            c.name,
            c.detail
        );
    }
    outln!(
        "  answer latency p50 {:.0} us, max {:.0} us",
        r.answer_us_p50,
        r.answer_us_max
    );
    if let Some(p) = &a.json {
        write_json(p, &r)?;
    }
    let failed = r.checks.iter().filter(|c| !c.passed).count();
    if !r.passed() {
        bail!("{failed} of {} conformance checks failed", r.checks.len());
    }
    outln!("all {} checks passed", r.checks.len());
    Ok(())
}
