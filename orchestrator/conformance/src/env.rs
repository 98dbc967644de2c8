//! Conformance of an environment: the suite plays the orchestrator (sends actions, reads the
//! state and observation) and checks the grid rules that every implementation shares.

use super::{harness_node, wait_for_node, CheckFailure, Checks, Options, Subject};
use copilot_ipc::{self as ipc, now_ns, Receiver, Sender};
use copilot_protocol::frames::{
    events, ActionFrame, FrameHeader, FrameKind, ObservationFrame, Role, StateFrame,
};
use copilot_protocol::geometry::Move;
use copilot_protocol::services::{self, RunName};
use rand::Rng;

/// Makes a valid action invalid in one way.
type Corrupt = Box<dyn Fn(&mut ActionFrame)>;

struct Side {
    state: Receiver<StateFrame>,
    obs: Receiver<ObservationFrame>,
    action: Sender<ActionFrame>,
    _node: ipc::channel::IpcNode,
}

impl Side {
    fn open(run: &RunName, generation: u32) -> Result<Side, CheckFailure> {
        let node = harness_node(run, generation)?;
        Ok(Side {
            state: Receiver::open(&node, run, &services::STATE)
                .map_err(CheckFailure::harness("open the state service"))?,
            obs: Receiver::open(&node, run, &services::OBSERVATION)
                .map_err(CheckFailure::harness("open the observation service"))?,
            action: Sender::open(&node, run, &services::ACTION)
                .map_err(CheckFailure::harness("open the action service"))?,
            _node: node,
        })
    }

    /// Wait until the state and the observation of `step` are in (or `until_ns`).
    fn wait_step(
        &self,
        s: &mut Subject,
        step: u64,
        until_ns: u64,
    ) -> Result<(Option<StateFrame>, Option<ObservationFrame>), CheckFailure> {
        let mut st = None;
        let mut ob = None;
        loop {
            self.state
                .drain(|f| {
                    if f.header.step == step {
                        st = Some(f);
                    }
                })
                .map_err(CheckFailure::harness("read the state"))?;
            self.obs
                .drain(|f| {
                    if f.header.step == step {
                        ob = Some(f);
                    }
                })
                .map_err(CheckFailure::harness("read the observation"))?;
            if st.is_some() && ob.is_some() {
                return Ok((st, ob));
            }
            s.alive()?;
            let now = now_ns();
            if now >= until_ns {
                return Ok((st, ob));
            }
            copilot_ipc::wait::listener_wait(self.state.listener(), until_ns - now, 20_000_000)
                .map_err(CheckFailure::harness("wait for the state"))?;
            self.obs
                .consume_events()
                .map_err(CheckFailure::harness("read the observation's events"))?;
        }
    }

    fn act(&self, run_id: u64, step: u64, m: Option<Move>) -> Result<u64, CheckFailure> {
        let f = ActionFrame {
            header: FrameHeader::new(Role::Orchestrator, FrameKind::Action, run_id, step),
            executed: ActionFrame::encode_move(m),
            layer: 0,
            authority: 2,
            vetoed: 0,
            unguarded: 0,
            scheme: 0,
            missing: 0,
            pad0: 0,
            release_at_ns: 0,
        };
        self.send(f)
    }

    fn send(&self, f: ActionFrame) -> Result<u64, CheckFailure> {
        self.action
            .send(f)
            .map_err(CheckFailure::harness("send the action"))
    }
}

/// The state and observation of one step agree, and the observation hides the invisible
/// target.
fn consistent(st: &StateFrame, ob: &ObservationFrame, run_id: u64) -> Result<(), CheckFailure> {
    let full = st
        .full_state(run_id)
        .map_err(|e| CheckFailure::Violation(format!("state: {e}")))?;
    let o = ob
        .observation(run_id)
        .map_err(|e| CheckFailure::Violation(format!("observation: {e}")))?;
    if o != full.obs {
        return Err(CheckFailure::Violation(format!(
            "observation {o:?} differs from the state's {:?}",
            full.obs
        )));
    }
    if ob.events & !events::OBSERVATION_MASK != 0 {
        return Err(CheckFailure::violation(
            "the observation carries invisible-target events",
        ));
    }
    if st.episode != ob.episode {
        return Err(CheckFailure::violation(
            "state and observation disagree on the episode",
        ));
    }
    Ok(())
}

/// The player moved by `m`, unless the move failed (crossed the boundary) or the episode reset.
fn moved(before: &StateFrame, after: &StateFrame, m: Option<Move>) -> Result<(), CheckFailure> {
    let (dx, dy) = match m {
        Some(m) => {
            let p = copilot_protocol::geometry::Pos::new(0, 0).step(m);
            (p.x, p.y)
        }
        None => (0, 0),
    };
    let expect = (before.player_x + dx, before.player_y + dy);
    let got = (after.player_x, after.player_y);
    if got == expect || after.events & events::FAIL != 0 || after.episode != before.episode {
        Ok(())
    } else {
        Err(CheckFailure::Violation(format!(
            "player at {got:?} after {m:?} from ({}, {}); expected {expect:?}",
            before.player_x, before.player_y
        )))
    }
}

pub(super) fn run(
    o: &Options,
    s: &mut Subject,
    checks: &mut Checks,
) -> Result<Vec<f64>, CheckFailure> {
    let run_id = o.run.run_id();
    let timeout = o.timeout_ms * 1_000_000;
    let quiet = o.quiet_ms * 1_000_000;
    let side = Side::open(&o.run, 0)?;
    let node = wait_for_node(o, s);
    if !checks.add("starts", node) {
        return Ok(Vec::new());
    }
    let (st, ob) = side.wait_step(s, 0, now_ns() + timeout)?;
    let mut cur = match (st, ob) {
        (Some(st), Some(ob)) => match consistent(&st, &ob, run_id) {
            Ok(()) => {
                checks.add(
                    "publishes-step-0",
                    Ok("state and observation of step 0".into()),
                );
                st
            }
            Err(e) => {
                checks.add("publishes-step-0", Err(e));
                return Ok(Vec::new());
            }
        },
        (st, ob) => {
            checks.add(
                "publishes-step-0",
                Err(CheckFailure::Violation(format!(
                    "state {} / observation {} of step 0 within {} ms",
                    if st.is_some() { "seen" } else { "missing" },
                    if ob.is_some() { "seen" } else { "missing" },
                    o.timeout_ms
                ))),
            );
            return Ok(Vec::new());
        }
    };
    let mut rng = copilot_protocol::seed::stream(o.seed, "conformance-env");
    let mut lat = Vec::new();
    let mut step = 0u64;

    // One valid step: send the action, expect the next state, check the move.
    let one = |side: &Side,
               s: &mut Subject,
               cur: &mut StateFrame,
               step: &mut u64,
               m: Option<Move>|
     -> Result<f64, CheckFailure> {
        let sent = side.act(run_id, *step, m)?;
        let (st, ob) = side.wait_step(s, *step + 1, now_ns() + timeout)?;
        let (Some(st), Some(ob)) = (st, ob) else {
            return Err(CheckFailure::Violation(format!(
                "no state/observation of step {} within {} ms",
                *step + 1,
                o.timeout_ms
            )));
        };
        consistent(&st, &ob, run_id)?;
        moved(cur, &st, m)?;
        if st.header.answers_ns != sent {
            return Err(CheckFailure::Violation(format!(
                "state of step {} does not carry the action's sent_ns",
                *step + 1
            )));
        }
        let us = (now_ns() - sent) as f64 / 1_000.0;
        *cur = st;
        *step += 1;
        Ok(us)
    };

    let mut failures = Vec::new();
    for _ in 0..o.steps {
        let m = if rng.random_range(0..10) == 0 {
            None
        } else {
            Some(Move::ALL[rng.random_range(0..4)])
        };
        match one(&side, s, &mut cur, &mut step, m) {
            Ok(us) => lat.push(us),
            Err(e) => {
                failures.push(e);
                break;
            }
        }
    }
    if !checks.add(
        "executes-steps",
        match CheckFailure::joined(failures) {
            None => Ok(format!("{} actions executed by the grid rules", o.steps)),
            Some(e) => Err(e),
        },
    ) {
        return Ok(lat);
    }

    let bad: Vec<(&str, Corrupt)> = vec![
        (
            "ignores-wrong-run",
            Box::new(|f: &mut ActionFrame| f.header.run_id ^= 0x5a5a),
        ),
        (
            "ignores-wrong-version",
            Box::new(|f: &mut ActionFrame| f.header.version = 2),
        ),
        (
            "ignores-bad-magic",
            Box::new(|f: &mut ActionFrame| f.header.magic = 0),
        ),
        (
            "ignores-out-of-range-move",
            Box::new(|f: &mut ActionFrame| f.executed = 7),
        ),
        (
            "ignores-wrong-sender",
            Box::new(|f: &mut ActionFrame| f.header.role = Role::Td3 as u8),
        ),
        (
            "ignores-future-step",
            Box::new(|f: &mut ActionFrame| f.header.step += 3),
        ),
    ];
    for (name, corrupt) in bad {
        let mut f = ActionFrame {
            header: FrameHeader::new(Role::Orchestrator, FrameKind::Action, run_id, step),
            executed: Move::Up as u8,
            layer: 0,
            authority: 2,
            vetoed: 0,
            unguarded: 0,
            scheme: 0,
            missing: 0,
            pad0: 0,
            release_at_ns: 0,
        };
        corrupt(&mut f);
        side.send(f)?;
        let (st, _) = side.wait_step(s, step + 1, now_ns() + quiet)?;
        let r = if st.is_some() {
            Err(CheckFailure::Violation(format!(
                "advanced to step {} on the bad action (a frame that must be ignored)",
                step + 1
            )))
        } else {
            let m = Some(Move::ALL[rng.random_range(0..4)]);
            one(&side, s, &mut cur, &mut step, m)
                .map(|_| "not executed; the next valid action was".to_string())
                .map_err(|e| e.after("after the bad action"))
        };
        let stop = r.is_err();
        checks.add(name, r);
        if stop {
            // The environment's step is now out of the suite's sync: the rest would only repeat
            // this failure.
            return Ok(lat);
        }
    }

    // A past step's action (a late duplicate) must not execute again.
    let before = cur;
    side.act(run_id, step.saturating_sub(1), Some(Move::Up))?;
    let (st, _) = side.wait_step(s, step + 1, now_ns() + quiet)?;
    let r = if st.is_some() {
        Err(CheckFailure::violation("executed an action of a past step"))
    } else {
        one(&side, s, &mut cur, &mut step, Some(Move::Down))
            .map(|_| "ignored; the next valid action executed".into())
    };
    checks.add("ignores-past-step", r);
    let _ = before;

    // Orchestrator restart: the new subscriber sees the last state from the history, and the
    // run continues from it.
    drop(side);
    // A restarted orchestrator is away for at least a process start; without this pause the
    // subscriber count could go down and up between two of the agent's idle checks.
    std::thread::sleep(std::time::Duration::from_millis(50));
    let side = Side::open(&o.run, 1)?;
    let r = (|| {
        let (st, _) = side.wait_step(s, step, now_ns() + timeout)?;
        let st = st.ok_or_else(|| {
            CheckFailure::Violation(format!(
                "the restarted orchestrator did not get the last state (step {step}) from the history"
            ))
        })?;
        if (st.player_x, st.player_y) != (cur.player_x, cur.player_y) {
            return Err(CheckFailure::violation(
                "the history state differs from the last published one",
            ));
        }
        one(&side, s, &mut cur, &mut step, Some(Move::Left))?;
        Ok(format!("resumed at step {step} from the published history"))
    })();
    checks.add("orchestrator-restart", r);
    Ok(lat)
}
