//! The supervised step loop: one scheme over the four role processes, surviving their deaths,
//! hangs and malformed frames. Used by `copilot chaos` (with a fault schedule) and `copilot swap`
//! (through its control channel).
//!
//! This is the only step loop of the multi-process runtime: `copilot run` (lockstep or paced,
//! recording every step and the per-stage latency), `copilot chaos` (with a fault schedule) and
//! `copilot swap` (through the control channel) all run through [`run_full`].
//!
//! Per step: wait for the environment's state of step `s`; collect each live agent's answer for
//! `s` until its deadline; reject malformed answers (counted by reason, treated as missing); run
//! the decision tree with the missing roles as `None` (its per-role fallbacks decide); publish
//! the action. Deaths wake the loop through pidfds attached to the same WaitSet as the frame
//! listeners ([`crate::liveness`]); restarts follow [`crate::supervisor`]. A restarted
//! environment is fast-forwarded to the current step by replaying the run's executed actions
//! (the environment is deterministic given its seed), and the state it reaches is compared with
//! the last state the dead one published, so no step is lost or executed twice.

use crate::fault_config::FaultConfig;
use crate::liveness::{self, Death, Liveness, PidFd, ProcState};
use crate::move_log::{MoveLog, MoveLogError};
use crate::supervisor::{Supervisor, Verdict};
use copilot_core::decision_tree::{decide, Decision, StepInputs, TreeConfig};
use copilot_core::evaluator::StepRecord;
use copilot_core::metrics::Metrics;
use copilot_core::scheme::Scheme;
use copilot_env::StepInfo;
use copilot_runfile::latency::Latency;
use copilot_runfile::recorder::{
    EventKind, Recorder, RecorderError, RunEvent, RunSummary, StepRow, StepTimes,
};
use copilot_shared::agent::{BlockerOutput, HumanOutput, MachineOutput};
use copilot_shared::frames::{
    ActionFrame, BlockerFrame, Frame, FrameError, FrameHeader, FrameKind, HumanFrame, Role,
    StateFrame, Td3Frame, TelemetryFrame,
};
use copilot_shared::geometry::FullState;
use copilot_shared::ipc::{self, now_ns, wait, IpcError, Receiver, Sender, WaitStrategy};
use copilot_shared::services::{self, RunName};
use copilot_shared::validate::{check_timing, Expect, Reason, Timing};
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum RunError {
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error(transparent)]
    Liveness(#[from] liveness::LivenessError),
    #[error("starting the {role} process ({program}): {detail}")]
    Spawn {
        role: Role,
        program: String,
        detail: String,
    },
    #[error("{0}")]
    Stalled(String),
    #[error(transparent)]
    Record(#[from] RecorderError),
    #[error("start-up failed: {0}")]
    Startup(String),
    #[error(transparent)]
    MoveLog(#[from] MoveLogError),
}

/// How to start one role's process. `{run}` and `{seed}` in the arguments are replaced.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RoleCommand {
    pub program: PathBuf,
    pub args: Vec<String>,
    /// Extra environment variables of the process.
    pub env: BTreeMap<String, String>,
}

impl RoleCommand {
    pub fn new(program: impl Into<PathBuf>, args: &[&str]) -> RoleCommand {
        RoleCommand {
            program: program.into(),
            args: args.iter().map(|s| s.to_string()).collect(),
            env: BTreeMap::new(),
        }
    }

    /// `argv` as given on a command line (`CMD ARGS...`).
    pub fn from_argv(argv: &[String]) -> Option<RoleCommand> {
        let (p, rest) = argv.split_first()?;
        Some(RoleCommand {
            program: PathBuf::from(p),
            args: rest.to_vec(),
            env: BTreeMap::new(),
        })
    }

    fn spawn(&self, role: Role, run: &RunName, seed: u64, quiet: bool) -> Result<Child, RunError> {
        let args: Vec<String> = self
            .args
            .iter()
            .map(|a| {
                a.replace("{run}", run.as_str())
                    .replace("{seed}", &seed.to_string())
            })
            .collect();
        let mut cmd = Command::new(&self.program);
        crate::rt_priority::start_children_at_original(&mut cmd);
        cmd.args(&args)
            .envs(&self.env)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(if quiet {
                Stdio::null()
            } else {
                Stdio::inherit()
            })
            .spawn()
            .map_err(|e| RunError::Spawn {
                role,
                program: self.program.display().to_string(),
                detail: e.to_string(),
            })
    }

    pub fn display(&self) -> String {
        let mut s = self.program.display().to_string();
        for a in &self.args {
            s.push(' ');
            s.push_str(a);
        }
        s
    }
}

/// The shipped roles, started as `copilot role <name>` from the `copilot` beside the running
/// executable (`target/<profile>/`): one build of `copilot` runs every process.
pub fn default_commands(bin_dir: &std::path::Path, env: &str) -> BTreeMap<Role, RoleCommand> {
    let copilot = bin_dir.join("copilot");
    let role = |name: &str, extra: &[&str]| {
        let mut args = vec!["role", name, "--run", "{run}", "--seed", "{seed}"];
        args.extend_from_slice(extra);
        RoleCommand::new(copilot.clone(), &args)
    };
    let mut m = BTreeMap::new();
    m.insert(Role::Env, role("env", &["--env", env]));
    m.insert(Role::Human, role("human", &[]));
    m.insert(Role::Td3, role("td3", &["--policy", "oracle"]));
    m.insert(Role::Blocker, role("blocker", &[]));
    m
}

/// A fault to inject at the start of a step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum FaultKind {
    /// SIGKILL.
    Kill,
    /// SIGTERM (the process shuts down cleanly).
    Term,
    /// SIGSTOP, and SIGCONT this many steps later.
    Stop { steps: u64 },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Fault {
    pub role: Role,
    pub step: u64,
    pub kind: FaultKind,
}

#[derive(Debug, Clone)]
pub struct RunSpec {
    pub run: RunName,
    pub scheme: Scheme,
    pub tree: TreeConfig,
    pub steps: u64,
    pub seed: u64,
    /// Paced at this rate (the environment releases each state on schedule); lockstep if None.
    pub rate_hz: Option<f64>,
    /// Paced: each agent's deadline after the state was published (default: the fault
    /// config's `input_timeout_ms` after the orchestrator saw the state, as in lockstep).
    pub paced_deadline_ns: Option<u64>,
    /// How the loop waits for frames.
    pub wait: WaitStrategy,
    /// Step 0 needs every role: one that dies before it or does not answer it within
    /// `startup_timeout_ms` fails the run (a configuration error) instead of starting it
    /// degraded.
    pub strict_start: bool,
    pub faults: FaultConfig,
    /// Roles to spawn; a role without a command must be started by somebody else and is found
    /// through iceoryx2's node registry.
    pub commands: BTreeMap<Role, RoleCommand>,
    pub schedule: Vec<Fault>,
    /// How long step 0 waits for every role to come up.
    pub startup_timeout_ms: u64,
    /// How long the loop waits for a live environment before giving up.
    pub env_timeout_ms: u64,
    /// Silence the children's stderr.
    pub quiet: bool,
    /// Serve the control channel (`copilot swap`).
    pub control: bool,
}

impl RunSpec {
    pub fn new(run: RunName, scheme: Scheme, steps: u64) -> RunSpec {
        RunSpec {
            run,
            scheme,
            tree: TreeConfig::default(),
            steps,
            seed: 1,
            rate_hz: None,
            paced_deadline_ns: None,
            wait: WaitStrategy::Event,
            strict_start: false,
            faults: FaultConfig::default(),
            commands: BTreeMap::new(),
            schedule: Vec::new(),
            startup_timeout_ms: 10_000,
            env_timeout_ms: 5_000,
            quiet: true,
            control: false,
        }
    }
}

/// One entry of the run's event log (the run file holds the same, typed: [`RunEvent`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Event {
    /// Nanoseconds since the run started (monotonic).
    pub t_ns: u64,
    pub step: u64,
    pub role: Option<Role>,
    pub kind: &'static str,
    pub detail: String,
}

/// What happened to one injected fault.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FaultRecord {
    pub fault: Fault,
    pub injected: bool,
    pub injected_ns: u64,
    /// From injection to the loop noticing (pidfd wake, or the missed deadline of a stopped
    /// process).
    pub detection_us: Option<f64>,
    /// From the process's end (or SIGCONT) to its first valid answer again.
    pub back_in_loop_us: Option<f64>,
    pub how_detected: String,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct RunReport {
    pub run: String,
    pub scheme: String,
    pub steps_requested: u64,
    pub steps_done: u64,
    pub faults: Vec<FaultRecord>,
    /// Steps with at least one agent missing.
    pub degraded_steps: u64,
    /// `role:why` -> steps (why: dead, stopped, deadline, malformed, down).
    pub degraded_by: BTreeMap<String, u64>,
    /// role -> reason -> rejected frames.
    pub malformed: BTreeMap<String, BTreeMap<String, u64>>,
    /// Answers to an earlier step (after a stop, or superseded): ignored.
    pub late_frames: u64,
    pub restarts: BTreeMap<String, u32>,
    pub gave_up: Vec<String>,
    pub lost_steps: u64,
    pub duplicated_steps: u64,
    /// Steps of the environment re-executed in a restarted environment to reach the current
    /// step (not part of the run: its grid had already executed them once).
    pub env_replayed_steps: u64,
    /// Restarted environments whose state after the replay differed from the last published.
    pub env_resume_mismatches: u64,
    pub halted_steps: u64,
    pub unguarded_steps: u64,
    pub swaps: u64,
    /// Actions sent again because the environment had not answered within 20 ms.
    pub action_resends: u64,
    pub orchestrator_survived: bool,
    pub metrics: Metrics,
    pub events: Vec<Event>,
    pub elapsed_s: f64,
}

impl RunReport {
    pub fn detection_us(&self) -> Vec<f64> {
        self.faults.iter().filter_map(|f| f.detection_us).collect()
    }
    pub fn back_in_loop_us(&self) -> Vec<f64> {
        self.faults
            .iter()
            .filter_map(|f| f.back_in_loop_us)
            .collect()
    }
}

/// A swap request from the control channel, pending execution.
pub struct SwapRequest {
    pub role: Role,
    pub command: RoleCommand,
}

const AGENTS: [Role; 3] = Role::AGENTS;
/// Spinning: how often the WaitSet is looked at (notifications, pidfds).
const SPIN_PASS_NS: u64 = 200_000;
/// How long the environment may take to answer an action before it is sent again.
const RESEND_NS: u64 = 20_000_000;

#[derive(Clone, Copy)]
enum Answer {
    Human(HumanOutput),
    Td3(MachineOutput),
    Blocker(BlockerOutput),
}

struct Collect {
    state: StateFrame,
    full: FullState,
    state_rx_ns: u64,
    deadline_ns: u64,
    got: [Option<Answer>; 3],
    /// Header and arrival time of each answer taken.
    hdr: [FrameHeader; 3],
    t_in: [u64; 3],
    /// Bit `i`: a frame of agent `i` answering this step was rejected.
    malformed: u8,
    why_missing: [Option<String>; 3],
}

struct RoleState {
    supervisor: Supervisor,
    /// Restart scheduled at this time.
    restart_at: Option<u64>,
    gave_up: bool,
    /// Missed the last deadline and is stopped: not waited for while it stays stopped.
    stopped: bool,
    /// Index into `faults` of the fault that took it down, awaiting detection / return.
    open_fault: Option<usize>,
    /// The process was (re)started or continued and has not answered yet.
    awaiting_back: bool,
    /// The monotonic time of the last SIGCONT (a stop's "back in loop" is measured from it).
    resumed_ns: Option<u64>,
}

/// Everything the loop owns besides the iceoryx2 ports.
struct Core {
    spec: RunSpec,
    run_id: u64,
    t0: u64,
    liveness: Liveness,
    roles: BTreeMap<Role, RoleState>,
    report: RunReport,
    step: u64,
    collect: Option<Collect>,
    /// Executed move code of every decided step (replayed into a restarted environment).
    executed: MoveLog,
    prev_action_ns: u64,
    /// The last state each step index was published with by the current environment (for the
    /// resume check).
    last_state: Option<StateFrame>,
    /// A restarted environment is being fast-forwarded: replay actions below this step.
    replay_sent: Option<u64>,
    decided_twice: u64,
    pid_event: bool,
    next_health_ns: u64,
    pending_cont: Vec<(u64, Role, usize)>,
    stall_since: u64,
    rebuild: bool,
    /// The previous step, completed (reward, events, timestamps) by the next state.
    pending: Option<StepRow>,
    rec: Option<Recorder>,
    rec_err: Option<RecorderError>,
    latency: Latency,
    records: Option<Vec<StepRecord>>,
    misses: [u64; 3],
    malformed: [u64; 3],
    late: [u64; 3],
    /// Paced: the monotonic time of step 0's decision; step `s` is scheduled `s` periods later.
    anchor_ns: u64,
    interrupted: bool,
    /// Reused receive buffers (no allocation per step).
    buf_state: Vec<(StateFrame, u64)>,
    buf_human: Vec<HumanFrame>,
    buf_td3: Vec<Td3Frame>,
    buf_blocker: Vec<BlockerFrame>,
    /// The last decided action, re-sent while the environment does not answer it.
    last_action: Option<ActionFrame>,
    /// Faults of this step have been injected.
    injected_for: Option<u64>,
    resends: u64,
    last_send_ns: u64,
    /// What was missing at the previous step (`role:why,...`; empty: nothing).
    missing_desc: String,
    all_connected_ns: Option<u64>,
}

struct Ports<'a> {
    state: &'a Receiver<StateFrame>,
    human: &'a Receiver<HumanFrame>,
    td3: &'a Receiver<Td3Frame>,
    blocker: &'a Receiver<BlockerFrame>,
    action: &'a Sender<ActionFrame>,
    telemetry: &'a Sender<TelemetryFrame>,
    control: Option<&'a crate::control::ControlServer>,
}

enum Tick {
    Wait(u64),
    Rebuild,
    Done,
}

impl Core {
    fn event(&mut self, role: Option<Role>, kind: EventKind, detail: String) {
        let now = now_ns();
        let name = kind.name();
        match role {
            Some(r) => {
                tracing::info!(step = self.step, role = %r, kind = name, %detail, "run event")
            }
            None => tracing::info!(step = self.step, kind = name, %detail, "run event"),
        }
        if let Some(rec) = self.rec.as_mut() {
            let e = RunEvent {
                t_ns: now,
                step: self.step,
                role,
                kind,
                detail: detail.clone(),
            };
            if let Err(e) = rec.event(e) {
                self.rec_err.get_or_insert(e);
            }
        }
        self.report.events.push(Event {
            t_ns: now.saturating_sub(self.t0),
            step: self.step,
            role,
            kind: name,
            detail,
        });
    }

    fn spawn(&mut self, role: Role) -> Result<(), RunError> {
        let Some(cmd) = self.spec.commands.get(&role).cloned() else {
            return Ok(());
        };
        let child = cmd.spawn(role, &self.spec.run, self.spec.seed, self.spec.quiet)?;
        let pid = child.id();
        self.liveness.watch_child(role, child)?;
        self.rebuild = true;
        if let Some(r) = self.roles.get_mut(&role) {
            r.awaiting_back = true;
            r.stopped = false;
        }
        self.event(
            Some(role),
            EventKind::Spawned,
            format!("pid {pid}: {}", cmd.display()),
        );
        Ok(())
    }

    fn fault_of(&self, role: Role) -> Option<usize> {
        self.roles.get(&role).and_then(|r| r.open_fault)
    }

    fn on_death(&mut self, d: Death) -> Result<(), RunError> {
        let ms_since = |t: u64| (d.detected_ns.saturating_sub(t)) as f64 / 1_000.0;
        if let Some(i) = self.fault_of(d.role) {
            let f = &mut self.report.faults[i];
            if f.detection_us.is_none() {
                f.detection_us = Some(ms_since(f.injected_ns));
                f.how_detected = "pidfd".into();
            }
        }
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
        let Some(rs) = self.roles.get_mut(&d.role) else {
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
                self.report.gave_up.push(format!("{}: {reason}", d.role));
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

    fn handle_deaths(&mut self) -> Result<(), RunError> {
        for d in self.liveness.poll() {
            self.on_death(d)?;
        }
        Ok(())
    }

    fn due_restarts(&mut self, now: u64) -> Result<(), RunError> {
        let due: Vec<Role> = self
            .roles
            .iter()
            .filter(|(_, r)| r.restart_at.is_some_and(|t| t <= now))
            .map(|(k, _)| *k)
            .collect();
        for role in due {
            if let Some(r) = self.roles.get_mut(&role) {
                r.restart_at = None;
            }
            *self.report.restarts.entry(role.name().into()).or_insert(0) += 1;
            self.spawn(role)?;
            if role == Role::Env {
                self.replay_sent = Some(0);
                self.event(
                    Some(role),
                    EventKind::EnvResume,
                    format!("fast-forwarding to step {}", self.executed.len()),
                );
            }
        }
        Ok(())
    }

    fn swap(&mut self, req: SwapRequest) -> Result<(), RunError> {
        let role = req.role;
        if let Some(mut c) = self.liveness.unwatch(role) {
            let _ = c.kill();
            let _ = c.wait();
        }
        self.event(
            Some(role),
            EventKind::Swap,
            format!("replacing with {}", req.command.display()),
        );
        self.spec.commands.insert(role, req.command);
        if let Some(r) = self.roles.get_mut(&role) {
            r.restart_at = None;
            r.gave_up = false;
            r.supervisor.on_exit(now_ns(), false);
        }
        self.report.swaps += 1;
        self.spawn(role)?;
        if role == Role::Env {
            self.replay_sent = Some(0);
        }
        Ok(())
    }

    fn inject(&mut self, now: u64) {
        let due: Vec<Fault> = self
            .spec
            .schedule
            .iter()
            .filter(|f| f.step == self.step)
            .copied()
            .collect();
        for f in due {
            let pid = self.liveness.pid(f.role);
            let i = self.report.faults.len();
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
            self.report.faults.push(FaultRecord {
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
            if let Some(r) = self.roles.get_mut(&f.role) {
                r.open_fault = Some(i);
            }
            if let FaultKind::Stop { steps } = f.kind {
                self.pending_cont
                    .push((self.step + steps.max(1), f.role, i));
            }
            self.event(
                Some(f.role),
                EventKind::FaultInjected,
                format!("{name} to pid {}", pid.unwrap_or(0)),
            );
        }
        let conts: Vec<(u64, Role, usize)> = self
            .pending_cont
            .iter()
            .filter(|c| c.0 <= self.step)
            .copied()
            .collect();
        self.pending_cont.retain(|c| c.0 > self.step);
        for (_, role, i) in conts {
            if let Some(pid) = self.liveness.pid(role) {
                liveness::send_signal(pid, libc::SIGCONT);
                if let Some(r) = self.roles.get_mut(&role) {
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

    /// Find roles we did not spawn through the node registry, and clean up dead nodes.
    fn health_check(&mut self, now: u64) -> Result<(), RunError> {
        self.next_health_ns = now + self.spec.faults.health_check_ms * 1_000_000;
        let unspawned: Vec<Role> = [Role::Env, Role::Human, Role::Td3, Role::Blocker]
            .into_iter()
            .filter(|r| !self.spec.commands.contains_key(r) && !self.liveness.is_watched(*r))
            .collect();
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
                self.liveness.watch_pid(role, n.pid)?;
                if let Some(r) = self.roles.get_mut(&role) {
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

    /// A frame that is never used: counted by reason, an event in the run file and the log.
    fn reject(&mut self, role: Role, r: Reason, frame_step: u64) {
        *self
            .report
            .malformed
            .entry(role.name().into())
            .or_default()
            .entry(r.name().into())
            .or_insert(0) += 1;
        if let Some(i) = role.agent_index() {
            self.malformed[i] += 1;
            if let Some(c) = self.collect.as_mut() {
                c.malformed |= 1 << i;
            }
        }
        tracing::warn!(role = %role, step = self.step, reason = %r, "malformed frame treated as missing");
        self.event(
            Some(role),
            EventKind::Malformed { reason: r },
            format!("{}: frame of step {frame_step}", r.name()),
        );
    }

    fn take<F: Frame, T>(
        &mut self,
        role: Role,
        f: &F,
        parse: impl Fn(&F, u64) -> Result<T, FrameError>,
    ) -> Option<T> {
        let expect = Expect {
            step: self.step,
            not_before_ns: self.prev_action_ns,
            now_ns: now_ns(),
        };
        let v = match parse(f, self.run_id) {
            Ok(v) => v,
            Err(e) => {
                self.reject(role, e.into(), f.header().step);
                return None;
            }
        };
        match check_timing(f.header(), &expect) {
            Ok(Timing::Current) => Some(v),
            Ok(Timing::Late) => {
                self.report.late_frames += 1;
                // History after a (re)start repeats the last answer: only a frame of the step
                // just decided is an answer that came too late.
                if f.header().step + 1 == self.step {
                    if let Some(i) = role.agent_index() {
                        self.late[i] += 1;
                    }
                    self.event(
                        Some(role),
                        EventKind::Late,
                        format!("answer to step {}", f.header().step),
                    );
                }
                None
            }
            Err(r) => {
                self.reject(role, r, f.header().step);
                None
            }
        }
    }

    fn store(&mut self, idx: usize, a: Answer, hdr: FrameHeader) {
        let role = AGENTS[idx];
        let Some(c) = self.collect.as_mut() else {
            return;
        };
        if c.got[idx].is_some() {
            return;
        }
        let now = now_ns();
        c.got[idx] = Some(a);
        c.hdr[idx] = hdr;
        c.t_in[idx] = now;
        let Some(rs) = self.roles.get_mut(&role) else {
            return;
        };
        rs.stopped = false;
        if rs.awaiting_back {
            rs.awaiting_back = false;
            let down = rs.supervisor.on_back(now);
            let from_cont = rs.resumed_ns.take().map(|t| now.saturating_sub(t));
            let back = from_cont.or(down);
            if let (Some(i), Some(b)) = (rs.open_fault.take(), back) {
                self.report.faults[i].back_in_loop_us = Some(b as f64 / 1_000.0);
            }
            self.event(
                Some(role),
                EventKind::BackInLoop,
                back.map_or("first answer".into(), |b| {
                    format!("{} us after going down", b / 1_000)
                }),
            );
        }
    }

    fn drain_agents(&mut self, p: &Ports<'_>) -> Result<(), RunError> {
        let mut hs = std::mem::take(&mut self.buf_human);
        p.human.drain(|f| hs.push(f))?;
        for f in hs.drain(..) {
            if let Some(v) = self.take(Role::Human, &f, |f, id| f.output(id)) {
                self.store(0, Answer::Human(v), f.header);
            }
        }
        self.buf_human = hs;
        let mut ts = std::mem::take(&mut self.buf_td3);
        p.td3.drain(|f| ts.push(f))?;
        for f in ts.drain(..) {
            if let Some(v) = self.take(Role::Td3, &f, |f, id| f.output(id)) {
                self.store(1, Answer::Td3(v), f.header);
            }
        }
        self.buf_td3 = ts;
        let mut bs = std::mem::take(&mut self.buf_blocker);
        p.blocker.drain(|f| bs.push(f))?;
        for f in bs.drain(..) {
            if let Some(v) = self.take(Role::Blocker, &f, |f, id| f.output(id)) {
                self.store(2, Answer::Blocker(v), f.header);
            }
        }
        self.buf_blocker = bs;
        Ok(())
    }

    fn send_action(
        &mut self,
        p: &Ports<'_>,
        step: u64,
        executed: u8,
        d: Option<&Decision>,
        missing: u8,
        (state, rx_ns): (&StateFrame, u64),
    ) -> Result<u64, RunError> {
        let mut h = FrameHeader::new(Role::Orchestrator, FrameKind::Action, self.run_id, step);
        h.answers_ns = state.header.sent_ns;
        h.received_ns = rx_ns;
        let release_at_ns = match (self.period_ns(), d) {
            (Some(period), Some(_)) => {
                if step == 0 {
                    self.anchor_ns = now_ns();
                }
                self.anchor_ns
                    .saturating_add(period.saturating_mul(step + 1))
            }
            _ => 0,
        };
        let f = ActionFrame {
            header: h,
            executed,
            layer: d.map_or(0, |d| d.layer as u8),
            authority: d.map_or(0, |d| d.authority as u8),
            vetoed: d.map_or(0, |d| u8::from(d.vetoed)),
            unguarded: d.map_or(0, |d| u8::from(d.unguarded)),
            scheme: self.spec.scheme.code(),
            missing,
            pad0: 0,
            release_at_ns,
        };
        if d.is_some() {
            self.last_action = Some(f);
        }
        Ok(p.action.send(f)?)
    }

    /// Take the environment's states: the one of the current step, or replay frames of a
    /// restarted environment.
    fn drain_state(&mut self, p: &Ports<'_>) -> Result<(), RunError> {
        let mut frames = std::mem::take(&mut self.buf_state);
        p.state.drain(|f| frames.push((f, now_ns())))?;
        let r = self.take_states(p, &frames);
        frames.clear();
        self.buf_state = frames;
        r
    }

    fn take_states(&mut self, p: &Ports<'_>, frames: &[(StateFrame, u64)]) -> Result<(), RunError> {
        for &(f, rx) in frames {
            let full = match f.full_state(self.run_id) {
                Ok(full) => full,
                Err(e) => {
                    self.reject(Role::Env, Reason::from(e), f.header.step);
                    continue;
                }
            };
            let k = f.header.step;
            let target = self.executed.len();
            if let Some(sent) = self.replay_sent {
                if k < target {
                    // Fast-forward: the restarted environment re-executes step k as decided.
                    if k >= sent {
                        let code = self.executed.get(k)?.ok_or_else(|| {
                            RunError::Stalled(format!("the move log has no step {k}"))
                        })?;
                        self.send_action(p, k, code, None, 0, (&f, rx))?;
                        self.replay_sent = Some(k + 1);
                        self.report.env_replayed_steps += 1;
                    }
                    continue;
                }
                if k == target {
                    self.replay_sent = None;
                    // The dead environment may have died before publishing this step (its
                    // action was decided but never executed): then there is nothing to compare.
                    let same = self
                        .last_state
                        .filter(|old| old.header.step == k)
                        .is_none_or(|old| same_state(&old, &f));
                    if !same {
                        self.report.env_resume_mismatches += 1;
                        tracing::warn!(old = ?self.last_state, new = ?f, "resumed state differs");
                    }
                    self.event(
                        Some(Role::Env),
                        EventKind::EnvResumed { same },
                        format!(
                            "at step {k}, state {} the last published",
                            if same { "equals" } else { "DIFFERS from" }
                        ),
                    );
                    if let Some(rs) = self.roles.get_mut(&Role::Env) {
                        if rs.awaiting_back {
                            rs.awaiting_back = false;
                            let down = rs.supervisor.on_back(rx);
                            if let (Some(i), Some(b)) = (rs.open_fault.take(), down) {
                                self.report.faults[i].back_in_loop_us = Some(b as f64 / 1_000.0);
                            }
                        }
                    }
                    if self.collect.is_some() {
                        // Already collecting this step: the agents' answers to the old,
                        // identical state stay valid.
                        continue;
                    }
                }
            }
            if k < self.step {
                // The history sample of a state we already used, or a duplicate.
                if k + 1 == self.step
                    && self
                        .last_state
                        .is_some_and(|s| s.header.sent_ns == f.header.sent_ns)
                {
                    continue;
                }
                self.decided_twice += 1;
                continue;
            }
            if k > self.step {
                self.report.lost_steps += k - self.step;
                self.event(
                    Some(Role::Env),
                    EventKind::StepsLost,
                    format!("state of step {k} while at step {}", self.step),
                );
                continue;
            }
            if self.collect.is_none() {
                if let Some(mut row) = self.pending.take() {
                    row.record.info = StepInfo::from_events(f.reward, f.events);
                    row.times.env_recv = f.header.received_ns;
                    row.times.next_state_sent = f.header.sent_ns;
                    self.complete(p, row)?;
                }
                if let Some(rs) = self.roles.get_mut(&Role::Env) {
                    if rs.awaiting_back && self.step == 0 {
                        rs.awaiting_back = false;
                    }
                }
                let deadline_ns = match (self.step, self.spec.paced_deadline_ns) {
                    (0, _) => rx + self.spec.startup_timeout_ms * 1_000_000,
                    (_, Some(d)) if self.period_ns().is_some() => {
                        f.header.sent_ns.saturating_add(d)
                    }
                    _ => rx + self.spec.faults.input_timeout_ms * 1_000_000,
                };
                self.last_state = Some(f);
                self.collect = Some(Collect {
                    state: f,
                    full,
                    state_rx_ns: rx,
                    deadline_ns,
                    got: [None; 3],
                    hdr: [FrameHeader::default(); 3],
                    t_in: [0; 3],
                    malformed: 0,
                    why_missing: [None, None, None],
                });
                self.stall_since = rx;
            }
        }
        Ok(())
    }

    /// Whether agent `idx` can still answer this step (a live, unstopped process).
    fn waitable(&mut self, idx: usize) -> bool {
        let role = AGENTS[idx];
        let Some(pid) = self.liveness.pid(role) else {
            return false;
        };
        let stopped = self.roles.get(&role).is_some_and(|r| r.stopped);
        !(stopped && liveness::proc_state(pid) == ProcState::Stopped)
    }

    fn finish_step(&mut self, p: &Ports<'_>) -> Result<(), RunError> {
        let Some(c) = self.collect.take() else {
            return Ok(());
        };
        let now = now_ns();
        let mut missing = 0u8;
        let mut malformed_why = 0u8;
        let mut why_all = Vec::new();
        let mut why_missing = c.why_missing.clone();
        for (i, slot) in c.got.iter().enumerate() {
            if slot.is_some() {
                continue;
            }
            missing |= 1 << i;
            let role = AGENTS[i];
            let why = match why_missing[i].take() {
                Some(w) => w,
                // A dead or stopped process is the cause even when forged frames arrived in
                // its name; a live one that sent only malformed frames is "malformed".
                None => match self.liveness.pid(role) {
                    None => "dead".to_string(),
                    Some(pid) if liveness::proc_state(pid) == ProcState::Stopped => {
                        "stopped".to_string()
                    }
                    Some(_) if c.malformed & (1 << i) != 0 => "malformed".to_string(),
                    Some(_) => "deadline".to_string(),
                },
            };
            if why == "stopped" {
                let first = self.roles.get(&role).is_some_and(|r| !r.stopped);
                if let Some(r) = self.roles.get_mut(&role) {
                    r.stopped = true;
                }
                if first {
                    if let Some(fi) = self.fault_of(role) {
                        let f = &mut self.report.faults[fi];
                        if f.detection_us.is_none() {
                            f.detection_us =
                                Some(now.saturating_sub(f.injected_ns) as f64 / 1_000.0);
                            f.how_detected = "deadline (process stopped)".into();
                        }
                    }
                    self.event(
                        Some(role),
                        EventKind::Unresponsive,
                        "missed its deadline: stopped".into(),
                    );
                }
            }
            if why == "deadline" {
                self.event(
                    Some(role),
                    EventKind::DeadlineMiss,
                    format!(
                        "no answer within {} us of the state",
                        c.deadline_ns.saturating_sub(c.state_rx_ns) / 1_000
                    ),
                );
            }
            if why == "malformed" {
                malformed_why |= 1 << i;
            } else {
                self.misses[i] += 1;
            }
            why_all.push(format!("{role}:{why}"));
        }
        if self.step == 0 && self.spec.strict_start && missing != 0 {
            let names: Vec<&str> = (0..3)
                .filter(|i| missing & (1 << i) != 0)
                .map(|i| AGENTS[i].name())
                .collect();
            return Err(RunError::Startup(format!(
                "no answer to the first state from: {} within {} ms ({}; check their command lines in the launch file and their stderr)",
                names.join(", "),
                self.spec.startup_timeout_ms,
                why_all.join(", ")
            )));
        }
        let mut inputs = StepInputs {
            human: None,
            td3: None,
            blocker: None,
        };
        for a in c.got.iter().flatten() {
            match a {
                Answer::Human(h) => inputs.human = Some(*h),
                Answer::Td3(t) => inputs.td3 = Some(*t),
                Answer::Blocker(b) => inputs.blocker = Some(*b),
            }
        }
        let t_decide = now_ns();
        let d = decide(self.spec.scheme, &self.spec.tree, &inputs);
        let decide_ns = now_ns().saturating_sub(t_decide);
        let desc = why_all.join(",");
        if missing != 0 {
            self.report.degraded_steps += 1;
            for w in &why_all {
                *self.report.degraded_by.entry(w.clone()).or_insert(0) += 1;
            }
        }
        // One event per change of what is missing (not per degraded step): the run file
        // shows when each fallback began and ended.
        if desc != self.missing_desc {
            if missing != 0 {
                let fallback = format!(
                    "missing {desc}: layer {}, authority {}{}",
                    d.layer.name(),
                    d.authority.name(),
                    if d.unguarded { ", unguarded" } else { "" }
                );
                let kind = EventKind::Fallback {
                    missing,
                    halted: d.executed.is_none(),
                    unguarded: d.unguarded,
                };
                self.event(None, kind, fallback);
            } else {
                self.event(
                    None,
                    EventKind::Recovered,
                    "every agent answered again".into(),
                );
            }
            self.missing_desc = desc;
        }
        if d.executed.is_none() {
            self.report.halted_steps += 1;
        }
        if d.unguarded {
            self.report.unguarded_steps += 1;
        }
        let code = ActionFrame::encode_move(d.executed);
        let step = self.step;
        let sent = self.send_action(p, step, code, Some(&d), missing, (&c.state, c.state_rx_ns))?;
        self.prev_action_ns = sent;
        self.last_send_ns = sent;
        self.executed.push(code);
        if step == 0 && missing == 0 {
            self.event(None, EventKind::Ready, "every role answered step 0".into());
        }
        let mut times = StepTimes {
            state_sent: c.state.header.sent_ns,
            state_in: c.state_rx_ns,
            decide_ns,
            action_sent: sent,
            ..StepTimes::default()
        };
        for i in 0..3 {
            if c.got[i].is_some() {
                times.agent_recv[i] = c.hdr[i].received_ns;
                times.agent_sent[i] = c.hdr[i].sent_ns;
                times.agent_input_sent[i] = c.hdr[i].answers_ns;
                times.agent_in[i] = c.t_in[i];
            }
        }
        if let (Some(period), true) = (self.period_ns(), step > 0) {
            times.scheduled = self.anchor_ns.saturating_add(period.saturating_mul(step));
        }
        let malformed = malformed_why;
        self.pending = Some(StepRow {
            record: StepRecord {
                step,
                state: c.full,
                inputs,
                decision: d,
                info: StepInfo::default(),
            },
            times,
            missed: missing & !malformed,
            malformed,
        });
        self.step += 1;
        self.report.steps_done = self.step;
        if let Some(e) = self.rec_err.take() {
            return Err(e.into());
        }
        Ok(())
    }

    /// A step whose next state arrived: score it, record it, publish the telemetry.
    fn complete(&mut self, p: &Ports<'_>, row: StepRow) -> Result<(), RunError> {
        let m = &mut self.report.metrics;
        m.add(&row.record.decision, &row.record.info);
        self.latency.add(&row);
        if let Some(rec) = self.rec.as_mut() {
            rec.step(row)?;
        }
        if let Some(v) = self.records.as_mut() {
            v.push(row.record);
        }
        let m = &self.report.metrics;
        let mut t = TelemetryFrame {
            header: FrameHeader::new(
                Role::Orchestrator,
                FrameKind::Telemetry,
                self.run_id,
                row.record.step,
            ),
            visible: m.visible,
            invisible: m.invisible,
            fails: m.fails,
            blocks: m.blocks,
            closer: m.closer,
            halts: m.halts,
            reward: m.reward,
            e2e_ns: row.times.env_recv.saturating_sub(row.times.state_sent),
            misses: self.misses.map(|m| u32::try_from(m).unwrap_or(u32::MAX)),
            pad0: 0,
        };
        t.header.answers_ns = row.times.state_sent;
        p.telemetry.send(t)?;
        Ok(())
    }

    fn period_ns(&self) -> Option<u64> {
        self.spec
            .rate_hz
            .filter(|hz| hz.is_finite() && *hz > 0.0)
            .map(|hz| (1e9 / hz).round() as u64)
    }
}

/// Whether two state frames describe the same world (timestamps aside).
fn same_state(a: &StateFrame, b: &StateFrame) -> bool {
    a.header.step == b.header.step
        && (a.player_x, a.player_y, a.target_x, a.target_y, a.size)
            == (b.player_x, b.player_y, b.target_x, b.target_y, b.size)
        && (a.has_invisible, a.invisible_x, a.invisible_y)
            == (b.has_invisible, b.invisible_x, b.invisible_y)
        && a.episode == b.episode
        && a.events == b.events
        && a.reward.to_bits() == b.reward.to_bits()
}

impl Core {
    fn new(spec: RunSpec) -> Core {
        let mut roles = BTreeMap::new();
        for r in [Role::Env, Role::Human, Role::Td3, Role::Blocker] {
            roles.insert(
                r,
                RoleState {
                    supervisor: Supervisor::new(spec.faults.role(r)),
                    restart_at: None,
                    gave_up: false,
                    stopped: false,
                    open_fault: None,
                    awaiting_back: false,
                    resumed_ns: None,
                },
            );
        }
        let t0 = now_ns();
        let report = RunReport {
            run: spec.run.to_string(),
            scheme: spec.scheme.name().into(),
            steps_requested: spec.steps,
            ..RunReport::default()
        };
        Core {
            run_id: spec.run.run_id(),
            t0,
            liveness: Liveness::new(),
            roles,
            report,
            step: 0,
            collect: None,
            // One byte per step, reserved up front (no reallocation in the loop of a normal run).
            executed: MoveLog::new(),
            prev_action_ns: t0,
            last_state: None,
            replay_sent: None,
            decided_twice: 0,
            pid_event: false,
            next_health_ns: 0,
            pending_cont: Vec::new(),
            stall_since: t0,
            rebuild: false,
            pending: None,
            rec: None,
            rec_err: None,
            latency: Latency::new(),
            records: None,
            misses: [0; 3],
            malformed: [0; 3],
            late: [0; 3],
            anchor_ns: t0,
            interrupted: false,
            buf_state: Vec::with_capacity(16),
            buf_human: Vec::with_capacity(16),
            buf_td3: Vec::with_capacity(16),
            buf_blocker: Vec::with_capacity(16),
            injected_for: None,
            last_action: None,
            resends: 0,
            last_send_ns: t0,
            missing_desc: String::new(),
            all_connected_ns: None,
            spec,
        }
    }

    /// How long a live environment may stay silent: start-up at step 0.
    fn env_timeout_ns(&self) -> u64 {
        let ms = if self.step == 0 {
            self.spec.startup_timeout_ms.max(self.spec.env_timeout_ms)
        } else {
            self.spec.env_timeout_ms
        };
        ms.saturating_mul(1_000_000)
    }

    fn env_up(&self) -> bool {
        self.liveness.is_watched(Role::Env)
    }

    /// Everything that can be done without blocking; says how long to sleep.
    fn tick(&mut self, p: &Ports<'_>) -> Result<Tick, RunError> {
        if self.pid_event {
            self.pid_event = false;
            self.handle_deaths()?;
        }
        let now = now_ns();
        self.due_restarts(now)?;
        if now >= self.next_health_ns {
            self.health_check(now)?;
        }
        if let Some(ctl) = p.control {
            for req in ctl.poll()? {
                let role = req.role;
                let cmd = req.command.display();
                self.swap(req)?;
                ctl.reply(&format!("{role} replaced by {cmd} at step {}", self.step))?;
            }
        }
        if self.rebuild {
            self.rebuild = false;
            return Ok(Tick::Rebuild);
        }
        self.drain_state(p)?;
        if self.step >= self.spec.steps {
            // The state after the last action proves the environment executed it.
            if self
                .last_state
                .is_some_and(|s| s.header.step == self.spec.steps)
                || !self.env_up()
            {
                return Ok(Tick::Done);
            }
            if let Some(c) = self.collect.take() {
                self.last_state = Some(c.state);
                return Ok(Tick::Done);
            }
            return Ok(Tick::Wait(self.stall_since + self.env_timeout_ns()));
        }
        if self.collect.is_none() {
            let env_down = !self.env_up();
            // Paced: the environment holds the next state until the action's release time, so
            // its silence only counts from then.
            let sent_base = self
                .last_send_ns
                .max(self.last_action.map_or(0, |a| a.release_at_ns));
            self.stall_since = self.stall_since.max(sent_base);
            if now.saturating_sub(self.stall_since) > self.env_timeout_ns() && !env_down {
                let msg = format!(
                    "no state for step {} from a live environment within {} ms (action subscribers {}, state publishers {}, resends {})",
                    self.step, self.env_timeout_ns() / 1_000_000, p.action.subscribers(), p.state.publishers(), self.resends
                );
                return Err(if self.step == 0 {
                    RunError::Startup(msg)
                } else {
                    RunError::Stalled(msg)
                });
            }
            if !env_down && self.replay_sent.is_none() {
                if let Some(a) = self.last_action {
                    if now.saturating_sub(sent_base) > RESEND_NS {
                        self.resends += 1;
                        tracing::debug!(step = self.step, "re-sending the action");
                        self.last_send_ns = p.action.send(a)?;
                    }
                }
            }
            let gave_up = self.roles.get(&Role::Env).is_some_and(|r| r.gave_up);
            if env_down && gave_up {
                return Err(RunError::Stalled(
                    "the environment is gone and its restart policy gives up".into(),
                ));
            }
            let mut until = self.stall_since + self.env_timeout_ns();
            if let Some(t) = self.roles.get(&Role::Env).and_then(|r| r.restart_at) {
                until = until.min(t);
            }
            // Before the first action (start-up) there is nothing to re-send: a resend time
            // computed from `sent_base` = 0 lies in the past and made this loop spin.
            let resend_at = match self.last_action {
                Some(_) => sent_base + RESEND_NS + 1,
                None => u64::MAX,
            };
            return Ok(Tick::Wait(until.min(self.next_health_ns).min(resend_at)));
        }
        if self.injected_for != Some(self.step) {
            self.injected_for = Some(self.step);
            self.inject(now);
            // Faults are signals: a SIGKILLed process is seen by its pidfd on the next wait.
        }
        self.drain_agents(p)?;
        let now = now_ns();
        let deadline = self.collect.as_ref().map_or(now, |c| c.deadline_ns);
        let mut waiting = false;
        let mut all_answered = true;
        for i in 0..3 {
            let answered = self.collect.as_ref().is_some_and(|c| c.got[i].is_some());
            all_answered &= answered;
            if !answered && self.waitable(i) {
                waiting = true;
            }
        }
        let mut deadline = deadline;
        if self.step == 0 && !self.spec.strict_start {
            let connected = [
                p.human.publishers() > 0,
                p.td3.publishers() > 0,
                p.blocker.publishers() > 0,
            ];
            // Start-up: once every agent's publisher is there, the agents are in their loops;
            // from then on the normal input timeout applies. (iceoryx2 0.10 can drop the first
            // sample of a publisher created after its subscriber, eclipse-iceoryx/iceoryx2#923:
            // such a step is counted degraded instead of stalling the start.)
            let all = (0..3).all(|i| connected[i] || !self.waitable(i));
            if all {
                let t = *self.all_connected_ns.get_or_insert(now);
                deadline = deadline.min(t + self.spec.faults.input_timeout_ms * 1_000_000);
            }
        }
        if !waiting || now >= deadline {
            if !all_answered {
                // Name a death that happened since the last wake-up as such.
                self.handle_deaths()?;
            }
            self.finish_step(p)?;
            return Ok(Tick::Wait(now));
        }
        let mut until = deadline.min(self.next_health_ns);
        for r in self.roles.values() {
            if let Some(t) = r.restart_at {
                until = until.min(t);
            }
        }
        Ok(Tick::Wait(until))
    }

    fn close(&mut self) {
        let killed = self.liveness.shutdown(std::time::Duration::from_secs(2));
        for r in killed {
            self.event(
                Some(r),
                EventKind::Killed,
                "did not exit within 2 s of SIGTERM".into(),
            );
        }
        self.report.duplicated_steps = self.decided_twice;
        self.report.action_resends = self.resends;
        let done = self.report.steps_done;
        if done < self.spec.steps && !self.interrupted {
            self.report.lost_steps += self.spec.steps - done;
        }
        self.report.elapsed_s = now_ns().saturating_sub(self.t0) as f64 / 1e9;
    }
}

/// What [`run_full`] produced besides the fault report.
pub struct RunOutput {
    pub report: RunReport,
    /// Per-stage latency of every completed step (step 0 excluded).
    pub latency: Latency,
    /// The run file's summary entry.
    pub summary: RunSummary,
    /// Every completed step, when asked for (`keep_records`).
    pub records: Vec<StepRecord>,
    /// The finished run file, when recording.
    pub run_file: Option<PathBuf>,
    pub interrupted: bool,
}

/// Run the spec to completion. The orchestrator survives every fault of its roles; an error
/// here means the run could not continue at all (e.g. the environment stayed down).
pub fn run(spec: RunSpec) -> Result<RunReport, RunError> {
    run_full(spec, None, false).map(|o| o.report)
}

/// [`run`], streaming every step and event into `rec` (finished with the summary when the run
/// ends; left as `<path>.partial` when it fails) and, with `keep_records`, returning every
/// step's [`StepRecord`] (the in-process evaluator's records, for comparison).
pub fn run_full(
    spec: RunSpec,
    rec: Option<Recorder>,
    keep_records: bool,
) -> Result<RunOutput, RunError> {
    ipc::init();
    crate::rt_priority::lower_self();
    let run = spec.run.clone();
    let node = ipc::open_node(&run, Role::Orchestrator)?;
    let state = Receiver::<StateFrame>::open(&node, &run, &services::STATE)?;
    let human = Receiver::<HumanFrame>::open(&node, &run, &services::HUMAN)?;
    let td3 = Receiver::<Td3Frame>::open(&node, &run, &services::TD3)?;
    let blocker = Receiver::<BlockerFrame>::open(&node, &run, &services::BLOCKER)?;
    let action = Sender::<ActionFrame>::open(&node, &run, &services::ACTION)?;
    let telemetry = Sender::<TelemetryFrame>::open(&node, &run, &services::TELEMETRY)?;
    // The one service the orchestrator has no port on: create it before any role races for it.
    let _observation = ipc::channel::hold::<copilot_shared::frames::ObservationFrame>(
        &node,
        &run,
        &services::OBSERVATION,
    )?;
    let control = if spec.control {
        Some(crate::control::ControlServer::open(&node, &run)?)
    } else {
        None
    };
    let ports = Ports {
        state: &state,
        human: &human,
        td3: &td3,
        blocker: &blocker,
        action: &action,
        telemetry: &telemetry,
        control: control.as_ref(),
    };
    let steps = spec.steps;
    let mut core = Core::new(spec);
    core.rec = rec;
    if keep_records {
        core.records = Some(Vec::with_capacity(
            usize::try_from(steps).unwrap_or(0).min(1 << 24),
        ));
    }
    let roles: Vec<Role> = core.spec.commands.keys().copied().collect();
    let started = (|| {
        for r in roles {
            core.spawn(r)?;
        }
        core.event(
            None,
            EventKind::Started,
            format!("scheme {}", core.spec.scheme),
        );
        run_epochs(&mut core, &ports)
    })();
    core.close();
    drop(control);
    drop((state, human, td3, blocker, action, telemetry));
    drop(node);
    // Our own children are gone: remove whatever a SIGKILLed one left behind.
    if let Err(e) = liveness::cleanup_dead_nodes(&run) {
        tracing::warn!(error = %e, "final cleanup of dead nodes");
    }
    let summary = core.summary();
    if let Err(e) = started {
        if let Some(rec) = core.rec.take() {
            core.event(None, EventKind::Interrupted, format!("the run failed: {e}"));
            match rec.abandon() {
                Ok(p) => tracing::warn!(file = %p.display(), "the unfinished run file is kept"),
                Err(w) => tracing::warn!(error = %w, "writing the unfinished run file"),
            }
        }
        return Err(e);
    }
    let kind = if core.interrupted {
        EventKind::Interrupted
    } else {
        EventKind::Finished
    };
    core.event(None, kind, format!("{} steps", summary.steps_run));
    let run_file = match core.rec.take() {
        Some(rec) => Some(rec.finish(summary)?),
        None => None,
    };
    if let Some(e) = core.rec_err.take() {
        return Err(e.into());
    }
    core.report.orchestrator_survived = true;
    Ok(RunOutput {
        interrupted: core.interrupted,
        report: core.report,
        latency: core.latency,
        summary,
        records: core.records.unwrap_or_default(),
        run_file,
    })
}

impl Core {
    fn summary(&self) -> RunSummary {
        let r = &self.report;
        let restarts = [Role::Env, Role::Human, Role::Td3, Role::Blocker]
            .map(|role| r.restarts.get(role.name()).copied().unwrap_or(0));
        RunSummary {
            steps_run: r.metrics.steps,
            metrics: r.metrics,
            misses: self.misses,
            malformed: self.malformed,
            late: self.late,
            interrupted: self.interrupted,
            degraded_steps: r.degraded_steps,
            lost_steps: r.lost_steps,
            duplicated_steps: r.duplicated_steps,
            restarts,
        }
    }
}

fn run_epochs(core: &mut Core, p: &Ports<'_>) -> Result<(), RunError> {
    loop {
        if ipc::signals::shutdown_requested() {
            core.interrupted = true;
            core.event(None, EventKind::Interrupted, "SIGINT/SIGTERM".into());
            return Ok(());
        }
        let fds: Vec<(Role, PidFd)> = core.liveness.wait_fds()?;
        let ws = wait::waitset()?;
        let attach = |l| {
            ws.attach_notification(l)
                .map_err(|e| IpcError::Frame(format!("attaching to the WaitSet: {e:?}")))
        };
        let listeners = [
            p.state.listener(),
            p.human.listener(),
            p.td3.listener(),
            p.blocker.listener(),
        ];
        let mut lguards = Vec::new();
        for l in listeners {
            lguards.push((attach(l)?, l));
        }
        let cguard = match p.control {
            Some(c) => Some((attach(c.listener())?, c.listener())),
            None => None,
        };
        let mut pguards = Vec::new();
        for (_, fd) in &fds {
            pguards.push(
                ws.attach_notification(fd)
                    .map_err(|e| IpcError::Frame(format!("attaching a pidfd: {e:?}")))?,
            );
        }
        // Deaths between `wait_fds` and the attachment are caught by the first tick.
        core.pid_event = true;
        let mut progress = (u64::MAX, false);
        let mut spin_from = 0u64;
        let mut last_pass = 0u64;
        let mut repeated_until: Option<u64> = None;
        let mut warned_repeat = false;
        loop {
            if ipc::signals::shutdown_requested() {
                break;
            }
            let until = match core.tick(p)? {
                Tick::Done => return Ok(()),
                Tick::Rebuild => break,
                Tick::Wait(t) => t,
            };
            let now = now_ns();
            // `tick` handles a deadline that passed and returns the next one, so a passed
            // deadline normally comes back once. The same passed deadline again means there is
            // nothing to do before an event: wait for one (briefly) instead of spinning on
            // `tick` (a past resend deadline at start-up once burned a core that way).
            let passed = until <= now;
            if passed {
                if repeated_until != Some(until) {
                    repeated_until = Some(until);
                    continue;
                }
                if !warned_repeat {
                    warned_repeat = true;
                    tracing::debug!(
                        until,
                        now,
                        step = core.step,
                        "tick keeps returning a passed deadline"
                    );
                }
            }
            let at = (core.step, core.collect.is_some());
            if at != progress {
                progress = at;
                spin_from = now;
            }
            let spinning = match core.spec.wait {
                WaitStrategy::Event => false,
                WaitStrategy::Spin => true,
                WaitStrategy::Hybrid { spin_ns } => now.saturating_sub(spin_from) < spin_ns,
            };
            // Spinning polls the subscribers in `tick`; a zero-length pass over the WaitSet now
            // and then consumes the listeners' notifications and sees the pidfds.
            let slice = if passed {
                wait::MIN_SLICE_NS
            } else if !spinning {
                (until - now).min(wait::MAX_SLICE_NS)
            } else if now.saturating_sub(last_pass) >= SPIN_PASS_NS {
                last_pass = now;
                0
            } else {
                std::hint::spin_loop();
                continue;
            };
            let mut pid = false;
            let mut err = None;
            let r = ws.wait_and_process_once_with_timeout(
                |id| {
                    for (g, l) in lguards.iter().chain(cguard.iter()) {
                        if id.has_event_from(g) {
                            if let Err(e) = l.try_wait(|_| {}) {
                                err = Some(e);
                            }
                        }
                    }
                    if pguards.iter().any(|g| id.has_event_from(g)) {
                        pid = true;
                    }
                    CallbackProgression::Continue
                },
                std::time::Duration::from_nanos(slice),
            );
            if let Some(e) = err {
                return Err(IpcError::Frame(format!("consuming events: {e:?}")).into());
            }
            match r {
                Ok(WaitSetRunResult::TerminationRequest) => break,
                Ok(_) => {}
                Err(e) => return Err(IpcError::Frame(format!("waiting: {e:?}")).into()),
            }
            if pid {
                core.pid_event = true;
                // A dead process's pidfd stays readable: handle it now, then re-attach.
                core.handle_deaths()?;
                core.rebuild = true;
            }
        }
    }
}
