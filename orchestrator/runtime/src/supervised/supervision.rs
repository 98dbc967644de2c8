//! The supervisor's verdicts applied: spawning, deaths, scheduled restarts (a restarted
//! environment resumes from its snapshot), swaps and the periodic health check. The state
//! they change is the parts' ([`super::processes::Processes`], [`super::resume::EnvResume`],
//! [`super::ledger::Ledger`]); this is the loop saying what happened.

use super::processes::joinable;
use super::spec::{RunError, SwapRequest};
use super::StepLoop;
use crate::liveness::{self, Death};
use crate::supervisor::Verdict;
use copilot_ipc::now_ns;
use copilot_protocol::frames::Role;
use copilot_runfile::recorder::EventKind;

impl StepLoop {
    pub(super) fn spawn(&mut self, role: Role) -> Result<(), RunError> {
        self.spawn_with(role, None)
    }

    /// Start the role's process; `resume`: the resume file a restarted environment gets.
    fn spawn_with(&mut self, role: Role, resume: Option<&std::path::Path>) -> Result<(), RunError> {
        let Some(mut cmd) = self.spec.commands.get(&role).cloned() else {
            return Ok(());
        };
        if let Some(p) = resume {
            cmd.env.insert(
                copilot_protocol::snapshot::RESUME_VAR.into(),
                p.display().to_string(),
            );
        }
        let child = cmd
            .spawn(&self.spec.run, self.spec.seed, self.spec.quiet)
            .map_err(|e| RunError::Spawn {
                role,
                program: cmd.program.display().to_string(),
                detail: e.to_string(),
            })?;
        let pid = child.id();
        self.procs.liveness.watch_child(role, child)?;
        self.rebuild = true;
        self.procs.spawned(role, now_ns());
        self.event(
            Some(role),
            EventKind::Spawned,
            format!("pid {pid}: {}", cmd.display()),
        );
        Ok(())
    }

    pub(super) fn on_death(&mut self, d: Death) -> Result<(), RunError> {
        self.detected(d.role, d.detected_ns, "pidfd");
        self.event(
            Some(d.role),
            EventKind::Died,
            format!("pid {} ({}), detected by pidfd", d.pid, d.cause),
        );
        self.rebuild = true;
        if self.step == 0 && self.spec.strict_start {
            // Dying before the first answer is a configuration error (a bad command line, a
            // missing file): restarting would only repeat it.
            return Err(RunError::Startup(format!(
                "the {} process exited ({}) before answering the first state; see its messages above",
                d.role, d.cause
            )));
        }
        let Some(verdict) = self
            .procs
            .exited(d.role, d.detected_ns, d.cause.is_failure())
        else {
            return Ok(());
        };
        if !self.spec.commands.contains_key(&d.role) {
            self.event(
                Some(d.role),
                EventKind::AwaitingRejoin,
                "not started by us: waiting for a new process to join".into(),
            );
            return Ok(());
        }
        match verdict {
            Verdict::Restart { at_ns, attempt } => {
                self.procs.schedule_restart(d.role, at_ns);
                let delay = at_ns.saturating_sub(d.detected_ns) / 1_000;
                self.event(
                    Some(d.role),
                    EventKind::RestartScheduled,
                    format!("attempt {attempt} in {delay} us"),
                );
            }
            Verdict::GiveUp { reason } => {
                self.procs.give_up(d.role);
                self.ledger.gave_up(d.role, &reason);
                self.event(Some(d.role), EventKind::GaveUp, reason);
                // Nobody restarts it, so nobody else cleans its resources up.
                match liveness::cleanup_dead_nodes(&self.spec.run) {
                    Ok(n) => {
                        self.event(None, EventKind::Cleanup, format!("{n} dead nodes removed"))
                    }
                    Err(e) => tracing::warn!(error = %e, "cleaning up dead nodes"),
                }
            }
        }
        Ok(())
    }

    pub(super) fn handle_deaths(&mut self) -> Result<(), RunError> {
        for d in self.procs.liveness.poll() {
            self.on_death(d)?;
        }
        Ok(())
    }

    pub(super) fn due_restarts(&mut self, now: u64) -> Result<(), RunError> {
        for role in self.procs.take_due_restarts(now) {
            self.ledger.restart(role);
            self.procs.count_restart(role, self.step);
            if role != Role::Env {
                self.spawn(role)?;
                continue;
            }
            let file =
                self.resume
                    .write_resume_file(&self.resume_path(), self.run_id, self.spec.seed);
            self.spawn_with(role, file.as_deref())?;
            self.resume.restarted();
            let from = match (&file, self.resume.snapshot_step()) {
                (Some(_), Some(step)) => {
                    self.ledger.env_snapshot_resume();
                    format!("from its snapshot of step {step}")
                }
                _ => "from step 0".into(),
            };
            self.event(
                Some(role),
                EventKind::EnvResume,
                format!("fast-forwarding {from} to step {}", self.resume.logged()),
            );
        }
        Ok(())
    }

    pub(super) fn swap(&mut self, req: SwapRequest) -> Result<(), RunError> {
        let role = req.role;
        if let Some(mut c) = self.procs.liveness.unwatch(role) {
            let _ = c.kill();
            let _ = c.wait();
        }
        self.event(
            Some(role),
            EventKind::Swap,
            format!("replacing with {}", req.command.display()),
        );
        self.spec.commands.insert(role, req.command);
        self.procs.replaced(role, now_ns());
        self.ledger.swap();
        self.spawn(role)?;
        if role == Role::Env {
            self.resume.restarted();
        }
        Ok(())
    }

    /// Find roles we did not spawn through the node registry, and clean up dead nodes.
    pub(super) fn health_check(&mut self, now: u64) -> Result<(), RunError> {
        self.procs.next_health_ns = now + self.spec.faults.health_check_ms * 1_000_000;
        let unspawned =
            joinable(|r| self.spec.commands.contains_key(&r) || self.procs.is_watched(r));
        if unspawned.is_empty() {
            return Ok(());
        }
        let nodes = liveness::list_run_nodes(&self.spec.run)?;
        if nodes.iter().any(|n| !n.alive) {
            let n = liveness::cleanup_dead_nodes(&self.spec.run)?;
            self.event(None, EventKind::Cleanup, format!("{n} dead nodes removed"));
        }
        for role in unspawned {
            let name = self.spec.run.node_name(role);
            if let Some(n) = nodes.iter().find(|n| n.alive && n.name == name) {
                self.procs.liveness.watch_pid(role, n.pid)?;
                self.procs.joined(role, now);
                self.rebuild = true;
                self.event(
                    Some(role),
                    EventKind::Joined,
                    format!("pid {} found in Node::list", n.pid),
                );
            }
        }
        Ok(())
    }

    /// The loop noticed the role's open fault at `now`, by `how`.
    pub(super) fn detected(&mut self, role: Role, now: u64, how: &str) {
        if let Some(i) = self.procs.fault_of(role) {
            self.ledger.detected(i, now, how);
        }
    }

    /// A role that was down answered again: its fault's return time, and the event.
    pub(super) fn back_in_loop(&mut self, role: Role, back: super::processes::Back) {
        if let (Some(i), Some(b)) = (back.fault, back.after_ns) {
            self.ledger.back_in_loop(i, b);
        }
        self.event(
            Some(role),
            EventKind::BackInLoop,
            back.after_ns.map_or("first answer".into(), |b| {
                format!("{} us after going down", b / 1_000)
            }),
        );
    }
}
