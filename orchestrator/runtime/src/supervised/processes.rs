//! The role processes and their supervision ([`Processes`]): each role's supervisor and what
//! the loop knows of its process (stopped, restarting, given up, the fault that took it down,
//! awaiting its first answer), the pidfd liveness, the scheduled SIGCONTs of stops. The loop
//! applies the supervisor's verdicts through it (`supervision.rs`).

use super::spec::RunTiming;
use crate::fault_config::FaultConfig;
use crate::liveness::{self, Liveness, ProcState};
use crate::supervisor::{RestartPolicy, Supervisor, Verdict};
use copilot_protocol::frames::{role_state, Role};
use std::collections::BTreeMap;

/// What the loop knows of one role's process.
struct RoleState {
    supervisor: Supervisor,
    /// Restart scheduled at this time.
    restart_at: Option<u64>,
    gave_up: bool,
    /// Missed the last deadline and is stopped: not waited for while it stays stopped.
    stopped: bool,
    /// Index into the report's faults of the fault that took it down, awaiting detection /
    /// return.
    open_fault: Option<usize>,
    /// The process was (re)started or continued and has not answered yet.
    awaiting_back: bool,
    /// The monotonic time of the last SIGCONT (a stop's "back in loop" is measured from it).
    resumed_ns: Option<u64>,
    /// When its current process was started (a restarted role gets the start-up time to answer).
    spawned_ns: u64,
    /// Its current process has sent a frame (even a late one): it is in its loop, and the
    /// start-up time no longer applies to its silence.
    in_loop: bool,
    /// Restarts of the role while the loop was at step `restarts_step`.
    restarts_step: u64,
    restarts_here: u32,
}

/// A SIGCONT to send: at step `step`, or at the monotonic time `wall_ns` when that comes first.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Continue {
    pub step: u64,
    pub wall_ns: Option<u64>,
    pub role: Role,
    /// Index of the stop in the report's faults.
    pub fault: usize,
}

/// A role that was down answered again.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Back {
    /// The fault that took it down (its index in the report's faults).
    pub fault: Option<usize>,
    /// How long after going down (or after its SIGCONT) it answered.
    pub after_ns: Option<u64>,
}

/// The role processes and their supervision.
pub(super) struct Processes {
    pub(super) liveness: Liveness,
    roles: BTreeMap<Role, RoleState>,
    /// A pidfd fired: look for deaths before waiting again.
    pub(super) pid_event: bool,
    pub(super) next_health_ns: u64,
    /// Stopped roles to continue.
    pending_cont: Vec<Continue>,
    all_connected_ns: Option<u64>,
    /// Faults of this step have been injected.
    injected_for: Option<u64>,
}

impl Processes {
    /// Every role process, supervised by its policy in `faults`; none started yet.
    pub(super) fn new(faults: &FaultConfig) -> Processes {
        let roles = Role::PROCESSES
            .into_iter()
            .map(|r| {
                let s = RoleState {
                    supervisor: Supervisor::new(faults.role(r)),
                    restart_at: None,
                    gave_up: false,
                    stopped: false,
                    open_fault: None,
                    awaiting_back: false,
                    resumed_ns: None,
                    spawned_ns: 0,
                    in_loop: false,
                    restarts_step: 0,
                    restarts_here: 0,
                };
                (r, s)
            })
            .collect();
        Processes {
            liveness: Liveness::new(),
            roles,
            pid_event: false,
            next_health_ns: 0,
            pending_cont: Vec::new(),
            all_connected_ns: None,
            injected_for: None,
        }
    }

    /// The role's process id, when it has a live one.
    pub(super) fn pid(&self, role: Role) -> Option<i32> {
        self.liveness.pid(role)
    }

    /// The state of the role's process (`None`: there is none).
    pub(super) fn proc_state(&self, role: Role) -> Option<ProcState> {
        self.pid(role).map(liveness::proc_state)
    }

    pub(super) fn is_watched(&self, role: Role) -> bool {
        self.liveness.is_watched(role)
    }

    /// A new process of `role` was started at `now`: it owes its first answer.
    pub(super) fn spawned(&mut self, role: Role, now: u64) {
        if let Some(r) = self.roles.get_mut(&role) {
            r.awaiting_back = true;
            r.stopped = false;
            r.spawned_ns = now;
            r.in_loop = false;
        }
    }

    /// The role was restarted while the loop was at `step`.
    pub(super) fn count_restart(&mut self, role: Role, step: u64) {
        if let Some(r) = self.roles.get_mut(&role) {
            if r.restarts_step != step {
                r.restarts_step = step;
                r.restarts_here = 0;
            }
            r.restarts_here = r.restarts_here.saturating_add(1);
        }
    }

    /// How many times the role was restarted since the loop reached `step`.
    pub(super) fn restarts_here(&self, role: Role, step: u64) -> u32 {
        self.roles
            .get(&role)
            .filter(|r| r.restarts_step == step)
            .map_or(0, |r| r.restarts_here)
    }

    /// A frame of the role's process arrived (valid or not for this step): it runs its loop.
    pub(super) fn seen(&mut self, role: Role) {
        if let Some(r) = self.roles.get_mut(&role) {
            r.in_loop = true;
        }
    }

    /// The process of `role` found in the node registry at `now` (nobody restarts it).
    pub(super) fn joined(&mut self, role: Role, now: u64) {
        if let Some(r) = self.roles.get_mut(&role) {
            r.awaiting_back = true;
            r.supervisor.on_replaced(now);
        }
    }

    /// The process of `role` exited at `now` (`failure`: not cleanly): the supervisor's
    /// verdict (`None`: not a supervised role).
    pub(super) fn exited(&mut self, role: Role, now: u64, failure: bool) -> Option<Verdict> {
        let rs = self.roles.get_mut(&role)?;
        rs.stopped = false;
        Some(rs.supervisor.on_exit(now, failure))
    }

    pub(super) fn schedule_restart(&mut self, role: Role, at_ns: u64) {
        if let Some(r) = self.roles.get_mut(&role) {
            r.restart_at = Some(at_ns);
        }
    }

    pub(super) fn give_up(&mut self, role: Role) {
        if let Some(r) = self.roles.get_mut(&role) {
            r.gave_up = true;
        }
    }

    pub(super) fn gave_up(&self, role: Role) -> bool {
        self.roles.get(&role).is_some_and(|r| r.gave_up)
    }

    /// Its process is being replaced at `now` (a swap): supervised afresh.
    pub(super) fn replaced(&mut self, role: Role, now: u64) {
        if let Some(r) = self.roles.get_mut(&role) {
            r.restart_at = None;
            r.gave_up = false;
            r.supervisor.on_replaced(now);
        }
    }

    /// The roles whose restart is due at `now`, in role order (their schedules cleared).
    pub(super) fn take_due_restarts(&mut self, now: u64) -> Vec<Role> {
        let due = due_restarts(self.roles.iter().map(|(k, r)| (*k, r.restart_at)), now);
        for role in &due {
            if let Some(r) = self.roles.get_mut(role) {
                r.restart_at = None;
            }
        }
        due
    }

    pub(super) fn restart_at(&self, role: Role) -> Option<u64> {
        self.roles.get(&role).and_then(|r| r.restart_at)
    }

    /// The earliest scheduled restart.
    pub(super) fn next_restart_at(&self) -> Option<u64> {
        self.roles.values().filter_map(|r| r.restart_at).min()
    }

    /// The fault that took the role down, awaiting detection or return.
    pub(super) fn fault_of(&self, role: Role) -> Option<usize> {
        self.roles.get(&role).and_then(|r| r.open_fault)
    }

    /// Fault `i` took the role down.
    pub(super) fn fault_opened(&mut self, role: Role, i: usize) {
        if let Some(r) = self.roles.get_mut(&role) {
            r.open_fault = Some(i);
        }
    }

    pub(super) fn is_stopped(&self, role: Role) -> bool {
        self.roles.get(&role).is_some_and(|r| r.stopped)
    }

    /// The role missed its deadline stopped. `true`: it was not known to be stopped before.
    pub(super) fn mark_stopped(&mut self, role: Role) -> bool {
        match self.roles.get_mut(&role) {
            Some(r) => !std::mem::replace(&mut r.stopped, true),
            None => false,
        }
    }

    /// The agent `role` answered at `now`: it runs; when it was down, how long it was.
    pub(super) fn answered(&mut self, role: Role, now: u64) -> Option<Back> {
        let rs = self.roles.get_mut(&role)?;
        rs.stopped = false;
        if !rs.awaiting_back {
            return None;
        }
        rs.awaiting_back = false;
        let down = rs.supervisor.on_back(now);
        let from_cont = rs.resumed_ns.take().map(|t| now.saturating_sub(t));
        Some(Back {
            fault: rs.open_fault.take(),
            after_ns: from_cont.or(down),
        })
    }

    /// A restarted environment reached the current step with a state received at `rx`.
    pub(super) fn env_reached(&mut self, rx: u64) -> Option<Back> {
        let rs = self.roles.get_mut(&Role::Env)?;
        if !rs.awaiting_back {
            return None;
        }
        rs.awaiting_back = false;
        let down = rs.supervisor.on_back(rx);
        Some(Back {
            fault: rs.open_fault.take(),
            after_ns: down,
        })
    }

    /// The environment's first state: it is up.
    pub(super) fn env_started(&mut self) {
        if let Some(rs) = self.roles.get_mut(&Role::Env) {
            rs.awaiting_back = false;
        }
    }

    /// Whether the role's policy waits for it (`restart-and-wait`) and its supervisor has not
    /// given up.
    pub(super) fn policy_waits(&self, role: Role) -> bool {
        self.roles
            .get(&role)
            .is_some_and(|r| r.supervisor.config().restart.waits() && !r.gave_up)
    }

    pub(super) fn restart_policy(&self, role: Role) -> Option<RestartPolicy> {
        self.roles.get(&role).map(|r| r.supervisor.config().restart)
    }

    /// How long a running process may stay silent before it counts as hung: the start-up time
    /// while it has sent nothing since it was started.
    pub(super) fn hang_ns(&self, role: Role, t: &RunTiming) -> u64 {
        let fresh = self
            .roles
            .get(&role)
            .is_some_and(|r| r.awaiting_back && !r.in_loop);
        let ms = if fresh {
            t.startup_timeout_ms.max(t.env_timeout_ms)
        } else {
            t.env_timeout_ms
        };
        ms.saturating_mul(1_000_000)
    }

    /// Since when the role owes the answer to a state received at `state_rx`: the later of
    /// that and its process's start.
    pub(super) fn owes_since(&self, role: Role, state_rx: u64) -> u64 {
        self.roles
            .get(&role)
            .map_or(state_rx, |r| r.spawned_ns.max(state_rx))
    }

    /// The role's state in the telemetry (`started`: this orchestrator starts it).
    pub(super) fn telemetry_state(&self, role: Role, started: bool) -> u8 {
        if !started {
            role_state::ABSENT
        } else if self.is_stopped(role) {
            role_state::STOPPED
        } else if self.is_watched(role) {
            role_state::ALIVE
        } else {
            role_state::DOWN
        }
    }

    /// Whether the faults of `step` are still to inject (then they count as injected).
    pub(super) fn inject_for(&mut self, step: u64) -> bool {
        if self.injected_for == Some(step) {
            return false;
        }
        self.injected_for = Some(step);
        true
    }

    /// When every agent's publisher was first seen, `now` if not before.
    pub(super) fn all_connected_at(&mut self, now: u64) -> u64 {
        *self.all_connected_ns.get_or_insert(now)
    }

    /// A stop to continue at step `c.step`.
    pub(super) fn continue_later(&mut self, c: Continue) {
        self.pending_cont.push(c);
    }

    /// The continues due at `step` or by the time `now`, in the order they were added.
    pub(super) fn take_due_continues(&mut self, step: u64, now: u64) -> Vec<Continue> {
        take_due(&mut self.pending_cont, step, now)
    }

    /// The role was continued (SIGCONT) at `now` from the stop of fault `fault`.
    pub(super) fn continued(&mut self, role: Role, now: u64, fault: usize) {
        if let Some(r) = self.roles.get_mut(&role) {
            r.resumed_ns = Some(now);
            r.awaiting_back = true;
            r.stopped = false;
            r.open_fault = Some(fault);
        }
    }

    /// The role's stop ends by wall time, `steps` steps of `step_ns` from `now` at `step`
    /// (its step will not come while it is stopped).
    pub(super) fn continue_by_wall_time(&mut self, role: Role, step: u64, now: u64, step_ns: u64) {
        for c in self.pending_cont.iter_mut().filter(|c| c.role == role) {
            if c.wall_ns.is_none() {
                let steps = c.step.saturating_sub(step).max(1);
                c.wall_ns = Some(now.saturating_add(steps.saturating_mul(step_ns)));
            }
        }
    }

    /// Forget the role's scheduled SIGCONTs (its stopped process was killed to be restarted).
    pub(super) fn drop_continues(&mut self, role: Role) {
        self.pending_cont.retain(|c| c.role != role);
    }

    /// The earliest wall-time SIGCONT pending.
    pub(super) fn next_wall_continue(&self) -> Option<u64> {
        self.pending_cont.iter().filter_map(|c| c.wall_ns).min()
    }
}

/// The roles whose scheduled restart time has come, in role order.
fn due_restarts(scheduled: impl Iterator<Item = (Role, Option<u64>)>, now: u64) -> Vec<Role> {
    scheduled
        .filter(|(_, at)| at.is_some_and(|t| t <= now))
        .map(|(r, _)| r)
        .collect()
}

/// The roles the health check looks for in the node registry: those we neither start nor
/// already watch (`ours`), which may join by themselves.
pub(super) fn joinable(ours: impl Fn(Role) -> bool) -> Vec<Role> {
    [Role::Env, Role::Human, Role::Td3, Role::Blocker]
        .into_iter()
        .filter(|&r| !ours(r))
        .collect()
}

/// The pending continues due at `step` or by the time `now` (removed from `pending`), in the
/// order they were added.
fn take_due(pending: &mut Vec<Continue>, step: u64, now: u64) -> Vec<Continue> {
    let due = |c: &Continue| c.step <= step || c.wall_ns.is_some_and(|t| t <= now);
    let out = pending.iter().filter(|c| due(c)).copied().collect();
    pending.retain(|c| !due(c));
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::supervisor::SupervisorConfig;

    fn procs(restart: RestartPolicy) -> Processes {
        let mut f = FaultConfig::default();
        for r in Role::PROCESSES {
            f.roles.insert(
                r,
                SupervisorConfig {
                    restart,
                    ..SupervisorConfig::default()
                },
            );
        }
        Processes::new(&f)
    }

    #[test]
    fn restarts_are_due_at_their_time() {
        let s = [
            (Role::Env, None),
            (Role::Human, Some(100)),
            (Role::Td3, Some(101)),
            (Role::Blocker, Some(50)),
        ];
        assert_eq!(due_restarts(s.into_iter(), 99), [Role::Blocker]);
        assert_eq!(
            due_restarts(s.into_iter(), 100),
            [Role::Human, Role::Blocker]
        );
        assert!(due_restarts(s.into_iter(), 49).is_empty());
        let mut p = procs(RestartPolicy::Always);
        p.schedule_restart(Role::Td3, 100);
        p.schedule_restart(Role::Env, 300);
        assert_eq!(p.next_restart_at(), Some(100));
        assert!(p.take_due_restarts(99).is_empty());
        assert_eq!(p.take_due_restarts(100), [Role::Td3]);
        assert!(p.take_due_restarts(200).is_empty(), "taken once");
        assert_eq!(p.restart_at(Role::Env), Some(300));
        assert_eq!(p.next_restart_at(), Some(300));
    }

    #[test]
    fn only_roles_nobody_runs_are_looked_for() {
        assert!(joinable(|_| true).is_empty());
        assert_eq!(joinable(|r| r != Role::Td3), [Role::Td3]);
        assert_eq!(joinable(|_| false).len(), 4);
    }

    #[test]
    fn a_stop_is_continued_at_its_step_or_by_wall_time() {
        let c = |step, wall_ns, role, fault| Continue {
            step,
            wall_ns,
            role,
            fault,
        };
        let mut pending = vec![
            c(130, None, Role::Human, 0),
            c(101, None, Role::Td3, 1),
            c(200, Some(5_000), Role::Env, 2),
        ];
        assert_eq!(
            take_due(&mut pending, 130, 0),
            [c(130, None, Role::Human, 0), c(101, None, Role::Td3, 1)]
        );
        assert_eq!(pending, [c(200, Some(5_000), Role::Env, 2)]);
        assert!(take_due(&mut pending, 150, 4_999).is_empty());
        // The stopped environment keeps the run at step 150: its wall time ends the stop.
        assert_eq!(
            take_due(&mut pending, 150, 5_000),
            [c(200, Some(5_000), Role::Env, 2)]
        );
        assert!(pending.is_empty());
        let mut p = procs(RestartPolicy::Always);
        p.continue_later(c(200, None, Role::Env, 0));
        p.continue_later(c(120, None, Role::Td3, 1));
        assert_eq!(p.next_wall_continue(), None);
        // Ten steps of 1 ms ahead, from now = 1000 at step 190.
        p.continue_by_wall_time(Role::Env, 190, 1_000, 1_000_000);
        assert_eq!(p.next_wall_continue(), Some(1_000 + 10_000_000));
        p.drop_continues(Role::Td3);
        assert_eq!(
            p.take_due_continues(0, u64::MAX),
            [c(200, Some(10_001_000), Role::Env, 0)]
        );
    }

    #[test]
    fn a_role_is_back_when_it_answers_after_its_restart_or_continue() {
        let mut p = procs(RestartPolicy::RestartAndWait);
        assert!(p.policy_waits(Role::Td3));
        // Never started: nothing to come back from.
        assert_eq!(p.answered(Role::Td3, 10), None);
        p.spawned(Role::Td3, 100);
        assert_eq!(p.owes_since(Role::Td3, 50), 100);
        assert_eq!(p.owes_since(Role::Td3, 150), 150);
        let back = p.answered(Role::Td3, 200).unwrap();
        assert_eq!(back.fault, None);
        assert_eq!(p.answered(Role::Td3, 300), None, "back once");
        // A stop continued at 1000 is back 500 ns later, whatever the supervisor says.
        assert!(p.mark_stopped(Role::Human));
        assert!(!p.mark_stopped(Role::Human), "known already");
        assert!(p.is_stopped(Role::Human));
        p.continued(Role::Human, 1_000, 3);
        assert!(!p.is_stopped(Role::Human));
        assert_eq!(p.fault_of(Role::Human), Some(3));
        assert_eq!(
            p.answered(Role::Human, 1_500),
            Some(Back {
                fault: Some(3),
                after_ns: Some(500)
            })
        );
        assert_eq!(p.fault_of(Role::Human), None);
        p.give_up(Role::Blocker);
        assert!(p.gave_up(Role::Blocker) && !p.policy_waits(Role::Blocker));
        p.replaced(Role::Blocker, 2_000);
        assert!(!p.gave_up(Role::Blocker) && p.policy_waits(Role::Blocker));
    }

    #[test]
    fn a_fresh_process_may_take_the_start_up_time_to_answer() {
        let mut p = procs(RestartPolicy::RestartAndWait);
        let t = RunTiming {
            startup_timeout_ms: 10,
            env_timeout_ms: 2,
            ..RunTiming::default()
        };
        assert_eq!(p.hang_ns(Role::Td3, &t), 2_000_000);
        p.spawned(Role::Td3, 0);
        assert_eq!(p.hang_ns(Role::Td3, &t), 10_000_000);
        assert!(p.inject_for(4));
        assert!(!p.inject_for(4));
        assert_eq!(p.all_connected_at(7), 7);
        assert_eq!(p.all_connected_at(9), 7);
        assert_eq!(p.telemetry_state(Role::Td3, false), role_state::ABSENT);
        assert_eq!(p.telemetry_state(Role::Td3, true), role_state::DOWN);
        p.mark_stopped(Role::Td3);
        assert_eq!(p.telemetry_state(Role::Td3, true), role_state::STOPPED);
    }
}
