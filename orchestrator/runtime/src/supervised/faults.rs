//! Fault injection: the schedule's kills, stops and terminations, applied at their step.

use super::*;

impl Core {
    pub(super) fn inject(&mut self, now: u64) {
        for f in due_faults(&self.spec.schedule, self.step) {
            let pid = self.procs.liveness.pid(f.role);
            let i = self.ledger.report.faults.len();
            let (sig, name) = signal_of(f.kind);
            let t = now_ns();
            let sent = pid.is_some_and(|p| liveness::send_signal(p, sig));
            if sent && f.kind == FaultKind::Term {
                // A stopped process only acts on SIGTERM once it runs again.
                if let Some(p) = pid {
                    liveness::send_signal(p, libc::SIGCONT);
                }
            }
            self.ledger.report.faults.push(FaultRecord {
                fault: f,
                injected: sent,
                injected_ns: t,
                detection_us: None,
                back_in_loop_us: None,
                how_detected: String::new(),
            });
            if !sent {
                self.event(
                    Some(f.role),
                    EventKind::FaultSkipped,
                    format!("{name}: the role has no live process"),
                );
                continue;
            }
            if let Some(r) = self.procs.roles.get_mut(&f.role) {
                r.open_fault = Some(i);
            }
            if let Some(at) = continue_at(f.kind, self.step) {
                self.procs.pending_cont.push(Continue {
                    step: at,
                    wall_ns: None,
                    role: f.role,
                    fault: i,
                });
            }
            self.event(
                Some(f.role),
                EventKind::FaultInjected,
                format!("{name} to pid {}", pid.unwrap_or(0)),
            );
        }
        self.continue_due(now);
    }

    /// Send the SIGCONTs that are due: by step, or by wall time for a stop that keeps the run
    /// from advancing (a stopped environment).
    pub(super) fn continue_due(&mut self, now: u64) {
        for c in take_due(&mut self.procs.pending_cont, self.step, now) {
            let role = c.role;
            if let Some(pid) = self.procs.liveness.pid(role) {
                liveness::send_signal(pid, libc::SIGCONT);
                if let Some(r) = self.procs.roles.get_mut(&role) {
                    r.resumed_ns = Some(now_ns());
                    r.awaiting_back = true;
                    r.stopped = false;
                    r.open_fault = Some(c.fault);
                }
                if role == Role::Env {
                    // Its silence counts from now: it was stopped, not slow.
                    self.resume.stall_since = now_ns();
                }
                self.event(
                    Some(role),
                    EventKind::FaultCleared,
                    format!("SIGCONT to pid {pid}"),
                );
            }
        }
    }

    /// The role's stop ends by wall time, `after_ns` from `now` (its step will not come while
    /// it is stopped).
    pub(super) fn continue_by_wall_time(&mut self, role: Role, now: u64, step_ns: u64) {
        for c in self
            .procs
            .pending_cont
            .iter_mut()
            .filter(|c| c.role == role)
        {
            if c.wall_ns.is_none() {
                let steps = c.step.saturating_sub(self.step).max(1);
                c.wall_ns = Some(now.saturating_add(steps.saturating_mul(step_ns)));
            }
        }
    }

    /// Forget the role's scheduled SIGCONTs (its stopped process was killed to be restarted).
    pub(super) fn drop_continues(&mut self, role: Role) {
        self.procs.pending_cont.retain(|c| c.role != role);
    }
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

/// The faults of the schedule that fall on `step`, in schedule order.
fn due_faults(schedule: &[Fault], step: u64) -> Vec<Fault> {
    schedule
        .iter()
        .filter(|f| f.step == step)
        .copied()
        .collect()
}

/// The signal that injects a fault of `kind`, and its name.
fn signal_of(kind: FaultKind) -> (i32, &'static str) {
    match kind {
        FaultKind::Kill => (libc::SIGKILL, "SIGKILL"),
        FaultKind::Term => (libc::SIGTERM, "SIGTERM"),
        FaultKind::Stop { .. } => (libc::SIGSTOP, "SIGSTOP"),
    }
}

/// The step at which a stop injected at `step` is continued (`None`: not a stop).
fn continue_at(kind: FaultKind, step: u64) -> Option<u64> {
    match kind {
        FaultKind::Stop { steps } => Some(step.saturating_add(steps.max(1))),
        _ => None,
    }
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

    fn fault(role: Role, step: u64, kind: FaultKind) -> Fault {
        Fault { role, step, kind }
    }

    #[test]
    fn the_faults_of_a_step_in_schedule_order() {
        let s = [
            fault(Role::Td3, 5, FaultKind::Kill),
            fault(Role::Env, 9, FaultKind::Term),
            fault(Role::Human, 5, FaultKind::Stop { steps: 3 }),
        ];
        assert_eq!(due_faults(&s, 5), [s[0], s[2]]);
        assert_eq!(due_faults(&s, 9), [s[1]]);
        assert!(due_faults(&s, 6).is_empty());
        assert_eq!(signal_of(FaultKind::Kill), (libc::SIGKILL, "SIGKILL"));
        assert_eq!(signal_of(FaultKind::Term), (libc::SIGTERM, "SIGTERM"));
        assert_eq!(signal_of(s[2].kind), (libc::SIGSTOP, "SIGSTOP"));
    }

    #[test]
    fn a_stop_is_continued_its_steps_later_and_at_least_one() {
        assert_eq!(continue_at(FaultKind::Stop { steps: 30 }, 100), Some(130));
        assert_eq!(continue_at(FaultKind::Stop { steps: 0 }, 100), Some(101));
        assert_eq!(continue_at(FaultKind::Kill, 100), None);
        assert_eq!(
            continue_at(FaultKind::Stop { steps: 5 }, u64::MAX),
            Some(u64::MAX)
        );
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
    }
}
