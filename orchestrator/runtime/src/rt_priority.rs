//! The real-time placement (`chrt -f 50 taskset -c 0 copilot run ...`): the roles keep the
//! real-time priority they were started with, and the orchestrator's step loop runs one level
//! below them.
//!
//! Why: on one CPU, processes of equal SCHED_FIFO priority run in the order they were woken.
//! The environment's publish wakes the agents and the orchestrator (a subscriber of the state)
//! together, so the orchestrator used to run between two agents: it found one or two answers,
//! went back to sleep, and delayed the agent queued behind it. That agent was the human: its
//! state->human latency was 55 us p50 against 22-33 us for the other agents, and it had 24 of
//! the 26 deadline misses of a 100k-step run at 1 kHz. One level below its roles, the
//! orchestrator runs only once every role has answered or blocked.
//!
//! Under the normal scheduler nothing changes: [`lower_self`] does nothing and children are
//! started as before.

use std::os::unix::process::CommandExt;
use std::process::Command;
use std::sync::OnceLock;

/// A real-time scheduling policy and priority.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RtPriority {
    pub policy: i32,
    pub priority: i32,
}

/// The placement the process was started with, once [`lower_self`] has run and found one.
static STARTED_WITH: OnceLock<Option<RtPriority>> = OnceLock::new();

fn current() -> Option<RtPriority> {
    // SAFETY: both calls only read the calling thread's scheduling parameters into `p`.
    let (policy, priority) = unsafe {
        let policy = libc::sched_getscheduler(0);
        let mut p = libc::sched_param { sched_priority: 0 };
        if libc::sched_getparam(0, &mut p) != 0 {
            return None;
        }
        (policy, p.sched_priority)
    };
    (policy == libc::SCHED_FIFO || policy == libc::SCHED_RR)
        .then_some(RtPriority { policy, priority })
}

fn set(p: RtPriority) -> bool {
    let param = libc::sched_param {
        sched_priority: p.priority,
    };
    // SAFETY: sets the calling thread's policy from a valid, initialised `sched_param`.
    unsafe { libc::sched_setscheduler(0, p.policy, &param) == 0 }
}

/// If the calling thread runs under a real-time policy above its minimum priority, drop it one
/// level and remember the original for the children ([`start_children_at_original`]). Returns
/// the original placement. Call it on the thread that runs the step loop, before any role is
/// spawned; later calls return the first answer.
pub fn lower_self() -> Option<RtPriority> {
    *STARTED_WITH.get_or_init(|| {
        let p = current()?;
        // SAFETY: a plain query of the policy's lowest priority.
        let min = unsafe { libc::sched_get_priority_min(p.policy) };
        if p.priority <= min {
            return None;
        }
        let lower = RtPriority {
            priority: p.priority - 1,
            ..p
        };
        if set(lower) {
            tracing::info!(
                priority = lower.priority,
                roles = p.priority,
                "real-time placement: the orchestrator runs one level below its roles"
            );
            Some(p)
        } else {
            None
        }
    })
}

/// Makes a role process start at the original real-time priority (it would inherit the
/// orchestrator's lowered one). Nothing changes when [`lower_self`] found no real-time
/// placement.
pub fn start_children_at_original(cmd: &mut Command) {
    let Some(Some(p)) = STARTED_WITH.get().copied() else {
        return;
    };
    // SAFETY: the closure runs in the forked child before exec and only makes the
    // async-signal-safe sched_setscheduler system call on a stack value. Should it fail
    // (no permission), the child keeps the inherited priority, which is the old behaviour.
    unsafe {
        cmd.pre_exec(move || {
            let param = libc::sched_param {
                sched_priority: p.priority,
            };
            libc::sched_setscheduler(0, p.policy, &param);
            Ok(())
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn under_the_normal_scheduler_nothing_changes() {
        // The test runner is not real-time: no placement is found and children start as is.
        if current().is_none() {
            assert_eq!(lower_self(), None);
            let mut cmd = Command::new("true");
            start_children_at_original(&mut cmd);
            assert!(cmd.status().map(|s| s.success()).unwrap_or(false));
        }
    }
}
