//! Resuming a restarted environment ([`EnvResume`]): the executed move of every decided step,
//! the environment's last state and snapshot, and the fast-forward of a restarted environment
//! to the current step (the environment is deterministic given its seed, so re-sending the
//! run's executed actions brings it to the state the dead one published last).

use crate::move_log::{MoveLog, MoveLogError};
use copilot_protocol::frames::StateFrame;
use copilot_protocol::snapshot::{EnvSnapshot, ResumeFile};
use std::path::{Path, PathBuf};

/// What resuming a restarted environment needs.
pub(super) struct EnvResume {
    /// Executed move code of every decided step (re-sent to fast-forward a restarted environment).
    executed: MoveLog,
    /// The last state the loop used from the current environment (for the resume check).
    last_state: Option<StateFrame>,
    /// A restarted environment is being fast-forwarded: re-send the actions below this step.
    forward_sent: Option<u64>,
    /// Since when the environment has not answered.
    stall_since: u64,
    /// The environment's last snapshot: a restarted environment resumes from it.
    snapshot: Option<EnvSnapshot>,
}

/// What a state frame of step `k` is while a restarted environment is fast-forwarded
/// (`forward_sent`: the next step whose logged action is still to send; `logged`: how many
/// steps the move log holds, the step it is fast-forwarded to).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum FastForward {
    /// A fast-forwarded step whose action has not been sent: send it.
    Send,
    /// A fast-forwarded step whose action was sent already (its history sample): ignore it.
    Skip,
    /// The environment has reached the run's current step: compare, then use the state.
    Reached,
}

impl EnvResume {
    /// Nothing executed yet; the environment's silence counts from `t0`.
    pub(super) fn new(t0: u64) -> EnvResume {
        EnvResume {
            executed: MoveLog::new(),
            last_state: None,
            forward_sent: None,
            stall_since: t0,
            snapshot: None,
        }
    }

    /// How many steps were decided (the step a restarted environment is brought to).
    pub(super) fn logged(&self) -> u64 {
        self.executed.len()
    }

    /// Step `step`'s action executes move `code`.
    pub(super) fn executed(&mut self, code: u8) {
        self.executed.push(code);
    }

    /// The executed move of step `k`, to fast-forward a restarted environment.
    pub(super) fn move_of(&mut self, k: u64) -> Result<Option<u8>, MoveLogError> {
        self.executed.get(k)
    }

    /// The environment's snapshot of step `s.step`: kept when the run has reached that step
    /// (`false`: a snapshot of a step the run never reached, refused).
    pub(super) fn snapshot(&mut self, s: EnvSnapshot) -> bool {
        if s.step > self.executed.len() {
            return false;
        }
        self.snapshot = Some(s);
        true
    }

    /// The step of the snapshot a restarted environment resumes from.
    pub(super) fn snapshot_step(&self) -> Option<u64> {
        self.snapshot.map(|s| s.step)
    }

    /// Write the environment's last snapshot to `path` for its restart (`None`: there is none,
    /// or it could not be written: the restarted environment then starts at step 0).
    pub(super) fn write_resume_file(&self, path: &Path, run_id: u64, seed: u64) -> Option<PathBuf> {
        let snapshot = self.snapshot?;
        let file = ResumeFile {
            run_id,
            seed,
            snapshot,
        };
        match file.save(path) {
            Ok(()) => Some(path.to_path_buf()),
            Err(e) => {
                tracing::warn!(error = %e, "writing the environment's resume file");
                None
            }
        }
    }

    /// A new environment process starts: fast-forward it from step 0.
    pub(super) fn restarted(&mut self) {
        self.forward_sent = Some(0);
    }

    /// Whether a restarted environment is being fast-forwarded.
    pub(super) fn forwarding(&self) -> bool {
        self.forward_sent.is_some()
    }

    /// What the state of step `k` is to the fast-forward (`None`: there is none, or the state
    /// is past it).
    pub(super) fn route(&self, k: u64) -> Option<FastForward> {
        forward_route(k, self.forward_sent, self.executed.len())
    }

    /// The logged action of step `k` was re-sent.
    pub(super) fn forwarded(&mut self, k: u64) {
        self.forward_sent = Some(k + 1);
    }

    /// The restarted environment reached the current step with `f`: the fast-forward ends.
    /// `true`: its state equals the one the dead environment published last (or the dead one
    /// died before publishing this step, its action decided but never executed: nothing to
    /// compare).
    pub(super) fn reached(&mut self, f: &StateFrame) -> bool {
        self.forward_sent = None;
        let k = f.header.step;
        self.last_state
            .filter(|old| old.header.step == k)
            .is_none_or(|old| same_state(&old, f))
    }

    /// The last state the loop used.
    pub(super) fn last_state(&self) -> Option<StateFrame> {
        self.last_state
    }

    /// The loop uses `f`, received at `rx`: the environment answered.
    pub(super) fn use_state(&mut self, f: StateFrame, rx: u64) {
        self.last_state = Some(f);
        self.stall_since = rx;
    }

    /// The last state the loop used is `f` (the run ends while collecting it).
    pub(super) fn keep_last_state(&mut self, f: StateFrame) {
        self.last_state = Some(f);
    }

    /// Whether the environment has published the state of step `step`.
    pub(super) fn reached_step(&self, step: u64) -> bool {
        self.last_state.is_some_and(|s| s.header.step == step)
    }

    /// Since when the environment has not answered.
    pub(super) fn stall_since(&self) -> u64 {
        self.stall_since
    }

    /// The environment's silence counts from `t` at the earliest (the action's send or
    /// release).
    pub(super) fn silent_from(&mut self, t: u64) {
        self.stall_since = self.stall_since.max(t);
    }

    /// The environment's silence counts from `t` (it was stopped, not slow).
    pub(super) fn continued(&mut self, t: u64) {
        self.stall_since = t;
    }
}

pub(super) fn forward_route(k: u64, forward_sent: Option<u64>, logged: u64) -> Option<FastForward> {
    let sent = forward_sent?;
    match k.cmp(&logged) {
        std::cmp::Ordering::Less if k >= sent => Some(FastForward::Send),
        std::cmp::Ordering::Less => Some(FastForward::Skip),
        std::cmp::Ordering::Equal => Some(FastForward::Reached),
        std::cmp::Ordering::Greater => None,
    }
}

/// Whether two state frames describe the same world (timestamps aside).
pub(super) fn same_state(a: &StateFrame, b: &StateFrame) -> bool {
    a.header.step == b.header.step
        && (a.player_x, a.player_y, a.target_x, a.target_y, a.size)
            == (b.player_x, b.player_y, b.target_x, b.target_y, b.size)
        && (a.has_invisible, a.invisible_x, a.invisible_y)
            == (b.has_invisible, b.invisible_x, b.invisible_y)
        && a.episode == b.episode
        && a.events == b.events
        && a.reward.to_bits() == b.reward.to_bits()
}

#[cfg(test)]
mod tests {
    use super::*;
    use copilot_protocol::geometry::{FullState, Observation, Pos};

    fn state(step: u64, player_x: i32) -> StateFrame {
        let full = FullState {
            obs: Observation {
                player: Pos::new(player_x, 2),
                target: Pos::new(3, 4),
                size: 16,
            },
            invisible: None,
        };
        StateFrame::new(7, step, &full, 1.0, 0, 2)
    }

    fn snapshot() -> EnvSnapshot {
        EnvSnapshot {
            step: 0,
            rng_word_pos: 0,
            player: Pos::new(1, 2),
            target: Pos::new(3, 4),
            invisible: None,
            episode: 1,
            reward: 0.0,
            events: 0,
        }
    }

    #[test]
    fn a_restarted_environment_is_fast_forwarded_up_to_the_logged_steps() {
        // No fast-forward in progress: nothing to say.
        assert_eq!(forward_route(3, None, 5), None);
        // Steps 0..5 logged, 2 already sent: 2, 3, 4 are sent, 0 and 1 are repeats.
        assert_eq!(forward_route(0, Some(2), 5), Some(FastForward::Skip));
        assert_eq!(forward_route(1, Some(2), 5), Some(FastForward::Skip));
        assert_eq!(forward_route(2, Some(2), 5), Some(FastForward::Send));
        assert_eq!(forward_route(4, Some(2), 5), Some(FastForward::Send));
        // Step 5 is the run's current step: reached.
        assert_eq!(forward_route(5, Some(5), 5), Some(FastForward::Reached));
        assert_eq!(forward_route(6, Some(5), 5), None);
    }

    #[test]
    fn the_same_world_whatever_the_clocks() {
        let a = state(5, 1);
        let mut b = a;
        b.header.sent_ns = 99;
        b.header.received_ns = 98;
        assert!(same_state(&a, &b));
        let mut c = a;
        c.reward = f32::from_bits(a.reward.to_bits() + 1);
        assert!(!same_state(&a, &c));
        let mut d = a;
        d.player_x += 1;
        assert!(!same_state(&a, &d));
        assert!(!same_state(&a, &state(6, 1)));
    }

    #[test]
    fn a_restart_replays_the_logged_moves_then_compares_the_state_reached() {
        let mut r = EnvResume::new(10);
        for code in [1, 2] {
            r.executed(code);
        }
        r.use_state(state(2, 1), 50);
        assert_eq!(r.stall_since(), 50);
        assert!(r.reached_step(2));
        assert!(!r.forwarding());
        assert_eq!(r.route(0), None);
        r.restarted();
        assert!(r.forwarding());
        assert_eq!(r.route(0), Some(FastForward::Send));
        assert_eq!(r.move_of(0).unwrap(), Some(1));
        r.forwarded(0);
        assert_eq!(r.route(0), Some(FastForward::Skip));
        assert_eq!(r.route(1), Some(FastForward::Send));
        r.forwarded(1);
        assert_eq!(r.route(2), Some(FastForward::Reached));
        assert!(r.reached(&state(2, 1)));
        assert!(!r.forwarding());
        r.restarted();
        assert!(!r.reached(&state(2, 9)), "a different world");
        // The dead environment never published step 3: nothing to compare.
        r.executed(3);
        assert!(r.reached(&state(3, 9)));
    }

    #[test]
    fn a_snapshot_of_a_step_not_reached_is_refused_and_silence_only_moves_on() {
        let mut r = EnvResume::new(10);
        let snap = |step| EnvSnapshot { step, ..snapshot() };
        assert!(r.snapshot(snap(0)));
        assert!(!r.snapshot(snap(1)));
        assert_eq!(r.snapshot_step(), Some(0));
        r.executed(0);
        assert!(r.snapshot(snap(1)));
        assert_eq!(r.snapshot_step(), Some(1));
        r.silent_from(5);
        assert_eq!(r.stall_since(), 10);
        r.silent_from(20);
        assert_eq!(r.stall_since(), 20);
        r.continued(15);
        assert_eq!(r.stall_since(), 15);
    }

    #[test]
    fn the_resume_file_holds_the_last_snapshot() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.envs");
        let mut r = EnvResume::new(0);
        assert_eq!(r.write_resume_file(&path, 7, 1), None, "no snapshot yet");
        assert!(r.snapshot(snapshot()));
        assert_eq!(r.write_resume_file(&path, 7, 1), Some(path.clone()));
        assert!(path.exists());
    }
}
