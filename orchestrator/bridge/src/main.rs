//! `copilot-bridge` (also `copilot bridge`): see the library's documentation and docs/DESIGN.md
//! "Deployment".

use anyhow::{anyhow, Context, Result};
use clap::Parser;
use copilot_bridge::link::LinkSpec;
use copilot_bridge::routes::Side;
use copilot_bridge::{run, BridgeSpec};
use copilot_protocol::frames::Role;
use copilot_protocol::services::RunName;
use std::io::Write;
use std::path::PathBuf;

/// Forward one role's frames of a run between iceoryx2 here and Zenoh.
#[derive(Debug, Parser)]
#[command(name = "copilot bridge")]
struct Args {
    /// The run (same name on both hosts).
    #[arg(long)]
    run: String,
    /// The role that runs on the other side of the link (orchestrator side) or here (role
    /// side): env, human, td3 or blocker.
    #[arg(long)]
    role: String,
    /// Which host this is: the orchestrator's, or the bridged role's.
    #[arg(long, value_enum)]
    side: Side,
    /// Zenoh endpoint to listen on (repeatable), e.g. tcp/0.0.0.0:7447 (port 0: any free one).
    #[arg(long)]
    listen: Vec<String>,
    /// Zenoh endpoint to connect to (repeatable), e.g. tcp/192.0.2.1:7447.
    #[arg(long)]
    connect: Vec<String>,
    /// Zenoh json5 configuration file (mode, endpoints, TLS, ...); --listen/--connect add to it.
    #[arg(long)]
    zenoh_config: Option<PathBuf>,
    /// Clock queries to the peer bridge when the hosts' clocks differ.
    #[arg(long, default_value_t = 16, value_parser = clap::value_parser!(u32).range(1..=1000))]
    probes: u32,
    /// Write the bridge's counts as JSON when it ends.
    #[arg(long)]
    json: Option<PathBuf>,
}

fn main() -> Result<()> {
    copilot_ipc::init_role_process();
    let a = Args::parse();
    let run_name = RunName::new(&a.run).map_err(|e| anyhow!("--run: {e}"))?;
    let role: Role = a
        .role
        .parse()
        .map_err(|e| anyhow!("--role {}: {e}", a.role))?;
    let spec = BridgeSpec {
        run: run_name,
        role,
        side: a.side,
        link: LinkSpec {
            config: a.zenoh_config.clone(),
            listen: a.listen.clone(),
            connect: a.connect.clone(),
        },
        probes: a.probes,
    };
    let report = run(&spec, |locators| {
        // One line a script (or a test) waits for before it starts the other side.
        println!(
            "copilot-bridge ready: run {} role {} side {} locators {}",
            a.run,
            a.role,
            a.side.name(),
            locators.join(",")
        );
        let _ = std::io::stdout().flush();
    })?;
    for r in &report.routes {
        eprintln!(
            "{:>3} {:<32} forwarded {:>8} dropped {:>4}{}",
            r.direction,
            r.service,
            r.forwarded,
            r.dropped,
            r.last_drop
                .as_deref()
                .map(|d| format!(" (last: {d})"))
                .unwrap_or_default()
        );
    }
    if let Some(p) = &a.json {
        let text = serde_json::to_string_pretty(&report)?;
        let tmp = p.with_extension("partial");
        std::fs::write(&tmp, text).with_context(|| format!("writing {}", tmp.display()))?;
        std::fs::rename(&tmp, p).with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}
