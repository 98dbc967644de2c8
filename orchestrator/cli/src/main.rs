//! `copilot`: the command-line front end of the whole system.

use anyhow::Result;
use clap::{Parser, Subcommand};

mod cmd;

#[derive(Parser)]
#[command(
    name = "copilot",
    version,
    about = "Shared autonomy between a human EEG decoder and a TD3 agent (Phang & Hirata)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Decode EEG subjects with 10-fold CV and write calibration artifacts (or --inspect one).
    Calibrate(cmd::calibrate::CalibrateArgs),
    /// Run one scheme in-process with the built-in agents and print the paper's metrics.
    Eval(cmd::eval::EvalArgs),
    /// Run one scheme with the environment and the three agents as processes over iceoryx2.
    Run(cmd::run::RunArgs),
    /// Print the metrics, deadline misses and latency of a recorded run.
    Report(cmd::report::ReportArgs),
    /// Re-decide every recorded step and confirm the recorded decisions.
    Replay(cmd::replay::ReplayArgs),
    /// List the recorded runs (name, date, scheme, steps, status); clean up partial ones.
    Runs(cmd::runs::RunsArgs),
    /// One role process of the Unix-domain-socket latency baseline (`run --transport uds`).
    #[command(hide = true)]
    UdsRole(cmd::run::UdsRoleArgs),
    /// Run a scheme while killing, stopping or terminating its role processes.
    Chaos(cmd::chaos::ChaosArgs),
    /// Check that an implementation of a role can join a run (pass/fail per check).
    Conformance(cmd::conformance::ConformanceArgs),
    /// Replace a role's process in a running supervised run.
    Swap(cmd::swap::SwapArgs),
    /// Reproduce the paper: every scheme on every subject, statistics, figures, REPORT.md.
    Reproduce(cmd::reproduce::ReproduceArgs),
    /// Train TD3 (or the DQN control) and the blocker; evaluate against the oracle.
    Train(cmd::train::TrainArgs),
    /// Run one role process (env, human, td3, blocker), as its own binary would; the default
    /// launch files start the roles this way.
    Role(cmd::role::RoleArgs),
}

fn main() -> std::process::ExitCode {
    use std::io::IsTerminal as _;
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        // Colour codes only for a person at a terminal, never into a log file or a pipe.
        .with_ansi(std::io::stderr().is_terminal())
        .init();
    let cli = Cli::parse();
    match dispatch(cli.command) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            // The error and its causes, never a backtrace (even with RUST_BACKTRACE set): an
            // error here is about input or the machine, not a bug to debug.
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn dispatch(command: Command) -> Result<()> {
    match command {
        Command::Calibrate(a) => {
            copilot_ipc::memory::keep_freed_memory();
            cmd::calibrate::run(a)
        }
        Command::Eval(a) => cmd::eval::run(a),
        Command::Run(a) => cmd::run::run(a),
        Command::Report(a) => cmd::report::run(a),
        Command::Replay(a) => cmd::replay::run(a),
        Command::Runs(a) => cmd::runs::run(a),
        Command::UdsRole(a) => cmd::run::uds_role(a),
        Command::Chaos(a) => cmd::chaos::run(a),
        Command::Conformance(a) => cmd::conformance::run(a),
        Command::Swap(a) => cmd::swap::run(a),
        Command::Reproduce(a) => {
            copilot_ipc::memory::keep_freed_memory();
            cmd::reproduce::run(a)
        }
        Command::Train(a) => cmd::train::run(a),
        Command::Role(a) => cmd::role::run(a),
    }
}
