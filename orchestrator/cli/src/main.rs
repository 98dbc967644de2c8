//! `copilot`: the command-line front end of the whole system.

use anyhow::Result;
use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};

#[macro_use]
mod stdout;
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
    /// Export a recorded run as tables (Parquet, CSV, JSON Lines): steps and events (runs the
    /// `copilot-export` binary beside this one; `copilot export --help`). A session folder of
    /// `copilot session` with `--out FOLDER --format F`: every block's run, one file each.
    #[command(disable_help_flag = true)]
    Export(cmd::sibling::SiblingArgs),
    /// List the recorded runs (name, date, scheme, steps, status); clean up partial ones.
    Runs(cmd::runs::RunsArgs),
    /// One role process of the Unix-domain-socket latency baseline (`run --transport uds`).
    #[command(hide = true)]
    UdsRole(cmd::run::UdsRoleArgs),
    /// Testing: publish foreign TD3 frames into a live run (wrong run id, past or far-future
    /// step, or a flood of them), to check that none displaces the real answer.
    #[command(hide = true)]
    Inject(cmd::inject::InjectArgs),
    /// Run a scheme while killing, stopping or terminating its role processes.
    Chaos(cmd::chaos::ChaosArgs),
    /// Check that an implementation of a role can join a run (pass/fail per check).
    Conformance(cmd::conformance::ConformanceArgs),
    /// Run a whole study session from a protocol file (blocks in a counterbalanced order,
    /// recorded in one session folder; run again to resume after a crash or Ctrl-C).
    Session(cmd::session::SessionArgs),
    /// Replace a role's process in a running supervised run.
    Swap(cmd::swap::SwapArgs),
    /// Reproduce the paper: every scheme on every subject, statistics, figures, REPORT.md.
    Reproduce(cmd::reproduce::ReproduceArgs),
    /// Train TD3 (or the DQN control) and the blocker; evaluate against the oracle.
    Train(cmd::train::TrainArgs),
    /// Run one role process (env, human, td3, blocker), as its own binary would; the default
    /// launch files start the roles this way.
    Role(cmd::role::RoleArgs),
    /// Forward a role's frames between iceoryx2 here and Zenoh, so the role runs on another
    /// host (runs the `copilot-bridge` binary beside this one; `copilot bridge --help`).
    #[command(disable_help_flag = true)]
    Bridge(cmd::sibling::SiblingArgs),
    /// A live view of a running run: roles, latency p50/p99 per stage, step rate (--once: one
    /// snapshot for scripts; runs the `copilot-top` binary beside this one).
    #[command(disable_help_flag = true)]
    Top(cmd::sibling::SiblingArgs),
}

fn main() -> std::process::ExitCode {
    copilot_ipc::init_logging();
    let cli = match parse_args(std::env::args_os()) {
        Ok(cli) => cli,
        Err(e) => e.exit(),
    };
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

/// The command line, with one rule for negative numbers everywhere: every option value reaches
/// its parser (so `--steps -5` is not taken for a flag), and a negative number where a count is
/// expected is "must be positive", whatever the option.
fn parse_args<I, T>(args: I) -> Result<Cli, clap::Error>
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    let mut cmd = Cli::command();
    let names: Vec<String> = cmd
        .get_subcommands()
        .map(|c| c.get_name().to_string())
        .collect();
    for n in names {
        cmd = cmd.mut_subcommand(n, |sc| sc.allow_negative_numbers(true));
    }
    let matches = cmd
        .try_get_matches_from_mut(args)
        .map_err(|e| positive(e, &mut cmd))?;
    Cli::from_arg_matches(&matches).map_err(|e| e.format(&mut cmd))
}

/// A usage error about a negative number given to a count, said plainly.
fn positive(e: clap::Error, cmd: &mut clap::Command) -> clap::Error {
    use clap::error::{ContextKind, ContextValue, ErrorKind};
    let value = match e.get(ContextKind::InvalidValue) {
        Some(ContextValue::String(v)) => v.clone(),
        _ => return e,
    };
    let arg = match e.get(ContextKind::InvalidArg) {
        Some(ContextValue::String(a)) => a.clone(),
        _ => return e,
    };
    let negative = value.trim().starts_with('-') && value.trim()[1..].parse::<f64>().is_ok();
    // A parser that already says why (`--steps`, `--rate`) keeps its own words.
    if e.kind() == ErrorKind::ValueValidation && negative && !e.to_string().contains("positive") {
        return cmd.error(
            ErrorKind::ValueValidation,
            format!("{arg} {value}: the value must be positive"),
        );
    }
    e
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
        Command::Export(a) => match cmd::session_folder::export(&a.args) {
            Some(r) => r,
            None => cmd::sibling::exec("export", a),
        },
        Command::Runs(a) => cmd::runs::run(a),
        Command::UdsRole(a) => cmd::run::uds_role(a),
        Command::Chaos(a) => cmd::chaos::run(a),
        Command::Inject(a) => cmd::inject::run(a),
        Command::Conformance(a) => cmd::conformance::run(a),
        Command::Swap(a) => cmd::swap::run(a),
        Command::Session(a) => cmd::session::run(a),
        Command::Reproduce(a) => {
            copilot_ipc::memory::keep_freed_memory();
            cmd::reproduce::run(a)
        }
        Command::Train(a) => cmd::train::run(a),
        Command::Role(a) => cmd::role::run(a),
        Command::Top(a) => cmd::sibling::exec("top", a),
        Command::Bridge(a) => cmd::sibling::exec("bridge", a),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(args: &[&str]) -> String {
        match parse_args(std::iter::once("copilot").chain(args.iter().copied())) {
            Ok(_) => String::from("accepted"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn negative_counts_are_said_to_be_negative() {
        for (args, what) in [
            (&["reproduce", "--workers", "-5"][..], "--workers"),
            (&["run", "--seed", "-1"][..], "--seed"),
            (&["run", "--deadline-us", "-20"][..], "--deadline-us"),
            (&["chaos", "--random", "-3"][..], "--random"),
        ] {
            let e = err(args);
            assert!(
                e.contains("must be positive")
                    && e.contains(what)
                    && !e.contains("unexpected argument"),
                "{args:?}: {e}"
            );
        }
        // A value that is not a number stays the parser's own error.
        assert!(err(&["reproduce", "--workers", "many"]).contains("many"));
        assert_eq!(err(&["reproduce", "--workers", "3"]), "accepted");
    }
}
