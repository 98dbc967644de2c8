//! The online human's loop: EEG blocks in, one decoded answer per window out.
//!
//! Each block is checked (run, counts, rate, length), its samples go into the ring buffer,
//! and a block that ends a window has the newest window decoded at once. The answer's header
//! says what it answers: `answers_ns` is the block's `sent_ns`, `received_ns` when the block
//! arrived, and `source_ns` the source's time from the state to the block, so the orchestrator
//! splits the human's latency into state -> EEG block, EEG block -> human and decode.

use crate::online::{Decoded, OnlineDecoder};
use crate::ring::SampleRing;
use crate::source::output;
use anyhow::Result;
use copilot_ipc::block::BlockReceiver;
use copilot_ipc::serve::run_loop;
use copilot_ipc::{self as ipc, now_ns, RoleArgs, Sender};
use copilot_protocol::eeg::BlockInfo;
use copilot_protocol::frames::{HumanFrame, Role};
use copilot_protocol::services;

/// `HumanFrame.source_ns` of an answer to a block sent at `block_sent_ns` for the state sent
/// at `state_sent_ns` (the block's `answers_ns`): the source's time from the state to the
/// block, at least 1 (0 would mean "answered the state itself" and switch the orchestrator's
/// latency accounting back), saturating at `u32::MAX`. 0 for a live block, which answers no
/// state (`answers_ns` 0): its time since boot is no stage of the step.
pub fn source_ns(block_sent_ns: u64, state_sent_ns: u64) -> u32 {
    if state_sent_ns == 0 {
        return 0;
    }
    u32::try_from(block_sent_ns.saturating_sub(state_sent_ns))
        .unwrap_or(u32::MAX)
        .max(1)
}

/// A window ready to decode: its samples (channel-major) and the block that ended it.
struct Pending {
    info: BlockInfo,
    sent_ns: u64,
    state_sent_ns: u64,
    received_ns: u64,
    /// Samples in the ring when the window was taken: the window's identity.
    written: u64,
    /// Empty when the window is the last decoded one (a block without new samples).
    window: Vec<f32>,
}

/// The last window decoded: samples in the ring then, the trial hint, the outputs.
type LastDecode = Option<(u64, Option<u32>, Decoded)>;

/// Serve the online human on `role.run` until SIGTERM or the orchestrator's exit.
pub fn serve(role: &RoleArgs, decoder: OnlineDecoder) -> Result<()> {
    let run_id = role.run.run_id();
    let node = ipc::open_node(&role.run, Role::Human)?;
    let rx = BlockReceiver::open(&node, &role.run, &services::EEG)?;
    let tx = Sender::<HumanFrame>::open(&node, &role.run, &services::HUMAN)?;
    let n = decoder.n_samples();
    let mut ring = SampleRing::new(decoder.n_channels(), n.saturating_mul(2));
    let mut rejected = 0u64;
    let mut last_step: Option<(u64, u64)> = None;
    let last: std::cell::RefCell<LastDecode> = std::cell::RefCell::new(None);
    run_loop(
        &role.run,
        Role::Human,
        rx.listener(),
        role.wait,
        || {
            let mut ready: Option<Pending> = None;
            rx.drain(|h, samples| {
                let t = now_ns();
                let info = match h.check(run_id, samples.len()) {
                    Ok(i) if i.channels == decoder.n_channels() && i.fs == decoder.fs() => i,
                    Ok(i) => {
                        rejected += 1;
                        tracing::warn!(
                            channels = i.channels,
                            fs = i.fs,
                            "EEG block of another montage (the decoder needs {} channels at {} Hz)",
                            decoder.n_channels(),
                            decoder.fs()
                        );
                        return;
                    }
                    Err(e) => {
                        rejected += 1;
                        tracing::warn!(reason = %e, "EEG block rejected");
                        return;
                    }
                };
                if last_step == Some((info.step, h.header.sent_ns)) {
                    return; // the history sample we already used
                }
                last_step = Some((info.step, h.header.sent_ns));
                ring.push_interleaved(samples);
                if !info.window_end {
                    return;
                }
                let written = ring.written();
                let mut window = ready.take().map(|p| p.window).unwrap_or_default();
                let same =
                    matches!(*last.borrow(), Some((w, tr, _)) if w == written && tr == info.trial);
                if same {
                    window.clear();
                } else if !ring.window_into(n, &mut window) {
                    return; // less than a window streamed so far
                }
                ready = Some(Pending {
                    info,
                    sent_ns: h.header.sent_ns,
                    state_sent_ns: h.header.answers_ns,
                    received_ns: t,
                    written,
                    window,
                });
            })?;
            Ok(ready)
        },
        || tx.refresh().map(|_| ()),
        |p| {
            let trial = p.info.trial.map(|t| t as usize);
            let cached = match *last.borrow() {
                Some((w, tr, d)) if p.window.is_empty() && w == p.written && tr == p.info.trial => {
                    Some(d)
                }
                _ => None,
            };
            let decoded = match cached {
                Some(d) => Ok(d),
                None => decoder.decode(&p.window, trial),
            };
            match decoded {
                Ok(d) => {
                    *last.borrow_mut() = Some((p.written, p.info.trial, d));
                    let out = output(&d, p.info.intent, p.info.gives_input);
                    let mut f = HumanFrame::new(run_id, p.info.step, &out);
                    f.header.answers_ns = p.sent_ns;
                    f.header.received_ns = p.received_ns;
                    f.source_ns = source_ns(p.sent_ns, p.state_sent_ns);
                    tx.send(f)?;
                }
                Err(e) => tracing::warn!(step = p.info.step, error = %e, "decoding the window"),
            }
            Ok(())
        },
    )?;
    if rejected > 0 {
        tracing::warn!(rejected, "EEG blocks rejected during the run");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use copilot_protocol::geometry::Move;

    #[test]
    fn source_ns_is_the_state_to_block_time_and_0_only_for_a_live_block() {
        assert_eq!(source_ns(5_000, 1_000), 4_000);
        // A block stamped on the state's own nanosecond still answered it.
        assert_eq!(source_ns(1_000, 1_000), 1);
        assert_eq!(source_ns(1_000, 2_000), 1);
        assert_eq!(source_ns(u64::MAX, 1), u32::MAX);
        // A live block (no state): its sent_ns since boot used to become u32::MAX.
        assert_eq!(source_ns(9_000_000_000, 0), 0);
    }

    #[test]
    fn an_unknown_intent_is_sent_as_the_fused_move_not_left() {
        let d = Decoded {
            a_fc: 3,
            a_bp: 2,
            p_fc: [0.0, 0.1, 0.3, 0.6],
            p_bp: [0.0, 0.1, 0.5, 0.4],
        };
        let live = output(&d, None, false);
        assert_eq!(live.intent, Move::Down, "{live:?}");
        // And it passes the HumanFrame's range check (255 would be out of range).
        let f = HumanFrame::new(7, 1, &live);
        assert_eq!(f.output(7).unwrap().intent, Move::Down);
        assert_eq!(output(&d, Some(Move::Up), false).intent, Move::Up);
    }
}
