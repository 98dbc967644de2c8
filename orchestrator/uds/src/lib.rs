//! The baseline a user would otherwise write: the same lockstep loop, the same frames and the
//! same built-in agents, but over Unix domain sockets (std's `UnixStream`, blocking reads).
//! Only for `scripts/bench_latency.sh` (`copilot run --transport uds`): it measures what
//! iceoryx2 buys, with the same topology (the env sends states straight to the agents).
//!
//! Sockets in a private directory: `env.sock` (the env accepts the human, TD3, blocker and the
//! orchestrator; each connection starts with one byte, the peer's role code) and `orch.sock` (the
//! orchestrator accepts the three agents, same hello). Frames are the raw `#[repr(C)]` bytes.

use copilot_core::decision_tree::{StepInputs, TreeConfig};
use copilot_core::kernel::{Answering, Kernel};
use copilot_core::metrics::Metrics;
use copilot_core::scheme::Scheme;
use copilot_env::{EnvConfig, GridEnv, OraclePolicy, StepInfo, WallBlocker};
use copilot_human::ScriptedHuman;
use copilot_ipc::now_ns;
use copilot_protocol::agent::{BlockerAgent, HumanAgent, MachineAgent};
use copilot_protocol::frames::{
    frame_bytes, frame_from_bytes, ActionFrame, BlockerFrame, Frame, FrameError, FrameHeader,
    HumanFrame, ObservationFrame, Role, StateFrame, Td3Frame,
};
use copilot_protocol::seed;
use copilot_protocol::step::step_frames;
use copilot_runfile::latency::Latency;
use copilot_runfile::recorder::{RunSummary, StepRow, StepTimes};
use std::io::{Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::Path;
use thiserror::Error;

/// What ended a UDS run or role early.
#[derive(Debug, Error)]
pub enum UdsError {
    /// A socket operation (`what`: send, receive, hello, accept, bind) failed.
    #[error("uds {what}: {detail}")]
    Io { what: &'static str, detail: String },
    #[error("connecting to {path}: {detail} (is the UDS environment running?)")]
    Connect { path: String, detail: String },
    #[error("unknown role code {0} in a hello")]
    UnknownRole(u8),
    #[error("{0} did not connect")]
    NotConnected(Role),
    #[error("a frame failed its checks: {0}")]
    Frame(#[from] FrameError),
    #[error("the environment's configuration: {0}")]
    Env(String),
    #[error("the orchestrator and the EEG source are not roles of the UDS baseline")]
    NotARole,
    /// The caller's hook that starts the role processes failed.
    #[error("starting the role processes: {0}")]
    Spawn(String),
}

fn io(what: &'static str) -> impl FnOnce(std::io::Error) -> UdsError {
    move |e| UdsError::Io {
        what,
        detail: e.to_string(),
    }
}

type R<T> = Result<T, UdsError>;

/// Send one frame on a baseline socket (its `sent_ns` stamped now); returns the send time.
pub fn send<F: Frame>(s: &mut UnixStream, mut f: F) -> R<u64> {
    let t = now_ns();
    f.header_mut().sent_ns = t;
    s.write_all(frame_bytes(&f)).map_err(io("send"))?;
    Ok(t)
}

/// Receive one frame from a baseline socket (blocking; no checks: the caller checks it).
pub fn recv<F: Frame>(s: &mut UnixStream) -> R<F> {
    let mut buf = vec![0u8; std::mem::size_of::<F>()];
    s.read_exact(&mut buf).map_err(io("receive"))?;
    frame_from_bytes(&buf).ok_or_else(|| UdsError::Io {
        what: "receive",
        detail: "a frame of the wrong size".into(),
    })
}

/// Connect to a baseline socket (`env.sock` or `orch.sock` in the run's folder) as `role`,
/// retrying for 5 s while the listener is not up yet.
pub fn connect(path: &Path, role: Role) -> R<UnixStream> {
    let mut tries = 0;
    loop {
        match UnixStream::connect(path) {
            Ok(mut s) => {
                s.write_all(&[role as u8]).map_err(io("hello"))?;
                return Ok(s);
            }
            Err(e) if tries < 500 => {
                tries += 1;
                let _ = e;
                std::thread::sleep(std::time::Duration::from_millis(10));
            }
            Err(e) => {
                return Err(UdsError::Connect {
                    path: path.display().to_string(),
                    detail: e.to_string(),
                })
            }
        }
    }
}

/// Accept `n` connections and sort them by the hello byte.
fn accept(l: &UnixListener, n: usize) -> R<Vec<(Role, UnixStream)>> {
    let mut v = Vec::new();
    for _ in 0..n {
        let (mut s, _) = l.accept().map_err(io("accept"))?;
        let mut hello = [0u8; 1];
        s.read_exact(&mut hello).map_err(io("hello"))?;
        let role = Role::from_code(hello[0]).ok_or(UdsError::UnknownRole(hello[0]))?;
        v.push((role, s));
    }
    Ok(v)
}

fn take(v: &mut Vec<(Role, UnixStream)>, r: Role) -> R<UnixStream> {
    let i = v
        .iter()
        .position(|(x, _)| *x == r)
        .ok_or(UdsError::NotConnected(r))?;
    Ok(v.swap_remove(i).1)
}

/// One role process of the UDS baseline (the built-in implementations).
pub fn role_main(role: Role, dir: &Path, env: EnvConfig, seed_: u64) -> R<()> {
    let run_id = 0;
    match role {
        Role::Env => {
            let l = UnixListener::bind(dir.join("env.sock")).map_err(io("bind"))?;
            let mut peers = accept(&l, 4)?;
            let mut human = take(&mut peers, Role::Human)?;
            let mut td3 = take(&mut peers, Role::Td3)?;
            let mut blocker = take(&mut peers, Role::Blocker)?;
            let mut orch = take(&mut peers, Role::Orchestrator)?;
            let mut g = GridEnv::new(env, seed::derive(seed_, "env"))
                .map_err(|e| UdsError::Env(e.to_string()))?;
            let mut step = 0u64;
            let mut info = StepInfo::default();
            let mut answers = (0, 0);
            loop {
                let (mut s, mut o) = step_frames(
                    run_id,
                    step,
                    &g.full_state(),
                    &info,
                    g.config().invisible_reward,
                    g.episode(),
                );
                for h in [s.header_mut(), o.header_mut()] {
                    h.answers_ns = answers.0;
                    h.received_ns = answers.1;
                }
                if send(&mut td3, o).is_err() {
                    return Ok(()); // the run is over: the peer closed
                }
                if send(&mut blocker, o).is_err() {
                    return Ok(()); // the run is over: the peer closed
                }
                if send(&mut human, s).is_err() {
                    return Ok(()); // the run is over: the peer closed
                }
                if send(&mut orch, s).is_err() {
                    return Ok(()); // the run is over: the peer closed
                }
                let a: ActionFrame = match recv(&mut orch) {
                    Ok(a) => a,
                    Err(_) => return Ok(()),
                };
                let t = now_ns();
                info = g.step_action(a.executed(run_id).ok().flatten());
                answers = (a.header.sent_ns, t);
                step += 1;
            }
        }
        Role::Human | Role::Td3 | Role::Blocker => {
            let mut input = connect(&dir.join("env.sock"), role)?;
            let mut out = connect(&dir.join("orch.sock"), role)?;
            let mut h = ScriptedHuman::new(0.7, 0.6, seed::derive(seed_, "human"));
            let mut t = OraclePolicy;
            let mut b = WallBlocker;
            loop {
                let t_recv;
                let (step, sent) = if role == Role::Human {
                    let Ok(f) = recv::<StateFrame>(&mut input) else {
                        return Ok(());
                    };
                    t_recv = now_ns();
                    let s = f.full_state(run_id)?;
                    let mut a = HumanFrame::new(run_id, f.header.step, &h.act(f.header.step, &s));
                    a.header.answers_ns = f.header.sent_ns;
                    a.header.received_ns = t_recv;
                    if send(&mut out, a).is_err() {
                        return Ok(()); // the run is over: the peer closed
                    }
                    (f.header.step, f.header.sent_ns)
                } else {
                    let Ok(f) = recv::<ObservationFrame>(&mut input) else {
                        return Ok(());
                    };
                    t_recv = now_ns();
                    let o = f.observation(run_id)?;
                    if role == Role::Td3 {
                        let mut a = Td3Frame::new(run_id, f.header.step, &t.act(&o));
                        a.header.answers_ns = f.header.sent_ns;
                        a.header.received_ns = t_recv;
                        if send(&mut out, a).is_err() {
                            return Ok(()); // the run is over: the peer closed
                        }
                    } else {
                        let mut a = BlockerFrame::new(run_id, f.header.step, &b.assess(&o));
                        a.header.answers_ns = f.header.sent_ns;
                        a.header.received_ns = t_recv;
                        if send(&mut out, a).is_err() {
                            return Ok(()); // the run is over: the peer closed
                        }
                    }
                    (f.header.step, f.header.sent_ns)
                };
                let _ = (step, sent);
            }
        }
        Role::Orchestrator | Role::Eeg => Err(UdsError::NotARole),
    }
}

/// The orchestrator side: bind `orch.sock`, connect to the env, run `steps` lockstep steps.
/// `spawned` is called once the socket is bound (start the role processes there).
pub fn orchestrate(
    dir: &Path,
    scheme: Scheme,
    tree: &TreeConfig,
    steps: u64,
    spawned: &mut dyn FnMut() -> R<()>,
) -> R<(RunSummary, Latency)> {
    let run_id = 0;
    // The same real-time placement as the iceoryx2 loop, so the comparison stays fair.
    copilot_runtime::rt_priority::lower_self();
    let l = UnixListener::bind(dir.join("orch.sock")).map_err(io("bind"))?;
    spawned()?;
    let mut env = connect(&dir.join("env.sock"), Role::Orchestrator)?;
    let mut peers = accept(&l, 3)?;
    let mut human = take(&mut peers, Role::Human)?;
    let mut td3 = take(&mut peers, Role::Td3)?;
    let mut blocker = take(&mut peers, Role::Blocker)?;
    let mut metrics = Metrics::default();
    let mut latency = Latency::new();
    let mut pending: Option<StepRow> = None;
    let kernel = Kernel {
        run_id,
        scheme,
        tree: *tree,
    };
    for s in 0..=steps {
        let sf: StateFrame = recv(&mut env)?;
        let t_state_in = now_ns();
        if let Some(mut row) = pending.take() {
            row.record.info = StepInfo::from_events(sf.reward, sf.events);
            row.times.env_recv = sf.header.received_ns;
            row.times.next_state_sent = sf.header.sent_ns;
            metrics.add(&row.record.decision, &row.record.info);
            latency.add(&row);
        }
        if s == steps {
            break;
        }
        let full = sf.full_state(run_id)?;
        let hf: HumanFrame = recv(&mut human)?;
        let t_h = now_ns();
        let tf: Td3Frame = recv(&mut td3)?;
        let t_t = now_ns();
        let bf: BlockerFrame = recv(&mut blocker)?;
        let t_b = now_ns();
        let hdrs: [FrameHeader; 3] = [hf.header, tf.header, bf.header];
        let inputs = StepInputs {
            human: hf.output(run_id).ok(),
            td3: tf.output(run_id).ok(),
            blocker: bf.output(run_id).ok(),
        };
        let at = Answering {
            state: &sf,
            received_ns: t_state_in,
        };
        let t0 = now_ns();
        let decided = kernel.step(s, at, full, inputs, 0, 0);
        let decide_ns = now_ns() - t0;
        let action_sent = send(&mut env, decided.action)?;
        pending = Some(StepRow {
            record: decided.record,
            times: StepTimes {
                state_sent: sf.header.sent_ns,
                state_in: t_state_in,
                agent_recv: hdrs.map(|h| h.received_ns),
                agent_sent: hdrs.map(|h| h.sent_ns),
                agent_input_sent: hdrs.map(|h| h.answers_ns),
                agent_in: [t_h, t_t, t_b],
                decide_ns,
                action_sent,
                env_recv: 0,
                next_state_sent: 0,
                scheduled: 0,
                human_source_ns: 0,
            },
            missed: 0,
            malformed: 0,
        });
    }
    // No supervision here: a missing answer ends the run with an error instead.
    let summary = RunSummary {
        steps_run: steps,
        metrics,
        ..RunSummary::default()
    };
    Ok((summary, latency))
}
