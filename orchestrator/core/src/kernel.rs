//! The step kernel that every multi-process loop runs (the supervised runtime and the UDS
//! baseline): the answers taken for a step -> the decision -> the action frame and the step's
//! record. The loops differ in how they collect answers and move frames, never in what they
//! decide or publish.

use crate::decision_tree::{decide, Decision, StepInputs, TreeConfig};
use crate::evaluator::StepRecord;
use crate::scheme::Scheme;
use copilot_env::StepInfo;
use copilot_protocol::frames::{ActionFrame, FrameHeader, FrameKind, Role, StateFrame};
use copilot_protocol::geometry::FullState;

/// What decides a run's steps: its run id (in every frame header), scheme and tree.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kernel {
    pub run_id: u64,
    pub scheme: Scheme,
    pub tree: TreeConfig,
}

/// The state a step answers and when it arrived.
#[derive(Debug, Clone, Copy)]
pub struct Answering<'a> {
    pub state: &'a StateFrame,
    /// The orchestrator's monotonic clock when the state arrived.
    pub received_ns: u64,
}

/// One decided step: what to publish and what to record.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decided {
    pub action: ActionFrame,
    /// The step with its decision; `info` is the default until the next state reports it.
    pub record: StepRecord,
}

impl Kernel {
    /// Decide step `step` of the state `at` from the agents' answers (`None`: missing, the
    /// decision tree's per-role fallbacks decide). `missing` has bit `i` set for each agent of
    /// `Role::AGENTS` that did not answer; `release_at_ns` is the paced release time (0:
    /// lockstep, execute on arrival).
    pub fn step(
        &self,
        step: u64,
        at: Answering<'_>,
        full: FullState,
        inputs: StepInputs,
        missing: u8,
        release_at_ns: u64,
    ) -> Decided {
        let decision = decide(self.scheme, &self.tree, &inputs);
        let action = self.action(
            step,
            ActionFrame::encode_move(decision.executed),
            Some(&decision),
            missing,
            at,
            release_at_ns,
        );
        Decided {
            action,
            record: StepRecord {
                step,
                state: full,
                inputs,
                decision,
                info: StepInfo::default(),
            },
        }
    }

    /// The action frame of step `step` executing `executed` (a move code). `decision` is the
    /// decision that chose it, or `None` for an action re-sent to fast-forward a restarted environment
    /// (its layer, authority and flags are then 0).
    pub fn action(
        &self,
        step: u64,
        executed: u8,
        decision: Option<&Decision>,
        missing: u8,
        at: Answering<'_>,
        release_at_ns: u64,
    ) -> ActionFrame {
        let mut header = FrameHeader::new(Role::Orchestrator, FrameKind::Action, self.run_id, step);
        header.answers_ns = at.state.header.sent_ns;
        header.received_ns = at.received_ns;
        ActionFrame {
            header,
            executed,
            layer: decision.map_or(0, |d| d.layer as u8),
            authority: decision.map_or(0, |d| d.authority as u8),
            vetoed: decision.map_or(0, |d| u8::from(d.vetoed)),
            unguarded: decision.map_or(0, |d| u8::from(d.unguarded)),
            scheme: self.scheme.code(),
            missing,
            pad0: 0,
            release_at_ns,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use copilot_protocol::agent::{BlockerOutput, MachineOutput};
    use copilot_protocol::geometry::{Move, Observation, Pos};

    fn full() -> FullState {
        FullState {
            obs: Observation {
                player: Pos::new(3, 3),
                target: Pos::new(9, 3),
                size: 16,
            },
            invisible: Some(Pos::new(1, 1)),
        }
    }

    fn state(step: u64) -> StateFrame {
        let mut s = StateFrame::new(7, step, &full(), 0.5, 0, 1);
        s.header.sent_ns = 1_000;
        s
    }

    #[test]
    fn the_action_carries_the_decision_the_state_it_answers_and_what_was_missing() {
        let k = Kernel {
            run_id: 7,
            scheme: Scheme::ALL[3],
            tree: TreeConfig::default(),
        };
        let inputs = StepInputs {
            human: None,
            td3: Some(MachineOutput {
                action: Move::Right,
                proto: [0.0, 1.0, 0.0, 0.0],
            }),
            blocker: Some(BlockerOutput::from_risk([0.9, 0.1, 0.1, 0.1], 0.5)),
        };
        let s = state(4);
        let at = Answering {
            state: &s,
            received_ns: 1_500,
        };
        let d = k.step(4, at, full(), inputs, 0b001, 9_000);
        let want = decide(k.scheme, &k.tree, &inputs);
        assert_eq!(d.record.decision, want);
        assert_eq!(d.record.step, 4);
        assert_eq!(d.record.state, full());
        assert_eq!(d.record.info, StepInfo::default());
        assert_eq!(d.action.executed(7), Ok(want.executed));
        assert_eq!(d.action.header.step, 4);
        assert_eq!(d.action.header.answers_ns, 1_000);
        assert_eq!(d.action.header.received_ns, 1_500);
        assert_eq!(d.action.missing, 0b001);
        assert_eq!(d.action.release_at_ns, 9_000);
        assert_eq!(d.action.scheme, k.scheme.code());
        assert_eq!(d.action.layer, want.layer as u8);
        assert_eq!(d.action.authority, want.authority as u8);
        assert_eq!(d.action.unguarded, u8::from(want.unguarded));
        // Another run's kernel cannot be read as this run's.
        assert!(d.action.executed(8).is_err());
    }

    #[test]
    fn a_fast_forward_action_has_no_decision_fields() {
        let k = Kernel {
            run_id: 7,
            scheme: Scheme::ALL[0],
            tree: TreeConfig::default(),
        };
        let s = state(2);
        let code = ActionFrame::encode_move(Some(Move::Up));
        let at = Answering {
            state: &s,
            received_ns: 0,
        };
        let a = k.action(2, code, None, 0, at, 0);
        assert_eq!(a.executed(7), Ok(Some(Move::Up)));
        assert_eq!((a.layer, a.authority, a.vetoed, a.unguarded), (0, 0, 0, 0));
    }
}
