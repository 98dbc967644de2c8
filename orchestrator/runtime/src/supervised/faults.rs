//! Fault injection: the schedule's kills, stops and terminations, applied at their step.

use super::*;

impl Core {
    pub(super) fn inject(&mut self, now: u64) {
        let due: Vec<Fault> = self
            .spec
            .schedule
            .iter()
            .filter(|f| f.step == self.step)
            .copied()
            .collect();
        for f in due {
            let pid = self.procs.liveness.pid(f.role);
            let i = self.ledger.report.faults.len();
            let (sig, name) = match f.kind {
                FaultKind::Kill => (libc::SIGKILL, "SIGKILL"),
                FaultKind::Term => (libc::SIGTERM, "SIGTERM"),
                FaultKind::Stop { .. } => (libc::SIGSTOP, "SIGSTOP"),
            };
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
            if let FaultKind::Stop { steps } = f.kind {
                self.procs
                    .pending_cont
                    .push((self.step + steps.max(1), f.role, i));
            }
            self.event(
                Some(f.role),
                EventKind::FaultInjected,
                format!("{name} to pid {}", pid.unwrap_or(0)),
            );
        }
        let conts: Vec<(u64, Role, usize)> = self
            .procs
            .pending_cont
            .iter()
            .filter(|c| c.0 <= self.step)
            .copied()
            .collect();
        self.procs.pending_cont.retain(|c| c.0 > self.step);
        for (_, role, i) in conts {
            if let Some(pid) = self.procs.liveness.pid(role) {
                liveness::send_signal(pid, libc::SIGCONT);
                if let Some(r) = self.procs.roles.get_mut(&role) {
                    r.resumed_ns = Some(now_ns());
                    r.awaiting_back = true;
                    r.open_fault = Some(i);
                }
                self.event(
                    Some(role),
                    EventKind::FaultCleared,
                    format!("SIGCONT to pid {pid}"),
                );
            }
        }
        let _ = now;
    }
}
