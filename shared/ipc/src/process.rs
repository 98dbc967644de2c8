//! What every role process does before it serves: process-wide IPC setup, logging, and the
//! arguments all roles share, so that a launch file can give every role the same `--run`,
//! `--seed` and `--wait`.

use super::wait::WaitStrategy;
use copilot_protocol::services::RunName;

/// The arguments every role binary takes (flattened into its own clap parser).
#[derive(Debug, Clone, clap::Args)]
pub struct RoleArgs {
    /// Run name: services live under copilot/<run>/.
    #[arg(long)]
    pub run: RunName,
    /// Master seed; each role derives its own stream from it ("env", "human", "td3").
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// How to wait for input frames: event, spin or hybrid.
    #[arg(long, default_value = "event")]
    pub wait: WaitStrategy,
}

/// [`super::init`] plus [`init_logging`].
pub fn init_role_process() {
    super::init();
    init_logging();
}

/// The log subscriber of every binary: stderr, `RUST_LOG` (default `warn`), colour codes only
/// for a person at a terminal, never into a log file or a pipe.
///
/// `RUST_LOG` is a list of `target=level` directives and a bare default level, e.g.
/// `warn,copilot_runtime=debug` ([`tracing_subscriber::filter::Targets`]): the directive syntax
/// without env-filter's span and field matching, whose regex engine was a tenth of the README's
/// first build (docs/BENCHMARKS.md).
pub fn init_logging() {
    use std::io::IsTerminal as _;
    use tracing_subscriber::layer::SubscriberExt as _;
    use tracing_subscriber::util::SubscriberInitExt as _;
    let filter = log_filter(std::env::var("RUST_LOG").ok().as_deref());
    let subscriber = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .finish()
        .with(filter);
    // A second call (tests that start several roles in one process) keeps the first subscriber.
    let _ = subscriber.try_init();
}

/// The filter `RUST_LOG` asks for: `warn` when it is unset or empty; when it does not parse,
/// `warn` and a line on stderr that says why (no logger exists yet to say it through).
fn log_filter(rust_log: Option<&str>) -> tracing_subscriber::filter::Targets {
    use tracing_subscriber::filter::{LevelFilter, Targets};
    let fallback = Targets::new().with_default(LevelFilter::WARN);
    match rust_log.map(str::trim) {
        None | Some("") => fallback,
        Some(spec) => spec.parse::<Targets>().unwrap_or_else(|e| {
            eprintln!(
                "RUST_LOG={spec:?} is not a list of target=level directives ({e}); logging at \
                 warn (example: RUST_LOG=warn,copilot_runtime=debug)"
            );
            fallback
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::log_filter;
    use tracing::Level;

    #[test]
    fn unset_or_empty_rust_log_logs_warnings() {
        for spec in [None, Some(""), Some("  ")] {
            let f = log_filter(spec);
            assert!(f.would_enable("copilot_runtime", &Level::WARN));
            assert!(!f.would_enable("copilot_runtime", &Level::INFO));
        }
    }

    #[test]
    fn directives_set_levels_per_target() {
        let f = log_filter(Some("error,copilot_runtime=debug"));
        assert!(f.would_enable("copilot_runtime::step", &Level::DEBUG));
        assert!(!f.would_enable("copilot_ipc", &Level::WARN));
        assert!(f.would_enable("copilot_ipc", &Level::ERROR));
        let f = log_filter(Some("info"));
        assert!(f.would_enable("anything", &Level::INFO));
    }

    #[test]
    fn a_malformed_rust_log_falls_back_to_warn() {
        let f = log_filter(Some("copilot_runtime=loud"));
        assert!(f.would_enable("copilot_runtime", &Level::WARN));
        assert!(!f.would_enable("copilot_runtime", &Level::INFO));
    }
}
