//! The silence rule against simulated processes: random fault schedules (stops, kills,
//! SIGTERMs and agents that answer with the wrong step, at any step including the first and the
//! last, overlapping, on every role) fed to a model of the loop's waiting, which must end
//! every run within a bound. The model is the loop's waiting in 1 ms ticks: the environment
//! publishes a state per action, agents answer states they have, a restarted agent gets its
//! input from the environment's history only while the environment runs (iceoryx2 delivers
//! history on the publisher's next update), SIGCONTs of stops come at a later step, and the
//! supervisor restarts after a backoff. With the old rule (the environment watched only while
//! the loop waits for its state) the same model hangs on the issue's schedule.

use super::{verdict, Silence, Verdict, RESTARTS_PER_STEP};
use crate::liveness::ProcState;
use proptest::prelude::*;

const INPUT_TIMEOUT: u64 = 20;
const HANG: u64 = 2_000;
const STARTUP: u64 = 30_000;
const BACKOFF: u64 = 5;
const SPAWN: u64 = 50;
const FORWARD: u64 = 100;
const ENV: usize = 3;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Kill,
    Term,
    /// SIGSTOP, SIGCONT this many steps later.
    Stop(u64),
    /// The role's next processes (this many) answer every state with the wrong step.
    Stale(u32),
}

#[derive(Debug, Clone, Copy)]
struct Fault {
    role: usize,
    step: u64,
    kind: Kind,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Proc {
    Running,
    Stopped,
    Dead,
}

#[derive(Debug, Clone, Copy)]
struct Role {
    proc: Proc,
    spawned: u64,
    /// Sent a frame since it was started (the start-up time no longer applies).
    in_loop: bool,
    /// Has the current step's input (an agent) / has executed the action (the environment).
    has_input: bool,
    answered: bool,
    restart_at: Option<u64>,
    cont_step: Option<u64>,
    cont_time: Option<u64>,
    stale_lives: u32,
    stale_now: bool,
    restarts_step: u64,
    restarts_here: u32,
    known_stopped: bool,
}

impl Role {
    fn new() -> Role {
        Role {
            proc: Proc::Running,
            spawned: 0,
            in_loop: false,
            has_input: false,
            answered: false,
            restart_at: None,
            cont_step: None,
            cont_time: None,
            stale_lives: 0,
            stale_now: false,
            restarts_step: 0,
            restarts_here: 0,
            known_stopped: false,
        }
    }

    fn ready(&self, now: u64) -> bool {
        self.proc == Proc::Running && now >= self.spawned + SPAWN
    }

    fn state(&self) -> Option<ProcState> {
        match self.proc {
            Proc::Running => Some(ProcState::Running),
            Proc::Stopped => Some(ProcState::Stopped),
            Proc::Dead => None,
        }
    }

    fn here(&self, step: u64) -> u32 {
        if self.restarts_step == step {
            self.restarts_here
        } else {
            0
        }
    }
}

#[derive(Debug, PartialEq, Eq)]
enum End {
    Done,
    /// The environment was given up: the run fails with a clear error.
    Failed,
    /// Still waiting at the simulation's horizon: a hang.
    Hung {
        step: u64,
    },
}

struct Sim {
    roles: [Role; 4],
    now: u64,
    step: u64,
    steps: u64,
    old_rule: bool,
    /// Collecting: when the state arrived, the deadline, given-up agents.
    collect: Option<(u64, u64, [bool; 3])>,
    /// Awaiting the state since.
    awaiting: u64,
    env_publish_at: Option<u64>,
    /// A stopped environment is killed to be restarted (else continued by wall time).
    env_restarts: bool,
    /// Steps an agent was given up at.
    giveups: u32,
}

impl Sim {
    fn new(steps: u64, old_rule: bool, env_restarts: bool) -> Sim {
        let mut s = Sim {
            roles: [Role::new(); 4],
            now: 0,
            step: 0,
            steps,
            old_rule,
            collect: None,
            awaiting: 0,
            env_publish_at: Some(SPAWN + 1),
            env_restarts,
            giveups: 0,
        };
        s.roles[ENV].has_input = true;
        s
    }

    fn kill(&mut self, r: usize) {
        let role = &mut self.roles[r];
        if role.proc == Proc::Dead {
            return;
        }
        role.proc = Proc::Dead;
        role.cont_step = None;
        role.cont_time = None;
        role.restart_at = Some(self.now + BACKOFF);
    }

    fn apply(&mut self, r: usize, v: Verdict) -> bool {
        match v {
            Verdict::Fine | Verdict::Wait => true,
            Verdict::Kill { .. } => {
                self.kill(r);
                true
            }
            Verdict::ContinueByWallTime => {
                let role = &mut self.roles[r];
                if !role.known_stopped {
                    role.known_stopped = true;
                    let steps = role
                        .cont_step
                        .map_or(1, |c| c.saturating_sub(self.step).max(1));
                    role.cont_time = Some(self.now + steps);
                }
                true
            }
            Verdict::GiveUp => false,
        }
    }

    fn silence(&self, r: usize, silent: u64, hang: u64, restart_stopped: bool) -> Silence {
        let role = &self.roles[r];
        Silence {
            needed: true,
            process: role.state(),
            silent_ns: silent,
            hang_ns: hang,
            // The old rule had no bound on restarts at one step.
            restarts_here: if self.old_rule {
                0
            } else {
                role.here(self.step)
            },
            gave_up: false,
            restart_stopped,
        }
    }

    fn hang_of(&self, r: usize) -> u64 {
        let role = &self.roles[r];
        if role.in_loop {
            HANG
        } else {
            STARTUP.max(HANG)
        }
    }

    fn inject(&mut self, f: &Fault) {
        let step = self.step;
        let role = &mut self.roles[f.role];
        match f.kind {
            Kind::Kill => self.kill(f.role),
            Kind::Term => {
                if role.proc != Proc::Dead {
                    self.kill(f.role);
                }
            }
            Kind::Stop(k) => {
                if role.proc == Proc::Running {
                    role.proc = Proc::Stopped;
                    role.cont_step = Some(step + k);
                }
            }
            Kind::Stale(n) => {
                role.stale_lives = role.stale_lives.saturating_add(n);
                if role.proc != Proc::Dead && !role.stale_now && role.stale_lives > 0 {
                    role.stale_lives -= 1;
                    role.stale_now = true;
                }
            }
        }
    }

    /// Processes: restarts, SIGCONTs by wall time, the environment's publication, history.
    fn processes(&mut self) {
        let now = self.now;
        let step = self.step;
        for r in 0..4 {
            let role = &mut self.roles[r];
            if role.restart_at.is_some_and(|t| now >= t) {
                role.restart_at = None;
                role.proc = Proc::Running;
                role.spawned = now;
                role.in_loop = false;
                role.answered = false;
                role.known_stopped = false;
                role.stale_now = role.stale_lives > 0;
                role.stale_lives = role.stale_lives.saturating_sub(1);
                if role.restarts_step != step {
                    role.restarts_step = step;
                    role.restarts_here = 0;
                }
                role.restarts_here += 1;
                if r == ENV {
                    // Fast-forwarded to the current step, then publishes its state.
                    role.has_input = true;
                    self.env_publish_at = Some(now + SPAWN + FORWARD);
                } else {
                    role.has_input = false;
                }
            }
            let role = &mut self.roles[r];
            if role.proc == Proc::Stopped && role.cont_time.is_some_and(|t| now >= t) {
                role.proc = Proc::Running;
                role.cont_time = None;
                role.cont_step = None;
                role.known_stopped = false;
            }
        }
        let env = self.roles[ENV];
        if let Some(t) = self.env_publish_at {
            if now >= t && env.ready(now) && env.has_input {
                self.env_publish_at = None;
                self.roles[ENV].in_loop = true;
                for r in 0..3 {
                    if self.roles[r].proc != Proc::Dead {
                        self.roles[r].has_input = true;
                    }
                }
                if self.collect.is_none() {
                    self.collect = Some((now, now + INPUT_TIMEOUT, [false; 3]));
                }
            }
        }
        // A restarted agent gets the state from the history while the environment runs.
        if env.proc == Proc::Running && self.collect.is_some() {
            for r in 0..3 {
                if self.roles[r].ready(now) {
                    self.roles[r].has_input = true;
                }
            }
        }
    }

    fn run(&mut self, schedule: &[Fault], horizon: u64) -> End {
        let mut injected_for = None;
        while self.now < horizon {
            self.processes();
            if let Some((state_at, deadline, given_up)) = self.collect {
                if self.step >= self.steps {
                    return End::Done;
                }
                if injected_for != Some(self.step) {
                    injected_for = Some(self.step);
                    let step = self.step;
                    for f in schedule.iter().filter(|f| f.step == step) {
                        self.inject(f);
                    }
                }
                for r in 0..3 {
                    let role = &mut self.roles[r];
                    if role.ready(self.now) && role.has_input && !role.answered {
                        // A stale process answers, with the wrong step: a late frame.
                        role.in_loop = true;
                        role.answered = !role.stale_now;
                    }
                }
                let missing: Vec<usize> = (0..3)
                    .filter(|&r| !self.roles[r].answered && !given_up[r])
                    .collect();
                let mut hold = false;
                let mut given = given_up;
                if !missing.is_empty() && self.now >= deadline {
                    for r in missing {
                        let silent = self.now - state_at.max(self.roles[r].spawned);
                        let v = verdict(&self.silence(r, silent, self.hang_of(r), true));
                        if self.apply(r, v) {
                            hold = true;
                        } else {
                            given[r] = true;
                            self.giveups += 1;
                        }
                    }
                    if hold && !self.old_rule {
                        let v = verdict(&self.silence(ENV, 0, u64::MAX, self.env_restarts));
                        if !self.apply(ENV, v) {
                            return End::Failed;
                        }
                    }
                    self.collect = Some((state_at, self.now + INPUT_TIMEOUT, given));
                } else if !missing.is_empty() {
                    hold = true;
                }
                if !hold {
                    // Decided: the action goes out, the next state is owed.
                    self.collect = None;
                    self.step += 1;
                    self.awaiting = self.now;
                    for r in 0..3 {
                        self.roles[r].answered = false;
                        self.roles[r].has_input = false;
                    }
                    self.env_publish_at = Some(self.now + 1);
                    for r in 0..4 {
                        let role = &mut self.roles[r];
                        if role.proc == Proc::Stopped
                            && role.cont_step.is_some_and(|c| self.step >= c)
                        {
                            role.proc = Proc::Running;
                            role.cont_step = None;
                            role.known_stopped = false;
                        }
                    }
                }
            } else {
                // Awaiting the state (the last one too).
                let silent = self.now - self.awaiting.max(self.roles[ENV].spawned);
                let at_end = self.step >= self.steps;
                if silent >= INPUT_TIMEOUT && !(self.old_rule && at_end) {
                    let v =
                        verdict(&self.silence(ENV, silent, self.hang_of(ENV), self.env_restarts));
                    if !self.apply(ENV, v) {
                        return End::Failed;
                    }
                }
            }
            self.now += 1;
        }
        End::Hung { step: self.step }
    }
}

/// The longest one step can wait under the rule: per role, the restarts it allows at a
/// step, each costing a start-up, a hang and a backoff; a stop's wall-time SIGCONT.
fn step_bound() -> u64 {
    let per_restart = STARTUP + HANG + BACKOFF + SPAWN + FORWARD + INPUT_TIMEOUT;
    4 * u64::from(RESTARTS_PER_STEP + 1) * per_restart
}

fn fault() -> impl Strategy<Value = Fault> {
    (
        0usize..4,
        0u64..12,
        prop_oneof![
            Just(Kind::Kill),
            Just(Kind::Term),
            (1u64..6).prop_map(Kind::Stop),
            (1u32..6).prop_map(Kind::Stale),
        ],
    )
        .prop_map(|(role, step, kind)| Fault { role, step, kind })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn no_fault_schedule_waits_without_a_bound(
        schedule in proptest::collection::vec(fault(), 0..8),
        env_restarts in any::<bool>(),
    ) {
        let steps = 12;
        let horizon = (steps + schedule.len() as u64 + 1) * step_bound();
        let mut sim = Sim::new(steps, false, env_restarts);
        let end = sim.run(&schedule, horizon);
        prop_assert!(end == End::Done || end == End::Failed, "{end:?} with {schedule:?}");
    }
}

#[test]
fn the_issues_livelock_schedule_hangs_the_old_rule_and_ends_under_the_new() {
    // `--stop td3@300+5 --stop env@301+5`, scaled: td3 stopped and killed at step 3, the
    // environment stopped while the restarted td3 waits for its input.
    let schedule = [
        Fault {
            role: 1,
            step: 3,
            kind: Kind::Stop(5),
        },
        Fault {
            role: 1,
            step: 3,
            kind: Kind::Kill,
        },
        Fault {
            role: ENV,
            step: 3,
            kind: Kind::Stop(5),
        },
    ];
    let horizon = 2 * step_bound();
    assert_eq!(Sim::new(10, false, true).run(&schedule, horizon), End::Done);
    assert!(matches!(
        Sim::new(10, true, true).run(&schedule, horizon),
        End::Hung { step: 3 }
    ));
}

#[test]
fn a_stopped_environment_after_the_last_action_ends_under_the_new_rule_only() {
    let schedule = [Fault {
        role: ENV,
        step: 4,
        kind: Kind::Stop(9),
    }];
    let horizon = 2 * step_bound();
    assert_eq!(Sim::new(5, false, true).run(&schedule, horizon), End::Done);
    assert!(matches!(
        Sim::new(5, true, true).run(&schedule, horizon),
        End::Hung { step: 5 }
    ));
}

#[test]
fn an_agent_that_always_answers_with_the_wrong_step_is_given_up_at_that_step() {
    // This process and the next RESTARTS_PER_STEP answer wrongly: step 2 is given up after
    // that many restarts, the next process answers step 3.
    let lives = RESTARTS_PER_STEP + 1;
    let schedule = [Fault {
        role: 2,
        step: 2,
        kind: Kind::Stale(lives),
    }];
    let mut sim = Sim::new(5, false, true);
    assert_eq!(sim.run(&schedule, 2 * step_bound()), End::Done);
    assert_eq!(sim.giveups, 1);
    // Under the old rule the same agent is restarted for ever (each restart is fresh, the
    // budget counts per window).
    let mut sim = Sim::new(5, true, true);
    let forever = [Fault {
        role: 2,
        step: 2,
        kind: Kind::Stale(u32::MAX),
    }];
    let end = sim.run(&forever, 2 * step_bound());
    assert!(
        matches!(end, End::Hung { step: 2 }),
        "{end:?} giveups {} now {} here {}",
        sim.giveups,
        sim.now,
        sim.roles[2].restarts_here
    );
}
