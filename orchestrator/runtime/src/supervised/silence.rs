//! The one rule for a silent role, whichever it is (the environment, an agent, the EEG source)
//! and whatever the loop is waiting for (the first state, an answer, the state after the last
//! action): a pure function of what the loop knows of the role, so that the loop's waiting is
//! one state machine with a bound, tested here against simulated processes.
//!
//! The bound: a role the loop needs is either running and answering, or within `hang_ns` of its
//! last obligation, or being restarted. A stopped or hung process is killed (or, for an
//! environment whose policy does not restart it, continued by wall time), and a role restarted
//! [`RESTARTS_PER_STEP`] times at one step without the loop getting past that step is given up
//! for the step (an agent: its fallback decides it; the environment: the run fails with a
//! clear error). So a step waits at most `(RESTARTS_PER_STEP + 1) x (start-up + hang + backoff)`
//! per role, whatever the faults; the run's wall-clock bound is on top.

use crate::liveness::ProcState;

#[cfg(test)]
mod sim;

/// How many times a role may be restarted while the loop stays at one step before the loop
/// stops waiting for it at that step. A schedule of independent faults rarely hits a role
/// more than once per step; a role that fails again and again at the same step (it cannot get
/// its input, or it answers that input wrongly every time) would otherwise hold the run for
/// ever, since the restart budget counts per time window.
pub const RESTARTS_PER_STEP: u32 = 3;

/// What the loop knows of one role when something it owes is late.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Silence {
    /// The loop cannot go on without this role now: its state, or (restart-and-wait) its
    /// answer. A role the loop does not need is never acted upon.
    pub needed: bool,
    /// Its process (`None`: there is none; a restart is due or it was given up).
    pub process: Option<ProcState>,
    /// How long it has owed the loop something (0 when it owes nothing itself but is needed,
    /// e.g. the environment while the agents answer: only a stop is looked for then).
    pub silent_ns: u64,
    /// How long a running process may stay silent before it counts as hung (`u64::MAX`: its
    /// silence is no sign).
    pub hang_ns: u64,
    /// Restarts of the role since the loop reached the current step.
    pub restarts_here: u32,
    /// Its supervisor gave up on it.
    pub gave_up: bool,
    /// A stopped process is killed to be restarted (`false`: left stopped, continued by wall
    /// time: the environment under a policy that does not restart it).
    pub restart_stopped: bool,
}

/// What the loop does about a silent role.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Nothing: the loop does not need it, or it runs and may still answer.
    Fine,
    /// Keep waiting: it is being restarted.
    Wait,
    /// Kill it (stopped, or silent past `hang_ns`) so that its supervisor restarts it.
    Kill { stopped: bool },
    /// Stopped under a policy that keeps the process: its stop ends by wall time.
    ContinueByWallTime,
    /// Stop waiting for it at this step: its supervisor gave up, or it was restarted
    /// [`RESTARTS_PER_STEP`] times here.
    GiveUp,
}

/// The rule.
pub fn verdict(s: &Silence) -> Verdict {
    if !s.needed {
        return Verdict::Fine;
    }
    if s.gave_up {
        return Verdict::GiveUp;
    }
    let exhausted = s.restarts_here >= RESTARTS_PER_STEP;
    match s.process {
        // Dead: its pidfd reports it and the supervisor restarts it (or gives it up).
        None | Some(ProcState::Zombie | ProcState::Gone) if exhausted => Verdict::GiveUp,
        None | Some(ProcState::Zombie | ProcState::Gone) => Verdict::Wait,
        Some(ProcState::Stopped) if !s.restart_stopped => Verdict::ContinueByWallTime,
        Some(ProcState::Stopped) if exhausted => Verdict::GiveUp,
        Some(ProcState::Stopped) => Verdict::Kill { stopped: true },
        Some(_) if s.silent_ns >= s.hang_ns && exhausted => Verdict::GiveUp,
        Some(_) if s.silent_ns >= s.hang_ns => Verdict::Kill { stopped: false },
        Some(_) => Verdict::Fine,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const HANG: u64 = 2_000_000_000;

    fn needed(process: Option<ProcState>) -> Silence {
        Silence {
            needed: true,
            process,
            silent_ns: 0,
            hang_ns: HANG,
            restarts_here: 0,
            gave_up: false,
            restart_stopped: true,
        }
    }

    #[test]
    fn a_role_not_needed_is_left_alone() {
        for p in [None, Some(ProcState::Stopped), Some(ProcState::Running)] {
            let s = Silence {
                needed: false,
                silent_ns: HANG * 9,
                ..needed(p)
            };
            assert_eq!(verdict(&s), Verdict::Fine);
        }
    }

    #[test]
    fn dead_is_awaited_stopped_killed_running_awaited_until_it_hangs() {
        assert_eq!(verdict(&needed(None)), Verdict::Wait);
        assert_eq!(verdict(&needed(Some(ProcState::Zombie))), Verdict::Wait);
        assert_eq!(
            verdict(&needed(Some(ProcState::Stopped))),
            Verdict::Kill { stopped: true }
        );
        let mut s = needed(Some(ProcState::Running));
        s.silent_ns = HANG - 1;
        assert_eq!(verdict(&s), Verdict::Fine);
        s.silent_ns = HANG;
        assert_eq!(verdict(&s), Verdict::Kill { stopped: false });
    }

    #[test]
    fn an_environment_kept_stopped_is_continued_by_wall_time() {
        let s = Silence {
            restart_stopped: false,
            ..needed(Some(ProcState::Stopped))
        };
        assert_eq!(verdict(&s), Verdict::ContinueByWallTime);
    }

    #[test]
    fn restarts_at_one_step_are_bounded() {
        let mut s = needed(Some(ProcState::Stopped));
        s.restarts_here = RESTARTS_PER_STEP - 1;
        assert_eq!(verdict(&s), Verdict::Kill { stopped: true });
        s.restarts_here = RESTARTS_PER_STEP;
        assert_eq!(verdict(&s), Verdict::GiveUp);
        let mut s = needed(Some(ProcState::Running));
        s.silent_ns = HANG;
        s.restarts_here = RESTARTS_PER_STEP;
        assert_eq!(verdict(&s), Verdict::GiveUp);
        // Dead again after the last restart waited for: no more.
        let mut s = needed(None);
        s.restarts_here = RESTARTS_PER_STEP - 1;
        assert_eq!(verdict(&s), Verdict::Wait);
        s.restarts_here = RESTARTS_PER_STEP;
        assert_eq!(verdict(&s), Verdict::GiveUp);
        let s = Silence {
            gave_up: true,
            ..needed(None)
        };
        assert_eq!(verdict(&s), Verdict::GiveUp);
    }
}
