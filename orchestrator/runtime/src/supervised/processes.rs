//! The role processes: spawning, deaths, scheduled restarts, swaps and the periodic health
//! check (the supervisor's verdicts applied).

use super::*;

impl Core {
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
        if let Some(r) = self.procs.roles.get_mut(&role) {
            r.awaiting_back = true;
            r.stopped = false;
            r.spawned_ns = now_ns();
        }
        self.event(
            Some(role),
            EventKind::Spawned,
            format!("pid {pid}: {}", cmd.display()),
        );
        Ok(())
    }

    pub(super) fn fault_of(&self, role: Role) -> Option<usize> {
        self.procs.roles.get(&role).and_then(|r| r.open_fault)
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
        let Some(rs) = self.procs.roles.get_mut(&d.role) else {
            return Ok(());
        };
        rs.stopped = false;
        let verdict = rs.supervisor.on_exit(d.detected_ns, d.cause.is_failure());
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
                rs.restart_at = Some(at_ns);
                let delay = at_ns.saturating_sub(d.detected_ns) / 1_000;
                self.event(
                    Some(d.role),
                    EventKind::RestartScheduled,
                    format!("attempt {attempt} in {delay} us"),
                );
            }
            Verdict::GiveUp { reason } => {
                rs.gave_up = true;
                self.ledger
                    .report
                    .recovery
                    .gave_up
                    .push(format!("{}: {reason}", d.role));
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
        let scheduled = self.procs.roles.iter().map(|(k, r)| (*k, r.restart_at));
        for role in due_restarts(scheduled, now) {
            if let Some(r) = self.procs.roles.get_mut(&role) {
                r.restart_at = None;
            }
            *self
                .ledger
                .report
                .recovery
                .restarts
                .entry(role.name().into())
                .or_insert(0) += 1;
            if role != Role::Env {
                self.spawn(role)?;
                continue;
            }
            let file = self.write_resume_file();
            self.spawn_with(role, file.as_deref())?;
            self.resume.forward_sent = Some(0);
            let from = match (&file, self.resume.snapshot) {
                (Some(_), Some(s)) => {
                    self.ledger.report.recovery.env_snapshot_resumes += 1;
                    format!("from its snapshot of step {}", s.step)
                }
                _ => "from step 0".into(),
            };
            self.event(
                Some(role),
                EventKind::EnvResume,
                format!(
                    "fast-forwarding {from} to step {}",
                    self.resume.executed.len()
                ),
            );
        }
        Ok(())
    }

    /// Write the environment's last snapshot for its restart (`None`: there is none, or it
    /// could not be written: the restarted environment then starts at step 0).
    fn write_resume_file(&mut self) -> Option<PathBuf> {
        let snapshot = self.resume.snapshot?;
        let path = self.resume_path();
        let file = ResumeFile {
            run_id: self.run_id,
            seed: self.spec.seed,
            snapshot,
        };
        match file.save(&path) {
            Ok(()) => Some(path),
            Err(e) => {
                tracing::warn!(error = %e, "writing the environment's resume file");
                None
            }
        }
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
        if let Some(r) = self.procs.roles.get_mut(&role) {
            r.restart_at = None;
            r.gave_up = false;
            r.supervisor.on_exit(now_ns(), false);
        }
        self.ledger.report.recovery.swaps += 1;
        self.spawn(role)?;
        if role == Role::Env {
            self.resume.forward_sent = Some(0);
        }
        Ok(())
    }

    /// Find roles we did not spawn through the node registry, and clean up dead nodes.
    pub(super) fn health_check(&mut self, now: u64) -> Result<(), RunError> {
        self.procs.next_health_ns = now + self.spec.faults.health_check_ms * 1_000_000;
        let unspawned =
            joinable(|r| self.spec.commands.contains_key(&r) || self.procs.liveness.is_watched(r));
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
                if let Some(r) = self.procs.roles.get_mut(&role) {
                    r.awaiting_back = true;
                    r.supervisor.on_exit(now, false);
                }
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
fn joinable(ours: impl Fn(Role) -> bool) -> Vec<Role> {
    [Role::Env, Role::Human, Role::Td3, Role::Blocker]
        .into_iter()
        .filter(|&r| !ours(r))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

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
    }

    #[test]
    fn only_roles_nobody_runs_are_looked_for() {
        assert!(joinable(|_| true).is_empty());
        assert_eq!(joinable(|r| r != Role::Td3), [Role::Td3]);
        assert_eq!(joinable(|_| false).len(), 4);
    }
}
