//! Conformance of an online human (`--online`): the suite plays the EEG source, publishing
//! EEG blocks of the montage the human decodes (one whole window per block, as in lockstep),
//! and reads the human's answers as the orchestrator would (docs/PROTOCOL.md, "EegBlockHeader"
//! and "The online human").
//!
//! The blocks carry seeded noise (a function of the seed, the step and the sample index), so
//! any decoder's posteriors are valid answers; what is checked is the protocol: one valid
//! answer per block of its step, carrying the block's timestamps and `source_ns`, the block's
//! intent passed on (its fused move when unknown), the same block always answered the same,
//! malformed blocks (another run, version, magic, montage, non-finite samples) never answered,
//! and the orchestrator's restart survived.

use super::agent::answer_timing;
use super::{harness_node, wait_for_node, CheckFailure, Checks, Options, Subject};
use copilot_ipc::block::BlockSender;
use copilot_ipc::{self as ipc, now_ns, Receiver};
use copilot_protocol::eeg::{flags, EegBlockHeader};
use copilot_protocol::frames::HumanFrame;
use copilot_protocol::geometry::Move;
use copilot_protocol::services::{self, RunName};

/// The EEG the human decodes: its calibration's montage and window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Montage {
    pub channels: u16,
    pub fs: f64,
    /// Samples per channel of one window (one block).
    pub samples: u32,
    /// Calibration trials: blocks name trials `0..trials` (0: none, every block is live).
    pub trials: u32,
}

impl Montage {
    fn len(&self) -> usize {
        usize::from(self.channels) * self.samples as usize
    }
}

/// What one block of the suite is.
#[derive(Debug, Clone, Copy)]
struct Block {
    step: u64,
    /// None: a live block (no state, no intent, no trial).
    intent: Option<Move>,
    gives_input: bool,
}

/// Seeded noise in microvolts, a function of the seed, step and sample index alone.
fn noise(seed: u64, step: u64, i: usize) -> f32 {
    let mut x = seed
        ^ step.wrapping_mul(0x9e37_79b9_7f4a_7c15)
        ^ (i as u64).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x ^= x >> 31;
    x = x.wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^= x >> 29;
    ((x >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 100.0
}

/// The suite's side: the block publisher and the answer receiver.
struct Side {
    rx: Receiver<HumanFrame>,
    tx: BlockSender,
    _node: ipc::channel::IpcNode,
}

impl Side {
    fn open(run: &RunName, generation: u32, m: &Montage) -> Result<Side, CheckFailure> {
        let node = harness_node(run, generation)?;
        let rx = Receiver::<HumanFrame>::open(&node, run, &services::HUMAN)
            .map_err(CheckFailure::harness("open the answer service"))?;
        let tx = BlockSender::open(&node, run, &services::EEG, m.len())
            .map_err(CheckFailure::harness("open the EEG block service"))?;
        Ok(Side {
            rx,
            tx,
            _node: node,
        })
    }

    /// Publish a block; `bad` corrupts its header, `value` gives its samples. Returns the
    /// block's `sent_ns`.
    fn send(
        &self,
        o: &Options,
        m: &Montage,
        b: Block,
        bad: &dyn Fn(&mut EegBlockHeader),
        value: &dyn Fn(usize) -> f32,
    ) -> Result<u64, CheckFailure> {
        let state_sent = if b.intent.is_some() { now_ns() } else { 0 };
        let trial = match (b.intent, m.trials) {
            (Some(_), n) if n > 0 => Some((b.step % u64::from(n)) as u32),
            _ => None,
        };
        let fl = flags::WINDOW_END | if b.gives_input { flags::GIVES_INPUT } else { 0 };
        let mut h = EegBlockHeader::new(
            o.run.run_id(),
            b.step,
            b.step * u64::from(m.samples),
            m.fs,
            m.channels,
            m.samples,
            fl,
            b.intent,
            trial,
        );
        h.header.answers_ns = state_sent;
        h.header.received_ns = state_sent;
        bad(&mut h);
        let len = usize::from(h.channels).min(usize::from(m.channels)) * m.samples as usize;
        self.tx
            .send_from_fn(h, len, value)
            .map_err(CheckFailure::harness("send the EEG block"))
    }

    /// Answers received until `until_ns` or until one of `step` came.
    fn collect(
        &self,
        s: &mut Subject,
        until_ns: u64,
        step: u64,
    ) -> Result<Vec<(HumanFrame, u64)>, CheckFailure> {
        super::agent::collect_answers(&self.rx, s, until_ns, |f| f.header.step == step)
    }

    /// Send a valid block and wait for its answer (re-sent once, as the agent suite does).
    /// Returns the answer, the block's `sent_ns` and when the answer was taken.
    fn ask(
        &self,
        o: &Options,
        m: &Montage,
        s: &mut Subject,
        b: Block,
    ) -> Result<(HumanFrame, u64, u64), CheckFailure> {
        let timeout = o.timeout_ms * 1_000_000;
        for attempt in 0..2 {
            let sent = self.send(o, m, b, &|_| {}, &|i| noise(o.seed, b.step, i))?;
            let until = now_ns() + if attempt == 0 { timeout / 4 } else { timeout };
            let got = self.collect(s, until, b.step)?;
            if let Some((a, t)) = got.into_iter().find(|(a, _)| a.header.step == b.step) {
                return Ok((a, sent, t));
            }
        }
        Err(CheckFailure::Violation(format!(
            "no answer to the EEG block of step {} within {} ms",
            b.step, o.timeout_ms
        )))
    }
}

/// Every rule of one answer to block `b` sent at `sent`, taken at `taken`.
fn judge(
    o: &Options,
    b: Block,
    a: &HumanFrame,
    sent: u64,
    prev: u64,
    taken: u64,
) -> Result<(), CheckFailure> {
    let step = b.step;
    let out = a
        .output(o.run.run_id())
        .map_err(|e| CheckFailure::Violation(format!("step {step}: invalid answer: {e}")))?;
    answer_timing(&a.header, step, prev, taken)?;
    if a.header.answers_ns != sent {
        return Err(CheckFailure::Violation(format!(
            "step {step}: answers_ns {} is not the block's sent_ns {sent}",
            a.header.answers_ns
        )));
    }
    let want_intent = b.intent.unwrap_or_else(|| out.a_pp());
    if out.intent != want_intent {
        return Err(CheckFailure::Violation(format!(
            "step {step}: intent {:?}, the block's is {:?} (unknown: the fused move {:?})",
            out.intent,
            b.intent,
            out.a_pp()
        )));
    }
    if out.gives_input != b.gives_input {
        return Err(CheckFailure::violation(format!(
            "step {step}: gives_input is not the block's flag"
        )));
    }
    match (b.intent.is_some(), a.source_ns) {
        (true, 0) => Err(CheckFailure::violation(format!(
            "step {step}: source_ns 0 for a block that answers a state (it must be the block's sent_ns - answers_ns, at least 1)"
        ))),
        (false, n) if n != 0 => Err(CheckFailure::violation(format!(
            "step {step}: source_ns {n} for a live block (answers_ns 0): it must be 0"
        ))),
        _ => Ok(()),
    }
}

pub(super) fn run(
    o: &Options,
    m: &Montage,
    s: &mut Subject,
    checks: &mut Checks,
) -> Result<Vec<f64>, CheckFailure> {
    let quiet = o.quiet_ms * 1_000_000;
    let side = Side::open(&o.run, 0, m)?;
    let node = wait_for_node(o, s);
    if !checks.add("starts", node) {
        return Ok(Vec::new());
    }
    let block = |step: u64| Block {
        step,
        intent: Some(Move::ALL[(step % 4) as usize]),
        gives_input: step.is_multiple_of(3),
    };

    // Valid blocks, one per step.
    let mut lat = Vec::new();
    let mut failures = Vec::new();
    let mut prev = now_ns();
    let mut step = 0u64;
    for _ in 0..o.steps {
        let b = block(step);
        match side.ask(o, m, s, b) {
            Ok((a, sent, t)) => {
                if let Err(e) = judge(o, b, &a, sent, prev, t) {
                    failures.push(e);
                }
                prev = t;
                lat.push(t.saturating_sub(sent) as f64 / 1_000.0);
            }
            Err(e) => failures.push(e),
        }
        if failures.len() > 3 {
            break;
        }
        step += 1;
    }
    checks.add(
        "answers-blocks",
        match CheckFailure::joined(failures) {
            None => Ok(format!(
                "{} blocks of {} x {} at {} Hz answered, {}",
                o.steps,
                m.channels,
                m.samples,
                m.fs,
                super::agent::fmt_us(&lat)
            )),
            Some(e) => Err(e),
        },
    );

    // A live block: no state, intent unknown.
    let live = Block {
        step,
        intent: None,
        gives_input: false,
    };
    let r = side.ask(o, m, s, live).and_then(|(a, sent, t)| {
        judge(o, live, &a, sent, prev, t)?;
        prev = t;
        Ok("answered with the fused move as intent and source_ns 0".to_string())
    });
    checks.add("live-block", r);
    step += 1;

    // The same block of the same step, asked again after others, gets the same answer.
    let r = (|| {
        let probe = block(step);
        let (first, _, _) = side.ask(o, m, s, probe)?;
        for k in 1..=3 {
            side.ask(o, m, s, block(step + k))?;
        }
        let (again, _, t) = side.ask(o, m, s, probe)?;
        prev = t;
        let same = (again.a_fc, again.a_bp, again.p_fc, again.p_bp)
            == (first.a_fc, first.a_bp, first.p_fc, first.p_bp);
        if same {
            Ok(format!(
                "step {step}'s block answered the same after 3 others"
            ))
        } else {
            Err(CheckFailure::Violation(format!(
                "step {step}'s block asked again got another answer: an answer must depend only on the seed, the step and the block"
            )))
        }
    })();
    checks.add("answer-depends-on-step-and-block", r);
    step += 4;

    // Malformed blocks: never answered, and the next valid block is.
    type Bad = (
        &'static str,
        Box<dyn Fn(&mut EegBlockHeader)>,
        Box<dyn Fn(u64, usize) -> f32>,
    );
    let seed = o.seed;
    let bad: Vec<Bad> = vec![
        (
            "ignores-wrong-run",
            Box::new(|h| h.header.run_id ^= 0x5a5a),
            Box::new(move |st, i| noise(seed, st, i)),
        ),
        (
            "ignores-wrong-version",
            Box::new(|h| h.header.version = 2),
            Box::new(move |st, i| noise(seed, st, i)),
        ),
        (
            "ignores-bad-magic",
            Box::new(|h| h.header.magic = 0x0bad_f00d),
            Box::new(move |st, i| noise(seed, st, i)),
        ),
        (
            "ignores-other-montage",
            Box::new(|h| h.channels -= 1),
            Box::new(move |st, i| noise(seed, st, i)),
        ),
        (
            "ignores-non-finite-samples",
            Box::new(|_| {}),
            Box::new(move |st, i| if i == 7 { f32::NAN } else { noise(seed, st, i) }),
        ),
    ];
    for (name, header, value) in bad {
        let b = block(step);
        let r = (|| {
            side.send(o, m, b, &*header, &|i| value(b.step, i))?;
            let got = side.collect(s, now_ns() + quiet, step)?;
            if got.iter().any(|(a, _)| a.header.step == step) {
                return Err(CheckFailure::Violation(format!(
                    "answered the malformed block of step {step}"
                )));
            }
            side.ask(o, m, s, b)
                .map(|_| "not answered; the next valid block was".to_string())
                .map_err(|e| e.after("survived the malformed block but then"))
        })();
        checks.add(name, r);
        step += 1;
    }

    // Orchestrator restart: the other side goes away and comes back.
    drop(side);
    std::thread::sleep(std::time::Duration::from_millis(50));
    let side = Side::open(&o.run, 1, m)?;
    let last = step - 1;
    let got = side.collect(s, now_ns() + o.timeout_ms * 500_000, last)?;
    checks.add(
        "orchestrator-restart-history",
        if got.iter().any(|(a, _)| a.header.step == last) {
            Ok(format!("the answer to step {last} was delivered from the history"))
        } else {
            Err(CheckFailure::Violation(format!(
                "no history sample (answer to step {last}) within {} ms: update the publisher's connections when subscribers change",
                o.timeout_ms / 2
            )))
        },
    );
    let r = side
        .ask(o, m, s, block(step))
        .map(|_| "answers the restarted orchestrator's blocks".to_string());
    checks.add("orchestrator-restart", r);
    Ok(lat)
}
