//! Conformance of an agent (human, TD3, blocker): the suite publishes the agent's input as the
//! environment would and reads its answers as the orchestrator would.

use super::{harness_node, wait_for_node, CheckFailure, Checks, Options, Subject};
use copilot_env::{EnvConfig, EnvVariant, GridEnv, StepInfo};
use copilot_ipc::{self as ipc, now_ns, Channel, Receiver, Sender};
use copilot_protocol::frames::{
    BlockerFrame, Frame, FrameHeader, HumanFrame, ObservationFrame, Role, StateFrame, Td3Frame,
};
use copilot_protocol::geometry::Move;
use copilot_protocol::services::{self, RunName, ServiceSpec};
use copilot_protocol::step::step_frames;
use copilot_protocol::validate::{check_timing, Expect, Timing};
use rand::Rng;

/// What the suite needs to know about a role's frames.
trait Io {
    type In: Channel;
    type Out: Channel + PartialEq;
    const INPUT: ServiceSpec;
    const OUTPUT: ServiceSpec;
    fn input(run_id: u64, step: u64, env: &GridEnv, info: &StepInfo) -> Self::In;
    /// The frame checks of docs/PROTOCOL.md for this answer.
    fn valid(out: &Self::Out, run_id: u64) -> Result<(), CheckFailure>;
    /// Corrupt an input's payload so that it must be rejected (NaN / out of range).
    fn garbage(f: &mut Self::In);
}

/// The frames the environment would publish (the one builder every transport uses).
fn frames(
    run_id: u64,
    step: u64,
    env: &GridEnv,
    info: &StepInfo,
) -> (StateFrame, ObservationFrame) {
    step_frames(
        run_id,
        step,
        &env.full_state(),
        info,
        env.config().invisible_reward,
        env.episode(),
    )
}

struct HumanIo;
impl Io for HumanIo {
    type In = StateFrame;
    type Out = HumanFrame;
    const INPUT: ServiceSpec = services::STATE;
    const OUTPUT: ServiceSpec = services::HUMAN;
    fn input(run_id: u64, step: u64, env: &GridEnv, info: &StepInfo) -> StateFrame {
        frames(run_id, step, env, info).0
    }
    fn valid(out: &HumanFrame, run_id: u64) -> Result<(), CheckFailure> {
        out.output(run_id)
            .map(|_| ())
            .map_err(|e| CheckFailure::Violation(e.to_string()))
    }
    fn garbage(f: &mut StateFrame) {
        f.reward = f32::NAN;
        f.player_x = -7;
    }
}

struct Td3Io;
impl Io for Td3Io {
    type In = ObservationFrame;
    type Out = Td3Frame;
    const INPUT: ServiceSpec = services::OBSERVATION;
    const OUTPUT: ServiceSpec = services::TD3;
    fn input(run_id: u64, step: u64, env: &GridEnv, info: &StepInfo) -> ObservationFrame {
        frames(run_id, step, env, info).1
    }
    fn valid(out: &Td3Frame, run_id: u64) -> Result<(), CheckFailure> {
        out.output(run_id)
            .map(|_| ())
            .map_err(|e| CheckFailure::Violation(e.to_string()))
    }
    fn garbage(f: &mut ObservationFrame) {
        f.reward = f32::NAN;
        f.size = 0;
    }
}

struct BlockerIo;
impl Io for BlockerIo {
    type In = ObservationFrame;
    type Out = BlockerFrame;
    const INPUT: ServiceSpec = services::OBSERVATION;
    const OUTPUT: ServiceSpec = services::BLOCKER;
    fn input(run_id: u64, step: u64, env: &GridEnv, info: &StepInfo) -> ObservationFrame {
        Td3Io::input(run_id, step, env, info)
    }
    fn valid(out: &BlockerFrame, run_id: u64) -> Result<(), CheckFailure> {
        out.output(run_id)
            .map(|_| ())
            .map_err(|e| CheckFailure::Violation(e.to_string()))
    }
    fn garbage(f: &mut ObservationFrame) {
        Td3Io::garbage(f)
    }
}

/// The other side of the agent's services: one node with the input sender and the answer
/// receiver (dropped and re-created for the orchestrator-restart check).
struct Side<I: Io> {
    rx: Receiver<I::Out>,
    tx: Sender<I::In>,
    _node: ipc::channel::IpcNode,
}

/// The frames `rx` receives, each with the time it was taken, until `until_ns` or until `stop`
/// says so; the subject's death ends the wait with its failure. Both agent suites (states and
/// EEG blocks in) collect answers this way.
pub(crate) fn collect_answers<T: Channel>(
    rx: &Receiver<T>,
    s: &mut Subject,
    until_ns: u64,
    mut stop: impl FnMut(&T) -> bool,
) -> Result<Vec<(T, u64)>, CheckFailure> {
    let mut got = Vec::new();
    loop {
        let mut done = false;
        rx.drain(|f| {
            let t = now_ns();
            if !done {
                done = stop(&f);
            }
            got.push((f, t));
        })
        .map_err(CheckFailure::harness("read the answers"))?;
        if done {
            return Ok(got);
        }
        s.alive()?;
        let now = now_ns();
        if now >= until_ns {
            return Ok(got);
        }
        copilot_ipc::wait::listener_wait(rx.listener(), until_ns - now, 50_000_000)
            .map_err(CheckFailure::harness("wait for answers"))?;
    }
}

impl<I: Io> Side<I> {
    fn open(run: &RunName, generation: u32) -> Result<Side<I>, CheckFailure> {
        let node = harness_node(run, generation)?;
        let rx = Receiver::<I::Out>::open(&node, run, &I::OUTPUT)
            .map_err(CheckFailure::harness("open the answer service"))?;
        let tx = Sender::<I::In>::open(&node, run, &I::INPUT)
            .map_err(CheckFailure::harness("open the input service"))?;
        Ok(Side {
            rx,
            tx,
            _node: node,
        })
    }

    /// Answers received until `until_ns` or until `stop` says so.
    fn collect(
        &self,
        s: &mut Subject,
        until_ns: u64,
        stop: impl FnMut(&I::Out) -> bool,
    ) -> Result<Vec<(I::Out, u64)>, CheckFailure> {
        collect_answers(&self.rx, s, until_ns, stop)
    }

    /// Send `f` and wait for its answer (re-sending once: iceoryx2 0.10 can drop the first
    /// sample between a fresh publisher and an older subscriber). Returns the answer and the
    /// input's send stamp.
    fn ask(
        &self,
        s: &mut Subject,
        f: I::In,
        timeout_ns: u64,
    ) -> Result<(I::Out, u64, u64), CheckFailure> {
        let step = f.header().step;
        for attempt in 0..2 {
            let sent = self
                .tx
                .send(f)
                .map_err(CheckFailure::harness("send the input"))?;
            let until = now_ns()
                + if attempt == 0 {
                    timeout_ns / 4
                } else {
                    timeout_ns
                };
            // The answer of this step, whatever its stamps: they are judged by the one rule
            // (`answer_timing`), not by matching `answers_ns` here.
            let got = self.collect(s, until, |a| a.header().step == step)?;
            if let Some((a, t)) = got.into_iter().find(|(a, _)| a.header().step == step) {
                return Ok((a, sent, t));
            }
        }
        Err(CheckFailure::Violation(format!(
            "no answer to step {step} within {} ms",
            timeout_ns / 1_000_000
        )))
    }
}

/// The suite's verdict on the stamps of an answer to `step` taken at `taken_ns`, the previous
/// step's answer having been taken at `prev_ns` (the suite's start at the first step): the
/// orchestrator's rule, [`check_timing`], with `prev` where the suite ends a step (as the
/// orchestrator ends one by sending its action once it has the answers).
pub(crate) fn answer_timing(
    h: &FrameHeader,
    step: u64,
    prev_ns: u64,
    taken_ns: u64,
) -> Result<(), CheckFailure> {
    let e = Expect {
        step,
        not_before_ns: prev_ns,
        now_ns: taken_ns,
    };
    match check_timing(h, &e) {
        Ok(Timing::Current) => Ok(()),
        Ok(Timing::Late) => Err(CheckFailure::Violation(format!(
            "step {step}: the answer carries the earlier step {}",
            h.step
        ))),
        Err(r) => Err(CheckFailure::Violation(format!(
            "step {step}: timestamps rejected ({r}): an answer needs prev <= answers_ns <= received_ns <= sent_ns <= now (docs/PROTOCOL.md)"
        ))),
    }
}

/// Makes a valid frame invalid in one way.
type Corrupt<T> = Box<dyn Fn(&mut T)>;

pub(crate) fn fmt_us(v: &[f64]) -> String {
    let s = copilot_runfile::latency::percentiles(v);
    format!("p50 {:.0} us, max {:.0} us", s.p50, s.max)
}

fn suite<I: Io>(
    o: &Options,
    s: &mut Subject,
    checks: &mut Checks,
) -> Result<Vec<f64>, CheckFailure> {
    let run_id = o.run.run_id();
    let timeout = o.timeout_ms * 1_000_000;
    let quiet = o.quiet_ms * 1_000_000;
    let side = Side::<I>::open(&o.run, 0)?;
    let node = wait_for_node(o, s);
    if !checks.add("starts", node) {
        return Ok(Vec::new());
    }
    let mut env = GridEnv::new(EnvConfig::new(EnvVariant::Invisible), o.seed)
        .map_err(CheckFailure::harness("build the environment of the inputs"))?;
    let mut rng = copilot_protocol::seed::stream(o.seed, "conformance");
    let mut info = StepInfo::default();
    let mut step = 0u64;
    let mut lat = Vec::new();
    let mut advance = |env: &mut GridEnv, info: &mut StepInfo| {
        let m = Move::ALL[rng.random_range(0..4)];
        *info = env.step_action(Some(m));
    };

    // Normal steps.
    let mut failures = Vec::new();
    let mut prev_ns = now_ns();
    for _ in 0..o.steps {
        let f = I::input(run_id, step, &env, &info);
        match side.ask(s, f, timeout) {
            Ok((a, sent, t)) => {
                if let Err(e) = I::valid(&a, run_id) {
                    failures.push(CheckFailure::Violation(format!(
                        "step {step}: invalid answer: {e}"
                    )));
                }
                if let Err(e) = answer_timing(a.header(), step, prev_ns, t) {
                    failures.push(e);
                }
                prev_ns = t;
                lat.push(t.saturating_sub(sent) as f64 / 1_000.0);
            }
            Err(e) => failures.push(e),
        }
        if failures.len() > 3 {
            break;
        }
        step += 1;
        advance(&mut env, &mut info);
    }
    checks.add(
        "answers-steps",
        match CheckFailure::joined(failures) {
            None => Ok(format!("{} steps answered, {}", o.steps, fmt_us(&lat))),
            Some(e) => Err(e),
        },
    );

    // The answer to an input depends on the seed, the step and the input alone, never on what
    // the agent saw before (docs/PROTOCOL.md, "Faults": a restarted agent must answer as the
    // first one would have): the same input of the same step, asked again after three others,
    // gets the same answer.
    let r = (|| {
        let probe = step;
        let (first, _, _) = side.ask(s, I::input(run_id, probe, &env, &info), timeout)?;
        let (mut e2, mut i2) = (env.clone(), info);
        for k in 1..=3 {
            advance(&mut e2, &mut i2);
            side.ask(s, I::input(run_id, probe + k, &e2, &i2), timeout)?;
        }
        let (mut again, _, _) = side.ask(s, I::input(run_id, probe, &env, &info), timeout)?;
        *again.header_mut() = *first.header();
        if again == first {
            Ok(format!(
                "step {probe} answered the same after steps {}..={}",
                probe + 1,
                probe + 3
            ))
        } else {
            Err(CheckFailure::Violation(format!(
                "step {probe} asked again after other steps got another answer: the answer must depend only on the seed, the step and the input"
            )))
        }
    })();
    checks.add("answer-depends-on-step-and-input", r);
    step += 4;
    for _ in 0..4 {
        advance(&mut env, &mut info);
    }

    // Bad inputs: none may be answered, and the agent must answer the next valid input.
    let bad: Vec<(&str, Corrupt<I::In>)> = vec![
        (
            "ignores-wrong-run",
            Box::new(|f: &mut I::In| f.header_mut().run_id ^= 0x5a5a),
        ),
        (
            "ignores-wrong-version",
            Box::new(|f: &mut I::In| f.header_mut().version = 2),
        ),
        (
            "ignores-bad-magic",
            Box::new(|f: &mut I::In| f.header_mut().magic = 0x0bad_f00d),
        ),
        (
            "ignores-garbage-fields",
            Box::new(|f: &mut I::In| I::garbage(f)),
        ),
    ];
    for (name, corrupt) in bad {
        let mut f = I::input(run_id, step, &env, &info);
        corrupt(&mut f);
        side.tx
            .send(f)
            .map_err(CheckFailure::harness("send the input"))?;
        // No valid input of this step was sent yet: an answer of it answers the bad input.
        let got = side.collect(s, now_ns() + quiet, |a| a.header().step == step)?;
        let answered = got.iter().any(|(a, _)| a.header().step == step);
        let r = if answered {
            Err(CheckFailure::Violation(format!(
                "answered the bad input of step {step}"
            )))
        } else {
            let good = I::input(run_id, step, &env, &info);
            side.ask(s, good, timeout)
                .map(|_| "not answered; the next valid input was".to_string())
                .map_err(|e| e.after("survived the bad input but then"))
        };
        checks.add(name, r);
        step += 1;
        advance(&mut env, &mut info);
    }

    // Out of order: a newer step, then an older one. An agent may answer both, but every
    // answer must carry the step of the input it answers, and it must go on answering.
    let newer = I::input(run_id, step + 5, &env, &info);
    let older = I::input(run_id, step, &env, &info);
    let r = (|| {
        let (a1, _, _) = side.ask(s, newer, timeout)?;
        let before_older = now_ns();
        side.tx
            .send(older)
            .map_err(CheckFailure::harness("send the input"))?;
        // An answer stamped after the older input was sent answers it (the timestamp rule's
        // `prev <= answers_ns`): it must carry the older step.
        let got = side.collect(s, now_ns() + quiet, |a| a.header().step == step)?;
        for (a, _) in &got {
            if a.header().answers_ns >= before_older && a.header().step != step {
                return Err(CheckFailure::Violation(format!(
                    "answered step {step} with step {}",
                    a.header().step
                )));
            }
        }
        if a1.header().step != step + 5 {
            return Err(CheckFailure::violation(
                "answer of the newer step carries another step",
            ));
        }
        let next = I::input(run_id, step + 6, &env, &info);
        side.ask(s, next, timeout)?;
        Ok(format!(
            "older step {} (answers echo their input's step)",
            if !got.iter().any(|(a, _)| a.header().step == step) {
                "ignored"
            } else {
                "answered"
            }
        ))
    })();
    checks.add("survives-out-of-order-step", r);
    step += 7;
    advance(&mut env, &mut info);

    // Orchestrator restart: the other side disappears and a new one appears.
    drop(side);
    // A restarted orchestrator is away for at least a process start; without this pause the
    // subscriber count could go down and up between two of the agent's idle checks.
    std::thread::sleep(std::time::Duration::from_millis(50));
    let side = Side::<I>::open(&o.run, 1)?;
    // The last answer (to step - 1) must reach the new subscriber from the history without a
    // new input: iceoryx2 delivers it when the publisher next updates its connections, which
    // an idle agent has to do by itself.
    let last = step - 1;
    let got = side.collect(s, now_ns() + timeout / 2, |a| a.header().step == last)?;
    checks.add(
        "orchestrator-restart-history",
        if got.iter().any(|(a, _)| a.header().step == last) {
            Ok(format!("the answer to step {last} was delivered from the history"))
        } else {
            Err(CheckFailure::Violation(format!(
                "no history sample (answer to step {last}) within {} ms: update the publisher's connections when subscribers change",
                o.timeout_ms / 2
            )))
        },
    );
    let r = (|| {
        s.alive()?;
        let f = I::input(run_id, step, &env, &info);
        let (a, _, _) = side.ask(s, f, timeout)?;
        I::valid(&a, run_id)?;
        Ok("answers the restarted orchestrator".to_string())
    })();
    checks.add("orchestrator-restart", r);
    Ok(lat)
}

pub(super) fn run(
    o: &Options,
    s: &mut Subject,
    checks: &mut Checks,
) -> Result<Vec<f64>, CheckFailure> {
    match o.role {
        Role::Human => suite::<HumanIo>(o, s, checks),
        Role::Td3 => suite::<Td3Io>(o, s, checks),
        Role::Blocker => suite::<BlockerIo>(o, s, checks),
        r => Err(CheckFailure::Harness {
            what: "run the agent suite",
            detail: format!("{r} is not an agent"),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use copilot_protocol::frames::FrameKind;
    use copilot_runtime::supervised::answer_timing as orchestrator_timing;

    /// The previous step ended at 10 us (the orchestrator's action, the suite's last answer),
    /// the input of step 7 was sent at 20 us; the answer was taken at 40 us.
    const PREV: u64 = 10_000;
    const INPUT_SENT: u64 = 20_000;
    const TAKEN: u64 = 40_000;

    fn answer(step: u64, answers_ns: u64, sent_ns: u64) -> FrameHeader {
        let mut h = FrameHeader::new(Role::Td3, FrameKind::Td3, 1, step);
        h.answers_ns = answers_ns;
        h.received_ns = answers_ns.max(INPUT_SENT);
        h.sent_ns = sent_ns;
        h
    }

    /// Both verdicts on one answer: (the suite accepts, the orchestrator uses it).
    fn verdicts(h: &FrameHeader) -> (bool, bool) {
        let suite = answer_timing(h, 7, PREV, TAKEN).is_ok();
        let orch = orchestrator_timing(h, 7, PREV, TAKEN) == Ok(Timing::Current);
        (suite, orch)
    }

    #[test]
    fn suite_and_orchestrator_agree_on_the_timestamp_rule() {
        let cases = [
            // Exactly on time: answers the input's send stamp.
            ("on time", answer(7, INPUT_SENT, 30_000), true),
            // 1 us before the input's send, still after the previous step ended.
            ("1 us early", answer(7, INPUT_SENT - 1_000, 30_000), true),
            // Exactly at the previous step's end: the inclusive edge.
            ("at prev", answer(7, PREV, 30_000), true),
            // 1 us before the previous step ended: cannot answer this step's input.
            ("1 us before prev", answer(7, PREV - 1_000, 30_000), false),
            // Sent after the suite / orchestrator took it.
            (
                "sent after taken",
                answer(7, INPUT_SENT, TAKEN + 1_000),
                false,
            ),
            // An answer of the previous step: not this step's answer for either.
            ("late step", answer(6, INPUT_SENT, 30_000), false),
        ];
        for (name, h, accepted) in cases {
            let (suite, orch) = verdicts(&h);
            assert_eq!(suite, orch, "{name}: suite {suite}, orchestrator {orch}");
            assert_eq!(suite, accepted, "{name}");
        }
    }

    #[test]
    fn a_rejected_stamp_names_the_rule() {
        let h = answer(7, PREV - 1_000, 30_000);
        let Err(CheckFailure::Violation(msg)) = answer_timing(&h, 7, PREV, TAKEN) else {
            panic!("an answer older than prev must be a violation");
        };
        assert!(msg.contains("stale-timestamp"), "{msg}");
        assert!(msg.contains("prev <= answers_ns"), "{msg}");
    }
}
