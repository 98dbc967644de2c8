//! A role ends with its orchestrator, whoever started it. Processes the orchestrator spawns get
//! SIGTERM from the kernel when it dies (PR_SET_PDEATHSIG; SIGCONT once [`crate::signals`] has
//! switched it, so that a stopped role ends too); a role started by someone else
//! (a launch script, another terminal) watches the orchestrator's node instead: once the node
//! `copilot/<run>/orchestrator` has been seen in the registry, its process is checked whenever
//! the role is idle, and the role ends when it is gone.

use copilot_protocol::frames::Role;
use copilot_protocol::services::RunName;

/// How often the registry is scanned while no orchestrator has been seen (a scan costs about
/// 0.5 ms with a handful of nodes).
const SCAN_NS: u64 = 200_000_000;

/// Watches the orchestrator of one run from a role process.
#[derive(Debug)]
pub struct OrchestratorWatch {
    run: RunName,
    /// The orchestrator's process, once its node was seen alive.
    pid: Option<i32>,
    next_scan_ns: u64,
    scan_ns: u64,
}

impl OrchestratorWatch {
    pub fn new(run: &RunName) -> OrchestratorWatch {
        OrchestratorWatch::scanning_every(run, SCAN_NS)
    }

    /// A watch that scans every `scan_ns` until it has seen the orchestrator: a process that
    /// may start before a short run (a bridge) must not scan past the whole run.
    pub fn scanning_every(run: &RunName, scan_ns: u64) -> OrchestratorWatch {
        OrchestratorWatch {
            run: run.clone(),
            pid: None,
            next_scan_ns: 0,
            scan_ns,
        }
    }

    /// Whether the orchestrator this role has seen is gone (`now_ns`: the monotonic clock).
    /// Before one has been seen there is nothing to lose: the role waits for one.
    pub fn orphaned(&mut self, now_ns: u64) -> bool {
        if let Some(pid) = self.pid {
            return !process_alive(pid);
        }
        if now_ns >= self.next_scan_ns {
            self.next_scan_ns = now_ns.saturating_add(self.scan_ns);
            let name = self.run.node_name(Role::Orchestrator);
            if let Ok(nodes) = super::nodes::list(&self.run.prefix()) {
                let alive: Vec<i32> = nodes
                    .iter()
                    .filter(|n| n.alive && n.name == name)
                    .map(|n| n.pid)
                    .collect();
                self.pid = watched(&alive, std::os::unix::process::parent_id() as i32);
            }
        }
        false
    }
}

/// Which of the live orchestrator nodes of the run a role watches: the one of its parent (the
/// orchestrator that spawned it), else the only one. With several and none the parent (a second
/// `copilot run` of the same name opens its node for a moment before it refuses), none yet:
/// latching onto the intruder would make the role exit when the intruder does.
fn watched(alive: &[i32], parent: i32) -> Option<i32> {
    if alive.contains(&parent) {
        Some(parent)
    } else if let [only] = alive {
        Some(*only)
    } else {
        None
    }
}

/// A process that exists and has not exited (a zombie has exited: its parent has not reaped it).
pub fn process_alive(pid: i32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => stat
            .rsplit_once(") ")
            .is_none_or(|(_, rest)| !rest.starts_with('Z') && !rest.starts_with('X')),
        Err(_) => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_role_watches_its_parent_orchestrator_not_a_second_one_of_the_same_name() {
        assert_eq!(watched(&[40, 41], 41), Some(41));
        assert_eq!(watched(&[40, 41], 7), None);
        assert_eq!(watched(&[40], 7), Some(40));
        assert_eq!(watched(&[], 7), None);
    }

    #[test]
    fn this_process_is_alive_and_an_exited_child_is_not() {
        assert!(process_alive(std::process::id() as i32));
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let pid = child.id() as i32;
        // Exited, not yet reaped: a zombie.
        std::thread::sleep(std::time::Duration::from_millis(100));
        assert!(!process_alive(pid));
        child.wait().unwrap();
        assert!(!process_alive(pid));
    }

    #[test]
    fn nothing_is_lost_before_an_orchestrator_was_seen() {
        let run = RunName::new(&format!("orphan-test-{}", std::process::id())).unwrap();
        let mut w = OrchestratorWatch::new(&run);
        assert!(!w.orphaned(0));
        assert!(!w.orphaned(u64::MAX));
        // One seen (our own process) and then gone.
        w.pid = Some(std::process::id() as i32);
        assert!(!w.orphaned(1));
        w.pid = Some(i32::MAX);
        assert!(w.orphaned(2));
    }
}
