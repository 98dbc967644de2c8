//! Helpers of the fault-tolerance tests: the role binaries, run names, a run spec.

use copilot_core::scheme::Scheme;
use copilot_protocol::services::RunName;
use copilot_runtime::fault_config::FaultConfig;
use copilot_runtime::supervised::{default_commands, RoleCommand, RunSpec};
use std::sync::atomic::{AtomicU32, Ordering};

static COUNTER: AtomicU32 = AtomicU32::new(0);

/// A run name no other test or test process uses.
pub fn run_name(test: &str) -> RunName {
    RunName::new(&format!(
        "f{}-{}-{}",
        std::process::id(),
        test,
        COUNTER.fetch_add(1, Ordering::SeqCst)
    ))
    .expect("valid run name")
}

// The binary lookup is the other cross-process tests' one.
pub use super::{bin_dir, repo};

pub fn bin(name: &str) -> String {
    bin_dir().join(name).display().to_string()
}

/// The shipped TD3 role (`copilot role td3`, the oracle) with testing options added.
pub fn td3_with(extra: &[&str]) -> RoleCommand {
    let mut args = vec!["role", "td3", "--run", "{run}", "--seed", "{seed}"];
    args.extend_from_slice(extra);
    RoleCommand::new(bin("copilot"), &args)
}

/// A lockstep run of the shipped binaries with the chaos fault settings.
pub fn spec(test: &str, scheme: Scheme, steps: u64) -> RunSpec {
    let mut s = RunSpec::new(run_name(test), scheme, steps);
    s.commands = default_commands(&bin_dir(), "visible").expect("the built-in launch file");
    s.faults = FaultConfig::load(&repo().join("config/faults/chaos.toml")).expect("chaos.toml");
    s.tree.blocker_missing = s.faults.blocker_missing;
    s
}

/// Children of this process that are zombies (exited, not reaped).
pub fn zombie_children() -> Vec<i32> {
    let me = std::process::id() as i32;
    let mut out = Vec::new();
    let Ok(rd) = std::fs::read_dir("/proc") else {
        return out;
    };
    for e in rd.flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
            continue;
        };
        let Some((_, rest)) = stat.rsplit_once(") ") else {
            continue;
        };
        let mut f = rest.split_whitespace();
        let state = f.next().unwrap_or("");
        let ppid: i32 = f.next().and_then(|p| p.parse().ok()).unwrap_or(0);
        if ppid == me && state == "Z" {
            out.push(pid);
        }
    }
    out
}

/// iceoryx2 services and nodes still registered under the run's prefix.
pub fn leftovers(run: &RunName) -> (Vec<String>, Vec<String>) {
    use iceoryx2::prelude::*;
    let prefix = run.prefix();
    let mut services = Vec::new();
    let _ = ipc::Service::list(copilot_ipc::namespace::config().unwrap(), |s| {
        let name = s.static_details.name().as_str().to_string();
        if name.starts_with(&prefix) {
            services.push(name);
        }
        CallbackProgression::Continue
    });
    let nodes = copilot_runtime::liveness::list_run_nodes(run)
        .expect("listing nodes")
        .into_iter()
        .map(|n| format!("{} (pid {}, alive {})", n.name, n.pid, n.alive))
        .collect();
    (services, nodes)
}
