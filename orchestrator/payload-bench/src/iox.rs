//! iceoryx2: the project's EEG block service. The publisher loans a slice of `size / 4` f32,
//! writes every value in place and sends; the subscriber sleeps on the block listener (a
//! WaitSet, as every role process does; `--receive spin` polls instead) and reads each block where it lies in shared memory.
//! Every measurement is its own run name, so a fresh service sized for its payload.

use crate::stats::{self, Receive, Recorder, Report};
use crate::{wire, ChildArgs, PubParams};
use anyhow::{anyhow, bail, Result};
use copilot_ipc::block::{BlockReceiver, BlockSender};
use copilot_ipc::wait::{self, WaitOutcome, WaitStrategy};
use copilot_ipc::{now_ns, open_node};
use copilot_protocol::frames::Role;
use copilot_protocol::services::{RunName, EEG};

fn run_name(name: &str) -> Result<RunName> {
    RunName::new(name).map_err(|e| anyhow!("run name {name}: {e:?}"))
}

/// Publish the blocks; the returned sender and node live until the subscriber reported.
pub fn publish(p: &PubParams) -> Result<Box<dyn std::any::Any>> {
    let run = run_name(&p.name)?;
    let node = open_node(&run, Role::Eeg)?;
    let len = p.size / 4;
    let tx = BlockSender::open(&node, &run, &EEG, len)?;
    crate::pace(p, |seq| {
        let header = wire::header(run.run_id(), seq, len);
        tx.send_from_fn(header, len, |i| stats::pattern(seq, i))?;
        Ok(())
    })?;
    Ok(Box::new((tx, node)))
}

pub fn subscribe(a: &ChildArgs) -> Result<Report> {
    let run = run_name(&a.name)?;
    let node = open_node(&run, Role::Human)?;
    let rx = BlockReceiver::open(&node, &run, &EEG)?;
    let mut rec = Recorder::new(a.warmup).map_err(|e| anyhow!(e))?;
    let ws = wait::waitset()?;
    let guard = ws
        .attach_notification(rx.listener())
        .map_err(|e| anyhow!("attaching the block listener: {e:?}"))?;
    let attached = [(&guard, rx.listener())];
    crate::announce_ready("-")?;
    let mut done_at: Option<u64> = None;
    while rec.received < a.messages {
        let outcome = wait::wait_until(
            &ws,
            &attached,
            match a.receive {
                Receive::Event => WaitStrategy::Event,
                Receive::Spin => WaitStrategy::Spin,
            },
            now_ns() + 20_000_000,
            || {
                rx.drain(|h, v| {
                    let t = stats::touch_values(h.header.step, v, a.touch);
                    let now = now_ns();
                    rec.record(
                        h.header.step,
                        h.header.sent_ns,
                        now,
                        t,
                        std::mem::size_of_val(v),
                    );
                })?;
                Ok(rec.received >= a.messages)
            },
        )?;
        if outcome == WaitOutcome::Shutdown {
            bail!("interrupted");
        }
        if crate::publisher_done() {
            let t = *done_at.get_or_insert_with(now_ns);
            if now_ns().saturating_sub(t) > crate::GRACE_NS {
                break;
            }
        }
    }
    Ok(rec.report(a.messages))
}
