//! What dead runs left running. A role ends with its orchestrator on its own (its parent-death
//! signal, its orchestrator watch), but only while it runs: a SIGSTOPped role whose orchestrator
//! died is never continued, keeps its node alive in the registry and so its shared memory (a
//! role that is not the orchestrator's child, or whose wrapper forked it, has no death signal at
//! all). The next run's start-up and `copilot runs --clean` find such roles through the node
//! registry (`copilot/<run>/<role>`, the pid of the process that registered it), SIGKILL them and
//! remove the dead nodes' resources.
//!
//! Never a live run's: a run counts as dead only when no live orchestrator node of it is held by
//! another process (the claim rule of [`crate::supervised::claim`]; a stopped orchestrator is
//! alive). Only stopped processes of this user are killed: a running role of a dead run ends by
//! itself, and one started by hand that waits for its run to start is left waiting.

use crate::liveness::{self, LivenessError, NodeInfo};
use copilot_ipc::nodes;
use copilot_protocol::frames::Role;
use std::time::{Duration, Instant};

/// How long the killed processes are given to be gone before their nodes are cleaned (a SIGKILL
/// takes a few ms; a process in uninterruptible sleep longer).
const GONE_BOUND: Duration = Duration::from_secs(2);

/// A role process of a dead run.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct StaleRole {
    pub run: String,
    pub role: String,
    pub pid: i32,
}

/// What [`clean`] did.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct DeadRunCleanup {
    /// Stopped roles of dead runs, SIGKILLed.
    pub stopped_roles_killed: Vec<StaleRole>,
    /// Of those, the ones still there at the bound (their nodes stay registered).
    pub still_alive: Vec<StaleRole>,
    /// Dead nodes whose resources were removed (those of the killed roles included).
    pub nodes_cleaned: usize,
}

/// The run and role of a role node's name `copilot/<run>/<role>` (none for an orchestrator, a
/// `copilot top` or any other node).
fn role_node(name: &str) -> Option<(&str, Role)> {
    let rest = name.strip_prefix("copilot/")?;
    let (run, role) = rest.split_once('/')?;
    let role: Role = role.parse().ok()?;
    (role != Role::Orchestrator && !run.is_empty()).then_some((run, role))
}

/// The live role nodes of runs without a live orchestrator of another process than `own`, whose
/// process `stopped_and_ours` accepts.
pub fn stale_stopped_roles(
    nodes: &[NodeInfo],
    own: i32,
    stopped_and_ours: impl Fn(i32) -> bool,
) -> Vec<StaleRole> {
    let live_run = |run: &str| {
        let orch = format!("copilot/{run}/{}", Role::Orchestrator.name());
        nodes
            .iter()
            .any(|n| n.alive && n.name == orch && n.pid != own)
    };
    let mut out: Vec<StaleRole> = nodes
        .iter()
        .filter(|n| n.alive && n.pid > 0 && n.pid != own)
        .filter_map(|n| role_node(&n.name).map(|(run, role)| (run, role, n.pid)))
        .filter(|(run, _, pid)| !live_run(run) && stopped_and_ours(*pid))
        .map(|(run, role, pid)| StaleRole {
            run: run.to_string(),
            role: role.name().to_string(),
            pid,
        })
        .collect();
    out.sort_by(|a, b| (&a.run, a.pid).cmp(&(&b.run, b.pid)));
    out.dedup_by_key(|s| s.pid);
    out
}

/// A process stopped by a signal (state `T`; a traced one, `t`, belongs to its debugger) whose
/// owner is this process's effective user.
pub fn stopped_and_ours(pid: i32) -> bool {
    use std::os::unix::fs::MetadataExt;
    let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return false;
    };
    let stopped = stat
        .rsplit_once(") ")
        .is_some_and(|(_, rest)| rest.starts_with('T'));
    // SAFETY: geteuid has no preconditions and cannot fail.
    let me = unsafe { libc::geteuid() };
    stopped && std::fs::metadata(format!("/proc/{pid}")).is_ok_and(|m| m.uid() == me)
}

/// SIGKILL the stopped roles of dead runs among the nodes named `prefix*` (`copilot/` for every
/// run), wait until they are gone (bounded), then remove the resources of the prefix's dead
/// nodes.
pub fn clean(prefix: &str) -> Result<DeadRunCleanup, LivenessError> {
    let listed = nodes::list(prefix).map_err(|e| LivenessError::NodeList(e.to_string()))?;
    let own = i32::try_from(std::process::id()).unwrap_or(i32::MAX);
    let stale = stale_stopped_roles(&listed, own, stopped_and_ours);
    for s in &stale {
        tracing::warn!(run = %s.run, role = %s.role, pid = s.pid,
            "a stopped role of a dead run: SIGKILL");
        liveness::send_signal(s.pid, libc::SIGKILL);
    }
    let start = Instant::now();
    let mut still_alive: Vec<StaleRole> = stale.clone();
    loop {
        still_alive.retain(|s| copilot_ipc::orphan::process_alive(s.pid));
        if still_alive.is_empty() || start.elapsed() >= GONE_BOUND {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let nodes_cleaned =
        nodes::cleanup_dead(prefix).map_err(|e| LivenessError::NodeList(e.to_string()))?;
    Ok(DeadRunCleanup {
        stopped_roles_killed: stale,
        still_alive,
        nodes_cleaned,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn node(name: &str, pid: i32, alive: bool) -> NodeInfo {
        NodeInfo {
            name: name.into(),
            pid,
            alive,
        }
    }

    #[test]
    fn only_the_stopped_roles_of_runs_without_a_live_orchestrator_are_stale() {
        let nodes = [
            // Run a: its orchestrator is dead; env stopped, td3 running, a top watcher stopped.
            node("copilot/a/orchestrator", 10, false),
            node("copilot/a/env", 11, true),
            node("copilot/a/td3", 12, true),
            node("copilot/a/top-99", 13, true),
            // Run b: live orchestrator (stopped itself: still alive); its env is stopped.
            node("copilot/b/orchestrator", 20, true),
            node("copilot/b/env", 21, true),
            // Run c: no orchestrator node left at all (cleaned); a dead node is not a process.
            node("copilot/c/human", 31, true),
            node("copilot/c/blocker", 32, false),
            // Not a run's node.
            node("copilot/env", 41, true),
            node("other/a/env", 42, true),
        ];
        let stopped = |pid: i32| [11, 13, 21, 31, 32, 41, 42].contains(&pid);
        let got = stale_stopped_roles(&nodes, 1, stopped);
        let pids: Vec<i32> = got.iter().map(|s| s.pid).collect();
        assert_eq!(pids, vec![11, 31], "{got:?}");
        assert_eq!(got[0].role, "env");
        assert_eq!(got[1].run, "c");
    }

    #[test]
    fn the_caller_s_own_orchestrator_node_does_not_make_its_run_live() {
        // The start-up of run a by process 50: what is stopped under a's name is an earlier
        // run's, never this one's (its roles are not started yet).
        let nodes = [
            node("copilot/a/orchestrator", 50, true),
            node("copilot/a/env", 11, true),
        ];
        let got = stale_stopped_roles(&nodes, 50, |_| true);
        assert_eq!(got.len(), 1);
        // Another process's orchestrator of the same name: the run is live, nothing is touched.
        assert!(stale_stopped_roles(&nodes, 51, |_| true).is_empty());
    }

    #[test]
    fn a_running_process_and_a_missing_one_are_not_stopped() {
        assert!(!stopped_and_ours(std::process::id() as i32));
        assert!(!stopped_and_ours(i32::MAX));
        let mut child = std::process::Command::new("sleep")
            .arg("30")
            .spawn()
            .unwrap();
        let pid = child.id() as i32;
        assert!(liveness::send_signal(pid, libc::SIGSTOP));
        let mut seen = false;
        for _ in 0..200 {
            if stopped_and_ours(pid) {
                seen = true;
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let _ = child.kill();
        let _ = child.wait();
        assert!(seen, "a SIGSTOPped child of this user is stopped and ours");
    }
}
