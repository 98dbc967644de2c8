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
//! environment is fast-forwarded to the current step by re-sending the run's executed actions
//! (the environment is deterministic given its seed), and the state it reaches is compared with
//! the last state the dead one published, so no step is lost or executed twice.

use crate::fault_config::FaultConfig;
use crate::liveness::{self, Death, Liveness, PidFd, ProcState};
use crate::move_log::{MoveLog, MoveLogError};
use crate::pacing::{self, AnswerWait, RESEND_NS};
use crate::supervisor::{Supervisor, Verdict};
use copilot_core::decision_tree::{Decision, StepInputs, TreeConfig};
use copilot_core::evaluator::StepRecord;
use copilot_core::kernel::{Answering, Kernel};
use copilot_core::metrics::Metrics;
use copilot_core::scheme::Scheme;
use copilot_env::StepInfo;
use copilot_ipc::{self as ipc, now_ns, wait, IpcError, Receiver, Sender, WaitStrategy};
use copilot_protocol::agent::{BlockerOutput, HumanOutput, MachineOutput};
use copilot_protocol::frames::{
    ActionFrame, BlockerFrame, Frame, FrameError, FrameHeader, HumanFrame, Role, SnapshotFrame,
    StateFrame, Td3Frame, TelemetryFrame,
};
use copilot_protocol::geometry::FullState;
use copilot_protocol::services::{self, RunName};
use copilot_protocol::snapshot::{EnvSnapshot, ResumeFile};
use copilot_protocol::validate::{check_timing, Expect, Reason, Timing};
use copilot_runfile::latency::Latency;
use copilot_runfile::recorder::{
    EventKind, Recorder, RecorderError, RunEvent, RunSummary, StepRow, StepTimes,
};
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::PathBuf;

use thiserror::Error;

mod faults;
mod intake;
mod processes;
mod spec;
mod step;
mod tick;
mod waiting;

pub use spec::*;

const AGENTS: [Role; 3] = Role::AGENTS;
/// Spinning: how often the WaitSet is looked at (notifications, pidfds).
const SPIN_PASS_NS: u64 = 200_000;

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
    /// The human's `source_ns` (its EEG source's state -> block time; 0 without a source).
    human_source_ns: u32,
    /// Bit `i`: a frame of agent `i` answering this step was rejected.
    malformed: u8,
    /// The deadline was moved on to wait for a role (restart-and-wait).
    held: bool,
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
    /// When its current process was started (a restarted role gets the start-up time to answer).
    spawned_ns: u64,
}

/// Everything the loop owns besides the iceoryx2 ports, by concern.
struct Core {
    spec: RunSpec,
    run_id: u64,
    /// Monotonic start of the run.
    t0: u64,
    /// The step being collected.
    step: u64,
    collect: Option<Collect>,
    /// The WaitSet must be rebuilt (a role's ports or pidfd changed).
    rebuild: bool,
    procs: Processes,
    resume: EnvResume,
    pacing: Pacing,
    ledger: Ledger,
    sinks: Sinks,
    bufs: Buffers,
}

/// The role processes and their supervision.
struct Processes {
    liveness: Liveness,
    roles: BTreeMap<Role, RoleState>,
    /// A pidfd fired: look for deaths before waiting again.
    pid_event: bool,
    next_health_ns: u64,
    /// Stopped roles to continue.
    pending_cont: Vec<faults::Continue>,
    all_connected_ns: Option<u64>,
    /// Faults of this step have been injected.
    injected_for: Option<u64>,
}

/// What resuming a restarted environment needs.
struct EnvResume {
    /// Executed move code of every decided step (re-sent to fast-forward a restarted environment).
    executed: MoveLog,
    /// The last state each step index was published with by the current environment (for the
    /// resume check).
    last_state: Option<StateFrame>,
    /// A restarted environment is being fast-forwarded: re-send the actions below this step.
    forward_sent: Option<u64>,
    /// Since when the environment has not answered.
    stall_since: u64,
    /// The environment's last snapshot: a restarted environment resumes from it.
    snapshot: Option<EnvSnapshot>,
}

/// Step timing: the paced schedule and the resends of an unanswered action.
struct Pacing {
    /// Paced: the monotonic time of step 0's decision; step `s` is scheduled `s` periods later.
    anchor_ns: u64,
    /// The last decided action, re-sent while the environment does not answer it.
    last_action: Option<ActionFrame>,
    last_send_ns: u64,
    resends: u64,
    prev_action_ns: u64,
}

/// The run's counters: one place, read by the report, the run file's summary and telemetry.
struct Ledger {
    report: RunReport,
    misses: [u64; 3],
    malformed: [u64; 3],
    late: [u64; 3],
    decided_twice: u64,
    /// What was missing at the previous step (`role:why,...`; empty: nothing).
    missing_desc: String,
    interrupted: bool,
}

/// Where completed steps go: the run file, the latency histograms, the kept records.
struct Sinks {
    /// The previous step, completed (reward, events, timestamps) by the next state.
    pending: Option<StepRow>,
    rec: Option<Recorder>,
    rec_err: Option<RecorderError>,
    latency: Latency,
    records: Option<Vec<StepRecord>>,
}

/// Reused receive buffers (no allocation per step).
struct Buffers {
    state: Vec<(StateFrame, u64)>,
    human: Vec<HumanFrame>,
    td3: Vec<Td3Frame>,
    blocker: Vec<BlockerFrame>,
}

struct Ports<'a> {
    state: &'a Receiver<StateFrame>,
    snapshot: &'a Receiver<SnapshotFrame>,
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
        if let Some(rec) = self.sinks.rec.as_mut() {
            let e = RunEvent {
                t_ns: now,
                step: self.step,
                role,
                kind,
                detail: detail.clone(),
            };
            if let Err(e) = rec.event(e) {
                self.sinks.rec_err.get_or_insert(e);
            }
        }
        self.ledger.report.events.push(Event {
            t_ns: now.saturating_sub(self.t0),
            step: self.step,
            role,
            kind: name,
            detail,
        });
    }
}

impl Core {
    fn new(spec: RunSpec) -> Core {
        let mut roles = BTreeMap::new();
        for r in Role::PROCESSES {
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
                    spawned_ns: 0,
                },
            );
        }
        let t0 = now_ns();
        let report = RunReport {
            run: spec.run.to_string(),
            scheme: spec.scheme.name().into(),
            steps_requested: spec.steps,
            time_bound_ms: spec.timing.max_wall_ms,
            ..RunReport::default()
        };
        Core {
            run_id: spec.run.run_id(),
            t0,
            step: 0,
            collect: None,
            rebuild: false,
            procs: Processes {
                liveness: Liveness::new(),
                roles,
                pid_event: false,
                next_health_ns: 0,
                pending_cont: Vec::new(),
                all_connected_ns: None,
                injected_for: None,
            },
            resume: EnvResume {
                executed: MoveLog::new(),
                last_state: None,
                forward_sent: None,
                stall_since: t0,
                snapshot: None,
            },
            pacing: Pacing {
                anchor_ns: t0,
                last_action: None,
                last_send_ns: t0,
                resends: 0,
                prev_action_ns: t0,
            },
            ledger: Ledger {
                report,
                misses: [0; 3],
                malformed: [0; 3],
                late: [0; 3],
                decided_twice: 0,
                missing_desc: String::new(),
                interrupted: false,
            },
            sinks: Sinks {
                pending: None,
                rec: None,
                rec_err: None,
                latency: Latency::new(),
                records: None,
            },
            bufs: Buffers {
                state: Vec::with_capacity(16),
                human: Vec::with_capacity(16),
                td3: Vec::with_capacity(16),
                blocker: Vec::with_capacity(16),
            },
            spec,
        }
    }

    fn close(&mut self) {
        let killed = self
            .procs
            .liveness
            .shutdown(std::time::Duration::from_secs(2));
        for r in killed {
            self.event(
                Some(r),
                EventKind::Killed,
                "did not exit within 2 s of SIGTERM".into(),
            );
        }
        self.ledger.report.recovery.duplicated_steps = self.ledger.decided_twice;
        self.ledger.report.recovery.action_resends = self.pacing.resends;
        let done = self.ledger.report.steps_done;
        if done < self.spec.steps && !self.ledger.interrupted {
            self.ledger.report.recovery.lost_steps += self.spec.steps - done;
        }
        self.ledger.report.elapsed_s = now_ns().saturating_sub(self.t0) as f64 / 1e9;
        let _ = std::fs::remove_file(self.resume_path());
    }

    /// Where a restarted environment's resume file is written.
    fn resume_path(&self) -> PathBuf {
        std::env::temp_dir().join(format!("copilot-resume-{}.envs", self.spec.run))
    }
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
    // What killed runs left (their dead nodes' shared memory), whichever run they were.
    match ipc::nodes::cleanup_dead("copilot/") {
        Ok(0) => {}
        Ok(n) => tracing::info!(n, "removed the resources of dead nodes of earlier runs"),
        Err(e) => tracing::warn!(error = %e, "cleaning up dead nodes of earlier runs"),
    }
    let run = spec.run.clone();
    let node = ipc::open_node(&run, Role::Orchestrator)?;
    let state = Receiver::<StateFrame>::open(&node, &run, &services::STATE)?;
    let snapshot = Receiver::<SnapshotFrame>::open(&node, &run, &services::ENV_SNAPSHOT)?;
    let human = Receiver::<HumanFrame>::open(&node, &run, &services::HUMAN)?;
    let td3 = Receiver::<Td3Frame>::open(&node, &run, &services::TD3)?;
    let blocker = Receiver::<BlockerFrame>::open(&node, &run, &services::BLOCKER)?;
    let action = Sender::<ActionFrame>::open(&node, &run, &services::ACTION)?;
    let telemetry = Sender::<TelemetryFrame>::open(&node, &run, &services::TELEMETRY)?;
    // The one service the orchestrator has no port on: create it before any role races for it.
    let _observation = ipc::channel::hold::<copilot_protocol::frames::ObservationFrame>(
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
        snapshot: &snapshot,
        human: &human,
        td3: &td3,
        blocker: &blocker,
        action: &action,
        telemetry: &telemetry,
        control: control.as_ref(),
    };
    let steps = spec.steps;
    let mut core = Core::new(spec);
    core.sinks.rec = rec;
    if keep_records {
        core.sinks.records = Some(Vec::with_capacity(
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
    drop((state, snapshot, human, td3, blocker, action, telemetry));
    drop(node);
    // Our own children are gone: remove whatever a SIGKILLed one left behind.
    if let Err(e) = liveness::cleanup_dead_nodes(&run) {
        tracing::warn!(error = %e, "final cleanup of dead nodes");
    }
    let summary = core.summary();
    if let Err(e) = started {
        if let Some(rec) = core.sinks.rec.take() {
            core.event(None, EventKind::Interrupted, format!("the run failed: {e}"));
            match rec.abandon() {
                Ok(p) => tracing::warn!(file = %p.display(), "the unfinished run file is kept"),
                Err(w) => tracing::warn!(error = %w, "writing the unfinished run file"),
            }
        }
        return Err(e);
    }
    let kind = if core.ledger.interrupted {
        EventKind::Interrupted
    } else {
        EventKind::Finished
    };
    core.event(None, kind, format!("{} steps", summary.steps_run));
    let run_file = match core.sinks.rec.take() {
        Some(rec) => Some(rec.finish(summary)?),
        None => None,
    };
    if let Some(e) = core.sinks.rec_err.take() {
        return Err(e.into());
    }
    core.ledger.report.orchestrator_survived = true;
    Ok(RunOutput {
        interrupted: core.ledger.interrupted,
        report: core.ledger.report,
        latency: core.sinks.latency,
        summary,
        records: core.sinks.records.unwrap_or_default(),
        run_file,
    })
}

impl Core {
    fn summary(&self) -> RunSummary {
        let r = &self.ledger.report;
        let restarts = [Role::Env, Role::Human, Role::Td3, Role::Blocker]
            .map(|role| r.recovery.restarts.get(role.name()).copied().unwrap_or(0));
        RunSummary {
            steps_run: r.metrics.steps,
            metrics: r.metrics,
            misses: self.ledger.misses,
            malformed: self.ledger.malformed,
            late: self.ledger.late,
            interrupted: self.ledger.interrupted,
            degraded_steps: r.inputs.degraded_steps,
            lost_steps: r.recovery.lost_steps,
            duplicated_steps: r.recovery.duplicated_steps,
            restarts,
        }
    }
}

fn run_epochs(core: &mut Core, p: &Ports<'_>) -> Result<(), RunError> {
    loop {
        if ipc::signals::shutdown_requested() {
            core.ledger.interrupted = true;
            core.event(None, EventKind::Interrupted, "SIGINT/SIGTERM".into());
            return Ok(());
        }
        let fds: Vec<(Role, PidFd)> = core.procs.liveness.wait_fds()?;
        let ws = wait::waitset()?;
        let attach = |l| {
            ws.attach_notification(l)
                .map_err(|e| IpcError::iox("attaching to the WaitSet", e))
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
                    .map_err(|e| IpcError::iox("attaching a pidfd", e))?,
            );
        }
        // Deaths between `wait_fds` and the attachment are caught by the first tick.
        core.procs.pid_event = true;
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
            let spinning = match core.spec.timing.wait {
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
                return Err(IpcError::iox("consuming events", e).into());
            }
            match r {
                Ok(WaitSetRunResult::TerminationRequest) => break,
                Ok(_) => {}
                Err(e) => return Err(IpcError::iox("waiting on the WaitSet", e).into()),
            }
            if pid {
                core.procs.pid_event = true;
                // A dead process's pidfd stays readable: handle it now, then re-attach.
                core.handle_deaths()?;
                core.rebuild = true;
            }
        }
    }
}
