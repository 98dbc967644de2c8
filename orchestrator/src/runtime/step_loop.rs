//! The loop itself; see the module documentation of [`crate::runtime`].

use super::{RunOutcome, RuntimeConfig, RuntimeError};
use crate::decision_tree::{decide, StepInputs};
use crate::evaluator::StepRecord;
use crate::latency::Latency;
use crate::metrics::Metrics;
use crate::recorder::{EventKind, Recorder, RunMode, RunSummary, StepRow, StepTimes};
use copilot_env::StepInfo;
use copilot_shared::agent::{BlockerOutput, HumanOutput, MachineOutput};
use copilot_shared::frames::{
    events, ActionFrame, BlockerFrame, FrameError, FrameHeader, FrameKind, HumanFrame, Role,
    StateFrame, Td3Frame, TelemetryFrame,
};
use copilot_shared::geometry::FullState;
use copilot_shared::ipc::{self, now_ns, wait, Receiver, Sender, WaitOutcome};
use copilot_shared::services;

/// Longest single wait before the supervision hook runs again.
const HOOK_SLICE_NS: u64 = 100_000_000;

/// One agent's frame for the current step.
#[derive(Clone, Copy)]
enum Slot<T> {
    Waiting,
    Got {
        out: T,
        header: FrameHeader,
        t_in: u64,
    },
    Missed,
    Malformed,
}

impl<T> Slot<T> {
    fn resolved(&self) -> bool {
        !matches!(self, Slot::Waiting)
    }
}

struct Counters {
    misses: [u64; 3],
    malformed: [u64; 3],
    late: [u64; 3],
}

/// Drain one agent's receiver into its slot for step `s`.
fn take<F: copilot_shared::frames::Frame, T>(
    rx: &Receiver<F>,
    slot: &mut Slot<T>,
    s: u64,
    role: Role,
    validate: impl Fn(&F) -> Result<T, FrameError>,
    log: &mut Vec<EventKind>,
) -> Result<(), ipc::IpcError> {
    rx.drain(|f| {
        let h = *f.header();
        if h.step != s {
            // An older step's answer (a late frame, or history after a restart): not ours.
            // A future step cannot be an honest answer.
            if h.step > s {
                log.push(EventKind::Malformed {
                    role,
                    reason: FrameError::WrongSender,
                });
            }
            return;
        }
        match slot {
            Slot::Waiting => match validate(&f) {
                Ok(out) => {
                    *slot = Slot::Got {
                        out,
                        header: h,
                        t_in: now_ns(),
                    }
                }
                Err(reason) => {
                    *slot = Slot::Malformed;
                    log.push(EventKind::Malformed { role, reason });
                }
            },
            Slot::Missed => log.push(EventKind::Late { role }),
            _ => {}
        }
    })?;
    Ok(())
}

fn info_of(f: &StateFrame) -> StepInfo {
    let e = f.events;
    StepInfo {
        reward: f.reward,
        closer: e & events::CLOSER != 0,
        away: e & events::AWAY != 0,
        visible_hit: e & events::VISIBLE_HIT != 0,
        invisible_hit: e & events::INVISIBLE_HIT != 0,
        fail: e & events::FAIL != 0,
        invisible_spawned: e & events::INVISIBLE_SPAWNED != 0,
    }
}

/// The orchestrator's ports. Open them before starting the role processes, so that no answer
/// is published before the orchestrator subscribes.
pub struct Ports {
    _node: ipc::channel::IpcNode,
    state_rx: Receiver<StateFrame>,
    human_rx: Receiver<HumanFrame>,
    td3_rx: Receiver<Td3Frame>,
    blocker_rx: Receiver<BlockerFrame>,
    action_tx: Sender<ActionFrame>,
    telemetry_tx: Sender<TelemetryFrame>,
}

impl Ports {
    pub fn open(run: &services::RunName) -> Result<Ports, RuntimeError> {
        let node = ipc::open_node(run, Role::Orchestrator)?;
        Ok(Ports {
            state_rx: Receiver::open(&node, run, &services::STATE)?,
            human_rx: Receiver::open(&node, run, &services::HUMAN)?,
            td3_rx: Receiver::open(&node, run, &services::TD3)?,
            blocker_rx: Receiver::open(&node, run, &services::BLOCKER)?,
            action_tx: Sender::open(&node, run, &services::ACTION)?,
            telemetry_tx: Sender::open(&node, run, &services::TELEMETRY)?,
            _node: node,
        })
    }
}

/// Run the loop until `cfg.steps` steps are recorded, SIGINT/SIGTERM, or a failure. `check` is
/// the supervision hook: called at least every 100 ms while waiting; an `Err` aborts the run
/// (e.g. a role's process exited during start-up).
pub fn run(
    cfg: &RuntimeConfig,
    ports: &Ports,
    rec: &mut Recorder,
    check: &mut dyn FnMut() -> Result<(), String>,
) -> Result<RunOutcome, RuntimeError> {
    let run_id = cfg.run.run_id();
    let Ports {
        state_rx,
        human_rx,
        td3_rx,
        blocker_rx,
        action_tx,
        telemetry_tx,
        ..
    } = ports;

    let ws = wait::waitset()?;
    let attach = |l| {
        ws.attach_notification(l)
            .map_err(|e| RuntimeError::Ipc(ipc::IpcError::iox("attaching a listener", e)))
    };
    let g_state = attach(state_rx.listener())?;
    let g_human = attach(human_rx.listener())?;
    let g_td3 = attach(td3_rx.listener())?;
    let g_blocker = attach(blocker_rx.listener())?;
    let all = [
        (&g_state, state_rx.listener()),
        (&g_human, human_rx.listener()),
        (&g_td3, td3_rx.listener()),
        (&g_blocker, blocker_rx.listener()),
    ];

    let period = cfg.period_ns();
    let deadlines = match cfg.mode {
        RunMode::Paced { deadlines_ns, .. } => Some(deadlines_ns),
        RunMode::Lockstep => None,
    };
    let mut metrics = Metrics::default();
    let mut latency = Latency::new();
    let mut c = Counters {
        misses: [0; 3],
        malformed: [0; 3],
        late: [0; 3],
    };
    let mut pending: Option<StepRow> = None;
    let mut anchor = 0u64;
    let mut interrupted = false;
    let mut steps_run = 0u64;
    let mut log: Vec<EventKind> = Vec::new();
    let mut s = 0u64;

    'steps: loop {
        // 1. The state of step s (which also completes step s - 1).
        let mut state: Option<(StateFrame, FullState, u64)> = None;
        let env_timeout = if s == 0 {
            cfg.startup_timeout_ns
        } else {
            cfg.lockstep_timeout_ns.max(period.unwrap_or(0) * 4)
        };
        let env_deadline = now_ns().saturating_add(env_timeout);
        while state.is_none() {
            let slice_end = env_deadline.min(now_ns().saturating_add(HOOK_SLICE_NS));
            let outcome = wait::wait_until(&ws, &all, cfg.wait, slice_end, || {
                state_rx.drain(|f| {
                    if f.header.step == s && state.is_none() {
                        match f.full_state(run_id) {
                            Ok(full) => state = Some((f, full, now_ns())),
                            Err(e) => {
                                tracing::error!(step = s, error = %e, "malformed state frame")
                            }
                        }
                    }
                })?;
                Ok(state.is_some())
            })?;
            match outcome {
                WaitOutcome::Ready => {}
                WaitOutcome::Shutdown => {
                    interrupted = true;
                    break 'steps;
                }
                WaitOutcome::Deadline => {
                    // A restarted environment gets the last action at once.
                    action_tx.refresh()?;
                    check().map_err(|e| {
                        if s == 0 {
                            RuntimeError::Startup(e)
                        } else {
                            RuntimeError::Supervisor(e)
                        }
                    })?;
                    if now_ns() >= env_deadline {
                        return Err(if s == 0 {
                            RuntimeError::Startup(format!(
                                "the environment published no state within {} s",
                                cfg.startup_timeout_ns / 1_000_000_000
                            ))
                        } else {
                            RuntimeError::EnvSilent {
                                step: s,
                                timeout_ms: env_timeout / 1_000_000,
                            }
                        });
                    }
                }
            }
        }
        let Some((sf, full, t_state_in)) = state else {
            break;
        };
        if let Some(mut row) = pending.take() {
            row.record.info = info_of(&sf);
            row.times.env_recv = sf.header.received_ns;
            row.times.next_state_sent = sf.header.sent_ns;
            metrics.add(&row.record.decision, &row.record.info);
            latency.add(&row);
            rec.step(row)?;
            steps_run += 1;
            let mut t = TelemetryFrame {
                header: FrameHeader::new(Role::Orchestrator, FrameKind::Telemetry, run_id, s - 1),
                visible: metrics.visible,
                invisible: metrics.invisible,
                fails: metrics.fails,
                blocks: metrics.blocks,
                closer: metrics.closer,
                halts: metrics.halts,
                reward: metrics.reward,
                e2e_ns: row.times.env_recv.saturating_sub(row.times.state_sent),
                misses: c.misses.map(|m| u32::try_from(m).unwrap_or(u32::MAX)),
                pad0: 0,
            };
            t.header.answers_ns = row.times.state_sent;
            telemetry_tx.send(t)?;
        }
        if s >= cfg.steps {
            break;
        }

        // 2. The three agents' frames for step s.
        let mut human: Slot<HumanOutput> = Slot::Waiting;
        let mut td3: Slot<MachineOutput> = Slot::Waiting;
        let mut blocker: Slot<BlockerOutput> = Slot::Waiting;
        let role_deadline: [u64; 3] = match (s, deadlines) {
            (0, _) => [now_ns().saturating_add(cfg.startup_timeout_ns); 3],
            (_, Some(d)) => d.map(|d| sf.header.sent_ns.saturating_add(d)),
            (_, None) => [now_ns().saturating_add(cfg.lockstep_timeout_ns); 3],
        };
        loop {
            let unresolved = |h: &Slot<_>, t: &Slot<_>, b: &Slot<_>| {
                [!h.resolved(), !t.resolved(), !b.resolved()]
            };
            let open = unresolved(&human, &td3, &blocker);
            let next = (0..3).filter(|i| open[*i]).map(|i| role_deadline[i]).min();
            let Some(next) = next else { break };
            let slice_end = if s == 0 {
                next.min(now_ns().saturating_add(HOOK_SLICE_NS))
            } else {
                next
            };
            let outcome = wait::wait_until(&ws, &all, cfg.wait, slice_end, || {
                take(
                    human_rx,
                    &mut human,
                    s,
                    Role::Human,
                    |f| f.output(run_id),
                    &mut log,
                )?;
                take(
                    td3_rx,
                    &mut td3,
                    s,
                    Role::Td3,
                    |f| f.output(run_id),
                    &mut log,
                )?;
                take(
                    blocker_rx,
                    &mut blocker,
                    s,
                    Role::Blocker,
                    |f| f.output(run_id),
                    &mut log,
                )?;
                // Keep the state listener drained: its events are not what we wait for now.
                Ok(human.resolved() && td3.resolved() && blocker.resolved())
            })?;
            match outcome {
                WaitOutcome::Ready => break,
                WaitOutcome::Shutdown => {
                    interrupted = true;
                    break 'steps;
                }
                WaitOutcome::Deadline => {
                    let now = now_ns();
                    if s == 0 {
                        check().map_err(RuntimeError::Startup)?;
                        if now >= role_deadline[0] {
                            let open = unresolved(&human, &td3, &blocker);
                            let names: Vec<&str> = (0..3)
                                .filter(|i| open[*i])
                                .map(|i| Role::AGENTS[i].name())
                                .collect();
                            return Err(RuntimeError::Startup(format!(
                                "no answer to the first state from: {} (check their command lines in the launch file and their stderr)",
                                names.join(", ")
                            )));
                        }
                        continue;
                    }
                    if !human.resolved() && now >= role_deadline[0] {
                        human = Slot::Missed;
                    }
                    if !td3.resolved() && now >= role_deadline[1] {
                        td3 = Slot::Missed;
                    }
                    if !blocker.resolved() && now >= role_deadline[2] {
                        blocker = Slot::Missed;
                    }
                }
            }
        }
        if s == 0 {
            log.push(EventKind::Ready);
        }

        // 3. Decide and act.
        let mut times = StepTimes {
            state_sent: sf.header.sent_ns,
            state_in: t_state_in,
            ..StepTimes::default()
        };
        let mut missed = 0u8;
        let mut malformed = 0u8;
        macro_rules! unpack {
            ($slot:expr, $i:expr, $role:expr) => {
                match $slot {
                    Slot::Got { out, header, t_in } => {
                        times.agent_recv[$i] = header.received_ns;
                        times.agent_sent[$i] = header.sent_ns;
                        times.agent_input_sent[$i] = header.answers_ns;
                        times.agent_in[$i] = t_in;
                        Some(out)
                    }
                    Slot::Missed => {
                        missed |= 1 << $i;
                        c.misses[$i] += 1;
                        log.push(EventKind::DeadlineMiss { role: $role });
                        None
                    }
                    Slot::Malformed => {
                        malformed |= 1 << $i;
                        c.malformed[$i] += 1;
                        None
                    }
                    Slot::Waiting => None,
                }
            };
        }
        let inputs = StepInputs {
            human: unpack!(human, 0, Role::Human),
            td3: unpack!(td3, 1, Role::Td3),
            blocker: unpack!(blocker, 2, Role::Blocker),
        };
        let t0 = now_ns();
        let decision = decide(cfg.scheme, &cfg.tree, &inputs);
        times.decide_ns = now_ns().saturating_sub(t0);
        if s == 0 {
            anchor = now_ns();
        }
        let release_at = period.map_or(0, |p| anchor.saturating_add(p.saturating_mul(s + 1)));
        times.scheduled = period.map_or(0, |p| {
            if s == 0 {
                0
            } else {
                anchor.saturating_add(p.saturating_mul(s))
            }
        });
        let mut af = ActionFrame {
            header: FrameHeader::new(Role::Orchestrator, FrameKind::Action, run_id, s),
            executed: ActionFrame::encode_move(decision.executed),
            layer: decision.layer as u8,
            authority: decision.authority as u8,
            vetoed: u8::from(decision.vetoed),
            unguarded: u8::from(decision.unguarded),
            scheme: cfg.scheme.code(),
            missing: missed | malformed,
            pad0: 0,
            release_at_ns: release_at,
        };
        af.header.answers_ns = sf.header.sent_ns;
        af.header.received_ns = t_state_in;
        times.action_sent = action_tx.send(af)?;

        for kind in log.drain(..) {
            if let EventKind::Late { role } = kind {
                if let Some(i) = role.agent_index() {
                    c.late[i] += 1;
                }
            }
            if let EventKind::Malformed { role, reason } = kind {
                tracing::warn!(step = s, %role, %reason, "malformed frame treated as missing");
            }
            rec.event(now_ns(), s, kind)?;
        }
        pending = Some(StepRow {
            record: StepRecord {
                step: s,
                state: full,
                inputs,
                decision,
                info: StepInfo::default(),
            },
            times,
            missed,
            malformed,
        });
        s += 1;
    }
    if interrupted {
        rec.event(now_ns(), s, EventKind::Interrupted)?;
    } else {
        rec.event(now_ns(), s, EventKind::Finished)?;
    }
    // The states' listener may hold events we never waited for again.
    state_rx.consume_events()?;
    Ok(RunOutcome {
        steps_run,
        metrics,
        latency,
        misses: c.misses,
        malformed: c.malformed,
        late: c.late,
        interrupted,
    })
}

/// The summary entry of a run file from an outcome.
pub fn summary(o: &RunOutcome) -> RunSummary {
    RunSummary {
        steps_run: o.steps_run,
        metrics: o.metrics,
        misses: o.misses,
        malformed: o.malformed,
        late: o.late,
        interrupted: o.interrupted,
    }
}
