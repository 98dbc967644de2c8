//! `copilot-top` (what `copilot top` runs): a live view of a running run (roles, per-stage
//! latency p50/p99 over a sliding window, step rate, degraded steps, scheme) from its telemetry;
//! `--once` prints one snapshot for scripts (`--json PATH` also writes it). A binary of its own
//! because the terminal UI (ratatui, crossterm) would lengthen the build of `copilot`.

use anyhow::{bail, Context, Result};
use clap::Parser;
use copilot_protocol::services::RunName;
use copilot_runfile::json::write_json;
use copilot_top::{monitor, ui, Exit, Model, Monitor, Snapshot, DEFAULT_WINDOW};
use std::io::IsTerminal as _;
use std::path::PathBuf;
use std::time::Duration;

/// A live view of a running run in the terminal; `q` quits.
#[derive(Debug, Parser)]
#[command(name = "copilot top", version)]
pub struct TopArgs {
    /// The run to watch (the --run given to `copilot run`); default: the one run publishing now.
    #[arg(long)]
    pub run: Option<RunName>,
    /// The sliding window of the latency percentiles and the step rate, in steps.
    #[arg(long, default_value_t = DEFAULT_WINDOW as u64, value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    pub window: u64,
    /// How long to wait for the run (its orchestrator, then its first frame), ms; then fail.
    #[arg(long, default_value_t = 10_000)]
    pub timeout_ms: u64,
    /// Print one snapshot (after --sample-ms of frames) and exit, without the terminal UI.
    #[arg(long)]
    pub once: bool,
    /// With --once: how long to take frames before the snapshot, ms.
    #[arg(long, default_value_t = 1000)]
    pub sample_ms: u64,
    /// Redraw period of the live view, ms.
    #[arg(long, default_value_t = 250, value_parser = clap::value_parser!(u64).range(10..=60_000))]
    pub refresh_ms: u64,
    /// Also write the snapshot as JSON to this file (the last one shown, without --once).
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// The run given, or the only one publishing (waiting up to the timeout for one to appear).
fn pick_run(a: &TopArgs) -> Result<RunName> {
    if let Some(r) = &a.run {
        return Ok(r.clone());
    }
    let start = std::time::Instant::now();
    let timeout = Duration::from_millis(a.timeout_ms);
    loop {
        let runs = monitor::live_runs().context("listing the running runs")?;
        match runs.as_slice() {
            [one] => return Ok(RunName::new(one)?),
            [] if start.elapsed() < timeout => std::thread::sleep(Duration::from_millis(100)),
            [] => bail!(
                "no run is publishing (waited {} ms): start one with `copilot run --run NAME` and watch it with `copilot top --run NAME`",
                a.timeout_ms
            ),
            many => bail!(
                "{} runs are publishing ({}): pick one with --run",
                many.len(),
                many.join(", ")
            ),
        }
    }
}

fn main() -> std::process::ExitCode {
    copilot_ipc::init_logging();
    match run(TopArgs::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(a: TopArgs) -> Result<()> {
    copilot_ipc::init();
    if !a.once && !std::io::stdout().is_terminal() {
        bail!("the live view needs a terminal on stdout; for scripts use `copilot top --once [--json PATH]`");
    }
    let run = pick_run(&a)?;
    let timeout = Duration::from_millis(a.timeout_ms);
    let monitor = Monitor::attach(&run, timeout)?;
    let window = usize::try_from(a.window).unwrap_or(DEFAULT_WINDOW);
    let mut model = Model::new(run.as_str(), window);
    monitor.first_frame(&mut model, timeout)?;
    if a.once {
        monitor.sample(&mut model, Duration::from_millis(a.sample_ms))?;
        let snap = snapshot(&model)?;
        print!("{}", snap.text());
        if let Some(p) = &a.json {
            write_json(p, &snap)?;
        }
        return Ok(());
    }
    let exit = ui::run_live(&monitor, &mut model, Duration::from_millis(a.refresh_ms))?;
    // The terminal is back: say how it ended (and what was last seen, when it ended by itself).
    let snap = snapshot(&model)?;
    if let Some(p) = &a.json {
        write_json(p, &snap)?;
    }
    match exit {
        Exit::Quit => Ok(()),
        Exit::Interrupted => {
            println!(
                "copilot top: interrupted at step {} of run {run}",
                snap.step
            );
            Ok(())
        }
        Exit::Finished => {
            println!("run {run} finished");
            print!("{}", snap.text());
            Ok(())
        }
        Exit::Ended => {
            print!("{}", snap.text());
            bail!(
                "run {run} stopped publishing at step {} of {} (its orchestrator is gone: killed, or failed; see its output)",
                snap.step,
                snap.steps_requested
            )
        }
    }
}

fn snapshot(model: &Model) -> Result<Snapshot> {
    model
        .snapshot(copilot_ipc::now_ns())
        .context("no telemetry frame was taken")
}
