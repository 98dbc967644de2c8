//! Fault injection: the schedule's kills, stops and terminations, applied at their step.

use super::processes::Continue;
use super::spec::{Fault, FaultKind, FaultRecord};
use super::StepLoop;
use crate::liveness;
use copilot_ipc::now_ns;
use copilot_protocol::frames::Role;
use copilot_runfile::recorder::EventKind;

impl StepLoop {
    pub(super) fn inject(&mut self, now: u64) {
        for f in due_faults(&self.spec.schedule, self.step) {
            let pid = self.procs.pid(f.role);
            let (sig, name) = signal_of(f.kind);
            let t = now_ns();
            let sent = pid.is_some_and(|p| liveness::send_signal(p, sig));
            if sent && f.kind == FaultKind::Term {
                // A stopped process only acts on SIGTERM once it runs again.
                if let Some(p) = pid {
                    liveness::send_signal(p, libc::SIGCONT);
                }
            }
            let i = self.ledger.fault(FaultRecord {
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
            self.procs.fault_opened(f.role, i);
            if let Some(at) = continue_at(f.kind, self.step) {
                self.procs.continue_later(Continue {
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
        for c in self.procs.take_due_continues(self.step, now) {
            let role = c.role;
            if let Some(pid) = self.procs.pid(role) {
                liveness::send_signal(pid, libc::SIGCONT);
                self.procs.continued(role, now_ns(), c.fault);
                if role == Role::Env {
                    // Its silence counts from now: it was stopped, not slow.
                    self.resume.continued(now_ns());
                }
                self.event(
                    Some(role),
                    EventKind::FaultCleared,
                    format!("SIGCONT to pid {pid}"),
                );
            }
        }
    }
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
    }
}
