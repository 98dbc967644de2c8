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

use crate::liveness::{self, PidFd};
use copilot_ipc::{self as ipc, now_ns, wait, IpcError, Origin, Receiver, Sender, WaitStrategy};
use copilot_protocol::agent::{BlockerOutput, HumanOutput, MachineOutput};
use copilot_protocol::frames::{
    ActionFrame, BlockerFrame, FrameHeader, HumanFrame, ObservationFrame, Role, SnapshotFrame,
    StateFrame, Td3Frame, TelemetryFrame,
};
use copilot_protocol::geometry::FullState;
use copilot_protocol::services::{self, RunName};
use copilot_runfile::recorder::{EventKind, Recorder, RunEvent, RunSummary};
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use std::path::PathBuf;

mod faults;
mod intake;
mod ledger;
mod pace;
mod processes;
mod rejection;
mod resume;
mod silence;
mod sinks;
mod spec;
mod step;
mod supervision;
mod tick;
mod waiting;

pub use intake::answer_timing;
use ledger::Ledger;
use pace::Pacing;
use processes::Processes;
use resume::EnvResume;
pub use silence::RESTARTS_PER_STEP;
use sinks::Sinks;
pub use spec::{
    default_commands, Fault, FaultKind, FaultRecord, InputCounts, Lateness, NamedEvent, Recovery,
    RoleCommand, RunError, RunOutput, RunReport, RunSpec, RunTiming, SwapRequest,
};

const AGENTS: [Role; 3] = Role::AGENTS;
/// Spinning: how often the WaitSet is looked at (notifications, pidfds).
const SPIN_PASS_NS: u64 = 200_000;

#[derive(Clone, Copy)]
enum Answer {
    Human(HumanOutput),
    Td3(MachineOutput),
    Blocker(BlockerOutput),
}

/// The step being collected: its state and the answers taken so far.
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
    /// Bit `i`: agent `i`'s own answer to this step was rejected (its process, this run, this
    /// step: rejection.rs); a rejected frame of anyone else sets nothing.
    malformed: u8,
    /// The deadline was moved on to wait for a role (restart-and-wait).
    held: bool,
    /// Bit `i`: agent `i` is no longer waited for at this step (restarted too often here).
    given_up: u8,
}

/// The step loop: everything it owns besides the iceoryx2 ports, by concern. Each part keeps
/// its own state and rules; the loop reads the clock, moves frames between the ports and the
/// parts, and says what happened (its events).
struct StepLoop {
    spec: RunSpec,
    run_id: u64,
    /// Monotonic start of the run.
    t0: u64,
    /// The step being collected.
    step: u64,
    collect: Option<Collect>,
    /// When the last step's outcome came (the run waits briefly for faults' exits).
    end_from: Option<u64>,
    /// The WaitSet must be rebuilt (a role's ports or pidfd changed).
    rebuild: bool,
    procs: Processes,
    resume: EnvResume,
    pacing: Pacing,
    ledger: Ledger,
    sinks: Sinks,
    bufs: Buffers,
    /// The process behind each publisher a rejected frame came from.
    senders: rejection::Senders,
    /// Rejections not yet written as events.
    rejections: rejection::Pending,
}

/// Reused receive buffers (no allocation per step).
struct Buffers {
    state: Vec<(StateFrame, u64, Origin)>,
    human: Vec<(HumanFrame, Origin)>,
    td3: Vec<(Td3Frame, Origin)>,
    blocker: Vec<(BlockerFrame, Origin)>,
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

impl StepLoop {
    fn new(spec: RunSpec, rec: Option<Recorder>, keep_records: bool) -> StepLoop {
        let t0 = now_ns();
        let report = RunReport {
            run: spec.run.to_string(),
            scheme: spec.scheme.name().into(),
            steps_requested: spec.steps,
            time_bound_ms: spec.timing.max_wall_ms,
            ..RunReport::default()
        };
        StepLoop {
            run_id: spec.run.run_id(),
            t0,
            step: 0,
            collect: None,
            end_from: None,
            rebuild: false,
            procs: Processes::new(&spec.faults),
            resume: EnvResume::new(t0),
            pacing: Pacing::new(spec.timing.paced, t0),
            ledger: Ledger::new(report),
            sinks: Sinks::new(rec, keep_records, spec.steps),
            bufs: Buffers {
                state: Vec::with_capacity(16),
                human: Vec::with_capacity(16),
                td3: Vec::with_capacity(16),
                blocker: Vec::with_capacity(16),
            },
            senders: rejection::Senders::default(),
            rejections: rejection::Pending::default(),
            spec,
        }
    }

    /// Something happened: logged, written to the run file, kept in the report.
    fn event(&mut self, role: Option<Role>, kind: EventKind, detail: String) {
        let now = now_ns();
        let name = kind.name();
        match role {
            Some(r) => {
                tracing::info!(step = self.step, role = %r, kind = name, %detail, "run event")
            }
            None => tracing::info!(step = self.step, kind = name, %detail, "run event"),
        }
        let e = RunEvent {
            t_ns: now,
            step: self.step,
            role,
            kind,
            detail,
        };
        self.sinks.event(&e);
        self.ledger.event(e);
    }

    /// The period of a paced run (`None`: lockstep).
    fn period_ns(&self) -> Option<u64> {
        self.pacing.period_ns()
    }

    fn close(&mut self) {
        self.flush_rejections();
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
        let elapsed = now_ns().saturating_sub(self.t0);
        self.ledger
            .close(self.spec.steps, self.pacing.resends(), elapsed);
        if let Some(period) = self.pacing.period_ns() {
            let c = self.pacing.late_counts();
            self.ledger.lateness(Lateness {
                policy: self.pacing.late_policy().name().into(),
                period_ns: period,
                late_after_ns: crate::pacing::late_after_ns(period),
                late_steps: c.late_steps,
                worst_late_ns: c.worst_late_ns,
                periods_skipped: c.periods_skipped,
                reanchors: c.reanchors,
            });
        }
        let _ = std::fs::remove_file(self.resume_path());
    }

    /// Where a restarted environment's resume file is written.
    fn resume_path(&self) -> PathBuf {
        std::env::temp_dir().join(format!("copilot-resume-{}.envs", self.spec.run))
    }

    fn summary(&self) -> RunSummary {
        self.ledger.summary()
    }
}

/// Take the run name: open the orchestrator's node `copilot/<run>/orchestrator`, then refuse
/// ([`RunError::InUse`], with the owner's pid) when another process's orchestrator has one. The
/// node comes first so that two runs started together see each other (both then refuse; neither
/// touches the other's services or run file). Keep the node until the run has ended.
pub fn claim(run: &RunName) -> Result<ipc::channel::IpcNode, RunError> {
    ipc::init();
    let node = ipc::open_node(run, Role::Orchestrator)?;
    match liveness::other_orchestrator(run)? {
        Some(owner) => Err(RunError::InUse {
            run: run.clone(),
            pid: owner.pid,
            node: owner.name,
        }),
        None => Ok(node),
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
    let node = claim(&spec.run)?;
    run_claimed(spec, rec, keep_records, node)
}

/// [`run_full`] on a run name already taken with [`claim`] (whose node becomes the
/// orchestrator's: one node per run, taken before the caller created the run file).
pub fn run_claimed(
    spec: RunSpec,
    rec: Option<Recorder>,
    keep_records: bool,
    node: ipc::channel::IpcNode,
) -> Result<RunOutput, RunError> {
    ipc::init();
    crate::rt_priority::lower_self();
    // What killed runs left (their stopped roles, their dead nodes' shared memory), whichever
    // run they were.
    match crate::dead_runs::clean("copilot/") {
        Ok(c) if c.nodes_cleaned == 0 && c.stopped_roles_killed.is_empty() => {}
        Ok(c) => tracing::info!(
            stopped_roles_killed = c.stopped_roles_killed.len(),
            still_alive = c.still_alive.len(),
            nodes_cleaned = c.nodes_cleaned,
            "removed what earlier runs left"
        ),
        Err(e) => tracing::warn!(error = %e, "cleaning up what earlier runs left"),
    }
    let run = spec.run.clone();
    let state = Receiver::<StateFrame>::open(&node, &run, &services::STATE)?;
    let snapshot = Receiver::<SnapshotFrame>::open(&node, &run, &services::ENV_SNAPSHOT)?;
    let human = Receiver::<HumanFrame>::open(&node, &run, &services::HUMAN)?;
    let td3 = Receiver::<Td3Frame>::open(&node, &run, &services::TD3)?;
    let blocker = Receiver::<BlockerFrame>::open(&node, &run, &services::BLOCKER)?;
    let action = Sender::<ActionFrame>::open(&node, &run, &services::ACTION)?;
    let telemetry = Sender::<TelemetryFrame>::open(&node, &run, &services::TELEMETRY)?;
    // The one service the orchestrator has no port on: create it before any role races for it.
    let _observation = ipc::channel::hold::<ObservationFrame>(&node, &run, &services::OBSERVATION)?;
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
    let mut lp = StepLoop::new(spec, rec, keep_records);
    let roles: Vec<Role> = lp.spec.commands.keys().copied().collect();
    let started = (|| {
        for r in roles {
            lp.spawn(r)?;
        }
        lp.event(
            None,
            EventKind::Started,
            format!("scheme {}", lp.spec.scheme),
        );
        run_epochs(&mut lp, &ports)
    })();
    lp.close();
    drop(control);
    drop((state, snapshot, human, td3, blocker, action, telemetry));
    drop(node);
    // Our own children are gone: remove whatever a SIGKILLed one left behind.
    if let Err(e) = liveness::cleanup_dead_nodes(&run) {
        tracing::warn!(error = %e, "final cleanup of dead nodes");
    }
    let summary = lp.summary();
    if let Err(e) = started {
        // The recorder is detached first: the failure is said in the report, not the file.
        if let Some(rec) = lp.sinks.detach() {
            lp.event(None, EventKind::Interrupted, format!("the run failed: {e}"));
            sinks::abandon(rec);
        }
        return Err(e);
    }
    let interrupted = lp.ledger.interrupted();
    let kind = if interrupted {
        EventKind::Interrupted
    } else {
        EventKind::Finished
    };
    lp.event(None, kind, format!("{} steps", summary.steps_run));
    let run_file = lp.sinks.finish(summary)?;
    let (latency, records) = lp.sinks.into_parts();
    Ok(RunOutput {
        interrupted,
        report: lp.ledger.into_report(),
        latency,
        summary,
        records,
        run_file,
    })
}

fn run_epochs(lp: &mut StepLoop, p: &Ports<'_>) -> Result<(), RunError> {
    loop {
        if ipc::signals::shutdown_requested() {
            lp.ledger.interrupt();
            lp.event(None, EventKind::Interrupted, "SIGINT/SIGTERM".into());
            return Ok(());
        }
        let fds: Vec<(Role, PidFd)> = lp.procs.liveness.wait_fds()?;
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
        lp.procs.pid_event = true;
        let mut progress = (u64::MAX, false);
        let mut spin_from = 0u64;
        let mut last_pass = 0u64;
        let mut repeated_until: Option<u64> = None;
        let mut warned_repeat = false;
        loop {
            if ipc::signals::shutdown_requested() {
                break;
            }
            let until = match lp.tick(p)? {
                Tick::Done => return Ok(()),
                Tick::Rebuild => break,
                Tick::Wait(t) => t,
            };
            let now = now_ns();
            // `tick` handles a deadline that passed and returns the next one, so a passed
            // deadline normally comes back once. The same passed deadline again means there is
            // nothing to do before an event: wait for one (briefly) instead of spinning on
            // `tick` (a past resend deadline at start-up once burned a lp that way).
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
                        step = lp.step,
                        "tick keeps returning a passed deadline"
                    );
                }
            }
            let at = (lp.step, lp.collect.is_some());
            if at != progress {
                progress = at;
                spin_from = now;
            }
            let spinning = match lp.spec.timing.wait {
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
                lp.procs.pid_event = true;
                // A dead process's pidfd stays readable: handle it now, then re-attach.
                lp.handle_deaths()?;
                lp.rebuild = true;
            }
        }
    }
}
