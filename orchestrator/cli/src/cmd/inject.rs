//! `copilot inject` (hidden, for tests and `scripts/bench_faults.sh`): a foreign process that
//! publishes TD3 frames into a live run, to show that frames which are not the TD3 process's
//! answer to the current step never displace that answer (docs/DESIGN.md, "Rejected frames").
//!
//! It follows the run's states and, for each, publishes a frame of the chosen kind; `flood`
//! publishes as fast as it can. It ends when the run's environment is gone (after it had seen
//! one), on SIGINT/SIGTERM, or at `--max-ms`.

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use copilot_ipc::{self as ipc, now_ns, Receiver, Sender};
use copilot_protocol::agent::MachineOutput;
use copilot_protocol::frames::{StateFrame, Td3Frame};
use copilot_protocol::geometry::Move;
use copilot_protocol::services::{self, RunName};
use copilot_runfile::json::write_json;
use std::path::PathBuf;

/// The longest wait for a state: how soon the end of the run is seen.
const WAKE_NS: u64 = 50_000_000;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// The current step, another run's id.
    WrongRun,
    /// The previous step (this run's id): an answer that is late.
    PastStep,
    /// A step a million ahead (this run's id).
    FutureStep,
    /// As fast as it can: the three kinds above in turn, never waiting.
    Flood,
}

#[derive(Debug, Args)]
pub struct InjectArgs {
    /// The run to publish into.
    #[arg(long)]
    pub run: RunName,
    #[arg(long, value_enum)]
    pub mode: Mode,
    /// Stop after this long at the latest.
    #[arg(long, default_value_t = 600_000)]
    pub max_ms: u64,
    /// Write what was sent (and this process's pid) as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

#[derive(Debug, serde::Serialize)]
struct Injected {
    run: String,
    mode: Mode,
    pid: u32,
    frames_sent: u64,
    states_seen: u64,
}

/// The forged frame of kind `k` (`WrongRun`, `PastStep` or `FutureStep`) for the state of
/// `step`, sent at `state_sent_ns`: plausible timestamps, only the forged field is wrong.
fn forged(k: Mode, run: &RunName, step: u64, state_sent_ns: u64) -> Option<Td3Frame> {
    let m = MachineOutput {
        action: Move::Up,
        proto: [0.0, 0.0, 1.0, 0.0],
    };
    let (run_id, step) = match k {
        Mode::WrongRun => (services::run_id(&format!("{run}-foreign")), step),
        Mode::PastStep => (run.run_id(), step.checked_sub(1)?),
        Mode::FutureStep => (run.run_id(), step.saturating_add(1_000_000)),
        Mode::Flood => return None,
    };
    let mut f = Td3Frame::new(run_id, step, &m);
    f.header.answers_ns = state_sent_ns;
    f.header.received_ns = now_ns();
    Some(f)
}

pub fn run(a: InjectArgs) -> Result<()> {
    ipc::init();
    let node = ipc::open_named_node(&format!("inject/{}/{}", a.run, std::process::id()))
        .context("opening the injector's iceoryx2 node")?;
    let states = Receiver::<StateFrame>::open(&node, &a.run, &services::STATE)
        .context("opening the run's state service")?;
    let tx = Sender::<Td3Frame>::open(&node, &a.run, &services::TD3)
        .context("opening the run's TD3 service (two publishers at most: is one left?)")?;
    let t0 = now_ns();
    let bound_ns = a.max_ms.saturating_mul(1_000_000);
    let mut last: Option<(u64, u64)> = None;
    let mut seen_env = false;
    let (mut sent, mut seen) = (0u64, 0u64);
    let kinds = [Mode::WrongRun, Mode::PastStep, Mode::FutureStep];
    let mut turn = 0usize;
    loop {
        if ipc::signals::shutdown_requested() || now_ns().saturating_sub(t0) > bound_ns {
            break;
        }
        let mut fresh = Vec::new();
        states.drain(|s| fresh.push((s.header.step, s.header.sent_ns)))?;
        seen += fresh.len() as u64;
        let publishers = states.publishers();
        seen_env |= publishers > 0;
        if seen_env && publishers == 0 {
            break;
        }
        if a.mode == Mode::Flood {
            if let Some(&s) = fresh.last() {
                last = Some(s);
            }
            if let Some((step, state_sent)) = last {
                if let Some(f) = forged(kinds[turn % kinds.len()], &a.run, step, state_sent) {
                    tx.send(f)?;
                    sent += 1;
                }
                turn += 1;
                continue;
            }
        } else {
            for (step, state_sent) in fresh {
                if let Some(f) = forged(a.mode, &a.run, step, state_sent) {
                    tx.send(f)?;
                    sent += 1;
                }
            }
        }
        // Woken by the next state (or every 50 ms, to see the environment go).
        ipc::wait::listener_wait(states.listener(), WAKE_NS, WAKE_NS)?;
    }
    let out = Injected {
        run: a.run.to_string(),
        mode: a.mode,
        pid: std::process::id(),
        frames_sent: sent,
        states_seen: seen,
    };
    outln!(
        "injector pid {} ({:?}): {} frames sent, {} states seen",
        out.pid,
        out.mode,
        out.frames_sent,
        out.states_seen
    );
    if let Some(p) = &a.json {
        write_json(p, &out)?;
    }
    Ok(())
}
