//! Is each role's process still there? Three sources, fastest first:
//!
//! - a Linux pidfd (`pidfd_open`, syscall 434) per watched process, attached to the step loop's
//!   iceoryx2 WaitSet: the kernel makes it readable the moment the process exits, so a SIGKILL
//!   wakes the loop within about half a millisecond. Works for any process of the user, spawned
//!   by us or not; for children we spawned, `waitpid` (through [`std::process::Child::try_wait`])
//!   then reaps them and gives the exit status, so no zombie is left.
//! - iceoryx2's node registry (`Node::list`): the node of a dead process is reported `Dead` (its
//!   file lock is gone). Used to find the pid of a role the launcher did not spawn, to confirm a
//!   death, and to remove the stale shared-memory resources a dead node leaves behind. It costs
//!   about half a millisecond, so it is never called per step.
//! - the per-step deadline, for a process that is alive but does not answer (SIGSTOP, a hang):
//!   `/proc/<pid>/stat` then says whether it is stopped.

use copilot_ipc::{nodes, now_ns};
use copilot_protocol::frames::Role;
use copilot_protocol::services::RunName;
use iceoryx2::prelude::*;
use std::collections::BTreeMap;
use std::process::Child;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum LivenessError {
    #[error("pidfd_open({pid}) failed: {detail} (Linux >= 5.3 is required)")]
    PidFd { pid: i32, detail: String },
    #[error("listing iceoryx2 nodes failed: {0}")]
    NodeList(String),
}

/// A pidfd: readable once its process has terminated.
pub struct PidFd {
    pid: i32,
    fd: FileDescriptor,
}

impl std::fmt::Debug for PidFd {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PidFd").field("pid", &self.pid).finish()
    }
}

impl PidFd {
    pub fn open(pid: i32) -> Result<PidFd, LivenessError> {
        // SAFETY: pidfd_open takes a pid and flags and returns a new descriptor or -1.
        let raw = unsafe { libc::syscall(libc::SYS_pidfd_open, pid, 0) };
        if raw < 0 {
            return Err(LivenessError::PidFd {
                pid,
                detail: std::io::Error::last_os_error().to_string(),
            });
        }
        let raw = i32::try_from(raw).map_err(|_| LivenessError::PidFd {
            pid,
            detail: format!("descriptor {raw} out of range"),
        })?;
        let fd = FileDescriptor::new(raw).ok_or_else(|| LivenessError::PidFd {
            pid,
            detail: format!("descriptor {raw} is not valid"),
        })?;
        Ok(PidFd { pid, fd })
    }

    pub fn pid(&self) -> i32 {
        self.pid
    }

    /// A second descriptor for the same process (to attach to a WaitSet while the original
    /// stays with its owner).
    pub fn try_clone(&self) -> Result<PidFd, LivenessError> {
        PidFd::open_dup(self)
    }

    fn open_dup(&self) -> Result<PidFd, LivenessError> {
        // SAFETY: the descriptor is owned by self and valid for the duration of the call.
        let raw = unsafe { libc::dup(self.fd.native_handle()) };
        let fd = FileDescriptor::new(raw).ok_or_else(|| LivenessError::PidFd {
            pid: self.pid,
            detail: format!("dup failed: {}", std::io::Error::last_os_error()),
        })?;
        Ok(PidFd { pid: self.pid, fd })
    }

    /// Whether the process has terminated (a zero-timeout poll of the descriptor).
    pub fn exited(&self) -> bool {
        let mut p = libc::pollfd {
            // SAFETY: the descriptor is owned by self and stays open during the call.
            fd: unsafe { self.fd.native_handle() },
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one valid pollfd, zero timeout.
        let n = unsafe { libc::poll(&mut p, 1, 0) };
        n > 0 && p.revents & (libc::POLLIN | libc::POLLHUP) != 0
    }
}

impl FileDescriptorBased for PidFd {
    fn file_descriptor(&self) -> &FileDescriptor {
        &self.fd
    }
}

impl SynchronousMultiplexing for PidFd {}

/// How a watched process ended.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub enum ExitCause {
    /// Exited with this code.
    Code(i32),
    /// Killed by this signal.
    Signal(i32),
    /// Not our child: only that it is gone is known.
    Unknown,
}

impl ExitCause {
    /// Whether a restart policy of `on-failure` restarts after this exit.
    pub fn is_failure(&self) -> bool {
        !matches!(self, ExitCause::Code(0))
    }

    fn from_status(s: std::process::ExitStatus) -> ExitCause {
        use std::os::unix::process::ExitStatusExt;
        match (s.code(), s.signal()) {
            (Some(c), _) => ExitCause::Code(c),
            (None, Some(sig)) => ExitCause::Signal(sig),
            (None, None) => ExitCause::Unknown,
        }
    }
}

impl std::fmt::Display for ExitCause {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ExitCause::Code(c) => write!(f, "exit code {c}"),
            ExitCause::Signal(s) => write!(f, "signal {s}"),
            ExitCause::Unknown => f.write_str("gone"),
        }
    }
}

/// A process observed dead.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Death {
    pub role: Role,
    pub pid: i32,
    pub cause: ExitCause,
    /// Monotonic time the death was noticed.
    pub detected_ns: u64,
}

struct Watched {
    pidfd: PidFd,
    child: Option<Child>,
}

/// The processes of a run's roles, one per role.
#[derive(Default)]
pub struct Liveness {
    watched: BTreeMap<Role, Watched>,
}

impl Liveness {
    pub fn new() -> Liveness {
        Liveness::default()
    }

    /// Watch a child we spawned (reaped on death).
    pub fn watch_child(&mut self, role: Role, child: Child) -> Result<(), LivenessError> {
        let pid = i32::try_from(child.id()).map_err(|_| LivenessError::PidFd {
            pid: -1,
            detail: format!("pid {} out of range", child.id()),
        })?;
        let pidfd = PidFd::open(pid)?;
        self.watched.insert(
            role,
            Watched {
                pidfd,
                child: Some(child),
            },
        );
        Ok(())
    }

    /// Watch a process somebody else started (e.g. found with [`find_role_pid`]).
    pub fn watch_pid(&mut self, role: Role, pid: i32) -> Result<(), LivenessError> {
        let pidfd = PidFd::open(pid)?;
        self.watched.insert(role, Watched { pidfd, child: None });
        Ok(())
    }

    pub fn pid(&self, role: Role) -> Option<i32> {
        self.watched.get(&role).map(|w| w.pidfd.pid())
    }

    pub fn is_watched(&self, role: Role) -> bool {
        self.watched.contains_key(&role)
    }

    /// Duplicated pidfds of every watched process, to attach to a WaitSet.
    pub fn wait_fds(&self) -> Result<Vec<(Role, PidFd)>, LivenessError> {
        self.watched
            .iter()
            .map(|(r, w)| Ok((*r, w.pidfd.try_clone()?)))
            .collect()
    }

    /// Collect every watched process that has terminated, reap our children among them and stop
    /// watching them. Cheap (one poll per process): safe to call every step.
    pub fn poll(&mut self) -> Vec<Death> {
        let dead: Vec<Role> = self
            .watched
            .iter_mut()
            .filter_map(|(r, w)| {
                let gone = match w.child.as_mut() {
                    // waitpid(WNOHANG) reaps the child at once when it has exited.
                    Some(c) => !matches!(c.try_wait(), Ok(None)),
                    None => w.pidfd.exited(),
                };
                gone.then_some(*r)
            })
            .collect();
        let now = now_ns();
        dead.into_iter()
            .filter_map(|role| {
                let mut w = self.watched.remove(&role)?;
                let cause = match w.child.as_mut().map(|c| c.try_wait()) {
                    Some(Ok(Some(s))) => ExitCause::from_status(s),
                    _ => ExitCause::Unknown,
                };
                Some(Death {
                    role,
                    pid: w.pidfd.pid(),
                    cause,
                    detected_ns: now,
                })
            })
            .collect()
    }

    /// Stop watching `role` and hand back its child (if we spawned it), e.g. to kill it for a
    /// swap.
    pub fn unwatch(&mut self, role: Role) -> Option<Child> {
        self.watched.remove(&role).and_then(|w| w.child)
    }

    /// Terminate every child we spawned: SIGTERM, then SIGKILL after `grace`; reap them all.
    /// Returns the roles that had to be killed.
    pub fn shutdown(&mut self, grace: std::time::Duration) -> Vec<Role> {
        let mut killed = Vec::new();
        for w in self.watched.values() {
            if w.child.is_some() {
                send_signal(w.pidfd.pid(), libc::SIGTERM);
                // A stopped child never sees SIGTERM.
                send_signal(w.pidfd.pid(), libc::SIGCONT);
            }
        }
        let until = now_ns() + u64::try_from(grace.as_nanos()).unwrap_or(u64::MAX);
        for (role, w) in self.watched.iter_mut() {
            let Some(c) = w.child.as_mut() else { continue };
            loop {
                match c.try_wait() {
                    Ok(Some(_)) | Err(_) => break,
                    Ok(None) if now_ns() >= until => {
                        killed.push(*role);
                        let _ = c.kill();
                        let _ = c.wait();
                        break;
                    }
                    Ok(None) => wait_readable(&w.pidfd, until),
                }
            }
        }
        self.watched.clear();
        killed
    }
}

impl Drop for Liveness {
    fn drop(&mut self) {
        // Never leave an orphan or a zombie behind, whatever path dropped us.
        for w in self.watched.values_mut() {
            if let Some(c) = w.child.as_mut() {
                let _ = c.kill();
                let _ = c.wait();
            }
        }
    }
}

/// Block until the pidfd is readable (the process exited) or the monotonic time `until_ns`.
fn wait_readable(pidfd: &PidFd, until_ns: u64) {
    let ms = (until_ns.saturating_sub(now_ns()) / 1_000_000).max(1);
    let mut p = libc::pollfd {
        // SAFETY: the descriptor is owned by pidfd and stays open during the call.
        fd: unsafe { pidfd.file_descriptor().native_handle() },
        events: libc::POLLIN,
        revents: 0,
    };
    // SAFETY: one valid pollfd.
    unsafe {
        libc::poll(&mut p, 1, i32::try_from(ms).unwrap_or(i32::MAX));
    }
}

/// Send a signal; false when the process does not exist (any more).
pub fn send_signal(pid: i32, sig: i32) -> bool {
    // SAFETY: kill takes plain integers.
    unsafe { libc::kill(pid, sig) == 0 }
}

/// SIGSTOP a process; false when it does not exist (any more).
pub fn stop(pid: i32) -> bool {
    send_signal(pid, libc::SIGSTOP)
}

/// What `/proc/<pid>/stat` says about a live process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum ProcState {
    Running,
    /// Stopped by a signal (SIGSTOP) or traced.
    Stopped,
    /// Exited, not yet reaped.
    Zombie,
    Gone,
}

pub fn proc_state(pid: i32) -> ProcState {
    let Ok(s) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return ProcState::Gone;
    };
    // The state follows the parenthesised command name, which may itself contain ") ".
    match s
        .rsplit_once(") ")
        .and_then(|(_, rest)| rest.chars().next())
    {
        Some('T') | Some('t') => ProcState::Stopped,
        Some('Z') | Some('X') => ProcState::Zombie,
        Some(_) => ProcState::Running,
        None => ProcState::Gone,
    }
}

pub use copilot_ipc::nodes::NodeInfo;

/// Every node whose name starts with the run's prefix.
pub fn list_run_nodes(run: &RunName) -> Result<Vec<NodeInfo>, LivenessError> {
    nodes::list(&run.prefix()).map_err(|e| LivenessError::NodeList(e.to_string()))
}

/// The pid of the live process whose node is `copilot/<run>/<role>`.
pub fn find_role_pid(run: &RunName, role: Role) -> Result<Option<i32>, LivenessError> {
    let name = run.node_name(role);
    Ok(list_run_nodes(run)?
        .into_iter()
        .find(|n| n.alive && n.name == name)
        .map(|n| n.pid))
}

/// The live orchestrator of `run` in another process, if there is one: a run name is one run at
/// a time. Only the orchestrator's node counts (`copilot/<run>/orchestrator`): agents started
/// by someone else may wait under the run's prefix before the run starts, and `copilot top`
/// may watch it.
pub fn other_orchestrator(run: &RunName) -> Result<Option<NodeInfo>, LivenessError> {
    let name = run.node_name(Role::Orchestrator);
    let own = i32::try_from(std::process::id()).unwrap_or(i32::MAX);
    Ok(list_run_nodes(run)?
        .into_iter()
        .find(|n| n.alive && n.name == name && n.pid != own))
}

/// Remove the stale resources of every dead node of this run; returns how many were cleaned.
/// Nodes of other runs are left to their own orchestrators.
pub fn cleanup_dead_nodes(run: &RunName) -> Result<usize, LivenessError> {
    nodes::cleanup_dead(&run.prefix()).map_err(|e| LivenessError::NodeList(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::process::Command;

    #[test]
    fn pidfd_sees_a_sigkill_and_the_child_is_reaped() {
        let child = Command::new("sleep").arg("30").spawn().unwrap();
        let pid = child.id() as i32;
        let mut l = Liveness::new();
        l.watch_child(Role::Td3, child).unwrap();
        let fds = l.wait_fds().unwrap();
        assert!(!fds[0].1.exited());
        assert!(l.poll().is_empty());
        assert_eq!(proc_state(pid), ProcState::Running);
        assert!(send_signal(pid, libc::SIGSTOP));
        // The stop is asynchronous; wait on the state without spinning the CPU hard.
        for _ in 0..100 {
            if proc_state(pid) == ProcState::Stopped {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
        assert_eq!(proc_state(pid), ProcState::Stopped);
        assert!(send_signal(pid, libc::SIGKILL));
        wait_readable(&fds[0].1, now_ns() + 2_000_000_000);
        assert!(fds[0].1.exited());
        let d = l.poll();
        assert_eq!(d.len(), 1);
        assert_eq!(d[0].role, Role::Td3);
        assert_eq!(d[0].cause, ExitCause::Signal(libc::SIGKILL));
        assert!(d[0].cause.is_failure());
        assert_eq!(proc_state(pid), ProcState::Gone, "reaped: no zombie");
        assert!(!l.is_watched(Role::Td3));
    }

    #[test]
    fn clean_exit_is_not_a_failure_and_shutdown_terminates() {
        let mut l = Liveness::new();
        l.watch_child(Role::Human, Command::new("true").spawn().unwrap())
            .unwrap();
        l.watch_child(
            Role::Blocker,
            Command::new("sleep").arg("30").spawn().unwrap(),
        )
        .unwrap();
        let fd = l.wait_fds().unwrap().remove(0).1;
        wait_readable(&fd, now_ns() + 2_000_000_000);
        let d = l.poll();
        assert_eq!(d.len(), 1);
        assert_eq!(d[0].cause, ExitCause::Code(0));
        assert!(!d[0].cause.is_failure());
        let killed = l.shutdown(std::time::Duration::from_secs(2));
        assert!(killed.is_empty(), "sleep dies of SIGTERM");
        assert!(!l.is_watched(Role::Blocker));
    }

    #[test]
    fn pidfd_of_a_missing_process_is_an_error() {
        assert!(PidFd::open(i32::MAX).is_err());
        assert_eq!(proc_state(i32::MAX), ProcState::Gone);
    }
}
