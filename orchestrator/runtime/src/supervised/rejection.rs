//! Rejected frames: who sent them, whether one is the agent's own answer to the step being
//! collected, and their events, summed per step.
//!
//! Any process of the user can publish on a run's services (a stale process of an earlier run,
//! a test injector, a bug). A rejected frame is counted by reason and by sender, and only a
//! frame that is the agent's own answer to the step ends the wait for that agent: a frame of
//! another run, of another step, or from a process that is not the agent's never removes the
//! answer the agent is about to give.

use copilot_ipc::Origin;
use copilot_protocol::frames::{FrameHeader, Role};
use copilot_protocol::validate::Reason;
use std::collections::HashMap;

/// The process a rejected frame came from: its pid, `None` where iceoryx2 could not tell (the
/// publisher left before the frame was looked at).
pub(super) type SenderPid = Option<u32>;

/// The sender as the report names it: the pid, or `unknown`.
pub(super) fn sender_name(s: SenderPid) -> String {
    s.map_or_else(|| "unknown".into(), |p| p.to_string())
}

/// Publisher -> process, looked up once per publisher (a look-up reads the service's publisher
/// list; a flood of frames from one publisher costs one).
#[derive(Default)]
pub(super) struct Senders {
    known: HashMap<Origin, SenderPid>,
}

/// Publishers remembered at most: each restart of a role makes a new one.
const MAX_KNOWN: usize = 64;

impl Senders {
    pub(super) fn pid(
        &mut self,
        origin: Origin,
        lookup: impl FnOnce(Origin) -> SenderPid,
    ) -> SenderPid {
        if let Some(&p) = self.known.get(&origin) {
            return p;
        }
        let p = lookup(origin);
        if self.known.len() >= MAX_KNOWN {
            self.known.clear();
        }
        // A publisher not found may be one that has not registered yet: asked again next time.
        if p.is_some() {
            self.known.insert(origin, p);
        }
        p
    }
}

/// Whether a rejected frame with header `h` from `sender` is the agent's own answer to `step`
/// of run `run_id`, whose process is `agent_pid`: sent by that process, carrying this run's id
/// and this step. Only such a frame makes the agent missing at once (its answer to this state is
/// that frame; waiting would not change it). The header's fields are read as they are, whatever
/// was wrong with the frame (a bad magic, a non-finite value, implausible timestamps).
pub(super) fn own_answer(
    sender: SenderPid,
    agent_pid: Option<i32>,
    h: &FrameHeader,
    run_id: u64,
    step: u64,
) -> bool {
    let ours = match (sender, agent_pid) {
        (Some(s), Some(a)) => i64::from(s) == i64::from(a),
        _ => false,
    };
    ours && h.run_id == run_id && h.step == step
}

/// Rejections of one role, reason and sender since the last flush, and the steps they claimed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Rejections {
    pub role: Role,
    pub reason: Reason,
    pub sender: SenderPid,
    pub frames: u32,
    pub first_step: u64,
    pub last_step: u64,
}

impl Rejections {
    /// The event's detail: how many frames, of which steps, from whom.
    pub(super) fn detail(&self) -> String {
        let steps = if self.first_step == self.last_step {
            format!("step {}", self.first_step)
        } else {
            format!("steps {}..{}", self.first_step, self.last_step)
        };
        let from = self
            .sender
            .map_or_else(|| "an unknown sender".into(), |p| format!("pid {p}"));
        format!(
            "{}: {} frame(s) claiming {steps} from {from}",
            self.reason.name(),
            self.frames
        )
    }
}

/// Rejections summed until the loop writes them (once per step): a flood of foreign frames
/// makes one event per step and sender, not one per frame.
#[derive(Default)]
pub(super) struct Pending {
    rows: Vec<Rejections>,
}

impl Pending {
    pub(super) fn add(&mut self, role: Role, reason: Reason, sender: SenderPid, frame_step: u64) {
        let same = |r: &&mut Rejections| r.role == role && r.reason == reason && r.sender == sender;
        if let Some(r) = self.rows.iter_mut().find(same) {
            r.frames = r.frames.saturating_add(1);
            r.first_step = r.first_step.min(frame_step);
            r.last_step = r.last_step.max(frame_step);
            return;
        }
        self.rows.push(Rejections {
            role,
            reason,
            sender,
            frames: 1,
            first_step: frame_step,
            last_step: frame_step,
        });
    }

    pub(super) fn take(&mut self) -> Vec<Rejections> {
        std::mem::take(&mut self.rows)
    }

    pub(super) fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use copilot_protocol::frames::FrameKind;

    fn header(run: u64, step: u64) -> FrameHeader {
        FrameHeader::new(Role::Td3, FrameKind::Td3, run, step)
    }

    #[test]
    fn only_the_agents_process_answering_this_step_of_this_run_is_its_answer() {
        assert!(own_answer(Some(7), Some(7), &header(1, 5), 1, 5));
        // Another process, an unknown one, or no process known for the agent.
        assert!(!own_answer(Some(8), Some(7), &header(1, 5), 1, 5));
        assert!(!own_answer(None, Some(7), &header(1, 5), 1, 5));
        assert!(!own_answer(Some(7), None, &header(1, 5), 1, 5));
        // The agent's own process, but another run or another step.
        assert!(!own_answer(Some(7), Some(7), &header(2, 5), 1, 5));
        assert!(!own_answer(Some(7), Some(7), &header(1, 6), 1, 5));
        assert!(!own_answer(Some(7), Some(7), &header(1, 4), 1, 5));
        assert!(!own_answer(Some(7), Some(7), &header(1, 1_000_005), 1, 5));
    }

    #[test]
    fn a_publisher_is_looked_up_once() {
        let mut s = Senders::default();
        let mut calls = 0;
        for _ in 0..5 {
            let p = s.pid(Origin(3), |_| {
                calls += 1;
                Some(42)
            });
            assert_eq!(p, Some(42));
        }
        assert_eq!(calls, 1);
        // One not found is asked again (it may not have registered yet).
        assert_eq!(s.pid(Origin(4), |_| None), None);
        assert_eq!(s.pid(Origin(4), |_| Some(9)), Some(9));
        assert_eq!(sender_name(Some(9)), "9");
        assert_eq!(sender_name(None), "unknown");
    }

    #[test]
    fn rejections_are_summed_per_role_reason_and_sender() {
        let mut p = Pending::default();
        p.add(Role::Td3, Reason::WrongRun, Some(9), 4);
        p.add(Role::Td3, Reason::WrongRun, Some(9), 6);
        p.add(Role::Td3, Reason::WrongRun, None, 5);
        p.add(Role::Td3, Reason::WrongStep, Some(9), 1_000_004);
        p.add(Role::Blocker, Reason::WrongRun, Some(9), 4);
        let rows = p.take();
        assert!(p.is_empty());
        assert_eq!(rows.len(), 4);
        assert_eq!(
            (rows[0].frames, rows[0].first_step, rows[0].last_step),
            (2, 4, 6)
        );
        assert_eq!(
            rows[0].detail(),
            "wrong-run: 2 frame(s) claiming steps 4..6 from pid 9"
        );
        assert_eq!(
            rows[1].detail(),
            "wrong-run: 1 frame(s) claiming step 5 from an unknown sender"
        );
    }
}
