//! Restart decisions for one role's process: a pure state machine (no clock, no processes; the
//! caller passes monotonic nanoseconds), so every policy is unit-tested without spawning.
//!
//! Policies follow the usual supervisors (systemd, dora-rs): `never`, `on-failure` (a non-zero
//! exit or a signal), `always` (also after a clean exit while the run still needs the role).
//!
//! The restart budget is per time window: at most `max_restarts` restarts within any
//! `window_ms` (a sliding window over the exits that were restarted, counted at the exit's time,
//! so the bound is one on the fault schedule itself: a role whose process ends at most
//! `max_restarts` times within any `window_ms` is always restarted, whatever the run's length);
//! one more exit inside the window and the role stays down. The first restart after a quiet
//! period is immediate, later ones in the same window back off exponentially, capped.
//!
//! `restart-and-wait` restarts like `always`, and in a lockstep run the step loop also waits
//! for the role to come back instead of deciding without it (its fallback): with agents that
//! answer a state from the seed, the step and the state alone, the run then equals the
//! fault-free run. A paced run cannot wait (the schedule goes on), so there it is `always`.

use serde::{Deserialize, Serialize};
use thiserror::Error;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    Never,
    OnFailure,
    Always,
    /// The default: recovery that changes nothing in lockstep.
    #[default]
    RestartAndWait,
}

impl RestartPolicy {
    /// The policy's name in a fault config file.
    pub fn name(self) -> &'static str {
        match self {
            RestartPolicy::Never => "never",
            RestartPolicy::OnFailure => "on-failure",
            RestartPolicy::Always => "always",
            RestartPolicy::RestartAndWait => "restart-and-wait",
        }
    }

    /// Whether the step loop waits for the role (in lockstep) instead of using its fallback.
    pub fn waits(self) -> bool {
        self == RestartPolicy::RestartAndWait
    }
}

/// A restart policy name that names none.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown restart policy '{0}': expected never, on-failure, always or restart-and-wait")]
pub struct UnknownRestartPolicy(pub String);

impl std::str::FromStr for RestartPolicy {
    type Err = UnknownRestartPolicy;
    fn from_str(s: &str) -> Result<Self, UnknownRestartPolicy> {
        match s {
            "never" => Ok(RestartPolicy::Never),
            "on-failure" => Ok(RestartPolicy::OnFailure),
            "always" => Ok(RestartPolicy::Always),
            "restart-and-wait" => Ok(RestartPolicy::RestartAndWait),
            o => Err(UnknownRestartPolicy(o.to_string())),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisorConfig {
    pub restart: RestartPolicy,
    /// Restarts allowed within any `window_ms`; one more exit inside the window and the role
    /// stays down. A file that sets only `max_restarts` keeps the default 10 s window.
    pub max_restarts: u32,
    /// The length of the sliding window of `max_restarts`, ms (> 0).
    pub window_ms: u64,
    /// Delay before the second restart within the window; doubles for each further one.
    pub backoff_ms: u64,
    pub backoff_max_ms: u64,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        SupervisorConfig {
            restart: RestartPolicy::RestartAndWait,
            max_restarts: 5,
            window_ms: 10_000,
            backoff_ms: 10,
            backoff_max_ms: 1_000,
        }
    }
}

/// A restart policy that cannot work.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum SupervisorConfigError {
    #[error("window_ms must be > 0 (the restart budget is max_restarts within any window_ms)")]
    ZeroWindow,
    #[error("window_ms ({0}) is too large: at most {max} ms", max = MAX_WINDOW_MS)]
    HugeWindow(u64),
    #[error("max_restarts = 0 with restart = \"{0}\" would never restart: set max_restarts >= 1 or restart = \"never\"")]
    ZeroBudget(&'static str),
    #[error("backoff_max_ms ({max}) must be >= backoff_ms ({min})")]
    Backoff { min: u64, max: u64 },
}

/// The longest restart window: a day (longer windows only mean "per run").
pub const MAX_WINDOW_MS: u64 = 86_400_000;

impl SupervisorConfig {
    pub fn validate(&self) -> Result<(), SupervisorConfigError> {
        if self.window_ms == 0 {
            return Err(SupervisorConfigError::ZeroWindow);
        }
        if self.window_ms > MAX_WINDOW_MS {
            return Err(SupervisorConfigError::HugeWindow(self.window_ms));
        }
        if self.max_restarts == 0 && self.restart != RestartPolicy::Never {
            return Err(SupervisorConfigError::ZeroBudget(self.restart.name()));
        }
        if self.backoff_max_ms < self.backoff_ms {
            return Err(SupervisorConfigError::Backoff {
                min: self.backoff_ms,
                max: self.backoff_max_ms,
            });
        }
        Ok(())
    }
}

/// What to do after the role's process ended.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub enum Verdict {
    /// Start it again at the monotonic time `at_ns`; `attempt` counts restarts in the window.
    Restart { at_ns: u64, attempt: u32 },
    /// Leave it down; the scheme's fallback covers the role for the rest of the run.
    GiveUp { reason: String },
}

#[derive(Debug, Clone)]
pub struct Supervisor {
    cfg: SupervisorConfig,
    /// Exit times of the restarts inside the current window, oldest first.
    recent: std::collections::VecDeque<u64>,
    total: u32,
    /// When the current process went down (for time-back-in-loop).
    down_since_ns: Option<u64>,
}

const MS: u64 = 1_000_000;

impl Supervisor {
    pub fn new(cfg: SupervisorConfig) -> Supervisor {
        Supervisor {
            cfg,
            recent: Default::default(),
            total: 0,
            down_since_ns: None,
        }
    }

    pub fn config(&self) -> &SupervisorConfig {
        &self.cfg
    }

    /// Restarts so far.
    pub fn restarts(&self) -> u32 {
        self.total
    }

    /// The process ended at `now_ns`; `failure` is false for a clean exit (code 0).
    pub fn on_exit(&mut self, now_ns: u64, failure: bool) -> Verdict {
        self.down_since_ns = Some(now_ns);
        let wanted = match self.cfg.restart {
            RestartPolicy::Never => false,
            RestartPolicy::OnFailure => failure,
            RestartPolicy::Always | RestartPolicy::RestartAndWait => true,
        };
        if !wanted {
            return Verdict::GiveUp {
                reason: format!(
                    "restart policy {:?} after a {} exit",
                    self.cfg.restart,
                    if failure { "failed" } else { "clean" }
                ),
            };
        }
        let window = self.cfg.window_ms.saturating_mul(MS);
        while self
            .recent
            .front()
            .is_some_and(|t| now_ns.saturating_sub(*t) >= window)
        {
            self.recent.pop_front();
        }
        let in_window = u32::try_from(self.recent.len()).unwrap_or(u32::MAX);
        if in_window >= self.cfg.max_restarts {
            return Verdict::GiveUp {
                reason: format!(
                    "{} restarts within {} ms (max_restarts = {})",
                    in_window, self.cfg.window_ms, self.cfg.max_restarts
                ),
            };
        }
        let delay_ms = if in_window == 0 {
            0
        } else {
            let shift = (in_window - 1).min(32);
            self.cfg
                .backoff_ms
                .saturating_mul(1u64 << shift)
                .min(self.cfg.backoff_max_ms)
        };
        let at_ns = now_ns.saturating_add(delay_ms.saturating_mul(MS));
        // The exit's time, not the (backed-off) restart's: the budget then bounds the fault
        // schedule alone, and exits exactly `window / max_restarts` apart never exhaust it.
        self.recent.push_back(now_ns);
        self.total += 1;
        Verdict::Restart {
            at_ns,
            attempt: in_window + 1,
        }
    }

    /// A process of the role that nobody restarts (one found in the node registry, a swap's
    /// replacement) owes its first answer from `now_ns`: measured like a restart, but not one,
    /// so the restart budget and the backoff are untouched.
    pub fn on_replaced(&mut self, now_ns: u64) {
        self.down_since_ns = Some(now_ns);
    }

    /// The restarted process answered for the first time at `now_ns`: returns the time it was
    /// out of the loop (from the exit to this answer).
    pub fn on_back(&mut self, now_ns: u64) -> Option<u64> {
        self.down_since_ns.take().map(|t| now_ns.saturating_sub(t))
    }

    pub fn is_down(&self) -> bool {
        self.down_since_ns.is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(restart: RestartPolicy) -> SupervisorConfig {
        SupervisorConfig {
            restart,
            max_restarts: 3,
            window_ms: 1_000,
            backoff_ms: 10,
            backoff_max_ms: 25,
        }
    }

    #[test]
    fn policies() {
        let mut s = Supervisor::new(cfg(RestartPolicy::Never));
        assert!(matches!(s.on_exit(0, true), Verdict::GiveUp { .. }));
        let mut s = Supervisor::new(cfg(RestartPolicy::OnFailure));
        assert!(matches!(s.on_exit(0, false), Verdict::GiveUp { .. }));
        assert_eq!(
            s.on_exit(5, true),
            Verdict::Restart {
                at_ns: 5,
                attempt: 1
            }
        );
        let mut s = Supervisor::new(cfg(RestartPolicy::Always));
        assert!(matches!(s.on_exit(0, false), Verdict::Restart { .. }));
        assert_eq!(s.restarts(), 1);
        let mut s = Supervisor::new(cfg(RestartPolicy::RestartAndWait));
        assert!(matches!(s.on_exit(0, false), Verdict::Restart { .. }));
        assert!(RestartPolicy::RestartAndWait.waits());
        assert!(!RestartPolicy::Always.waits());
    }

    #[test]
    fn backoff_doubles_caps_and_gives_up_within_the_window() {
        let mut s = Supervisor::new(cfg(RestartPolicy::Always));
        let t0 = 1_000 * MS;
        assert_eq!(
            s.on_exit(t0, true),
            Verdict::Restart {
                at_ns: t0,
                attempt: 1
            }
        );
        assert_eq!(
            s.on_exit(t0 + MS, true),
            Verdict::Restart {
                at_ns: t0 + 11 * MS,
                attempt: 2
            }
        );
        // 20 ms capped at 25? 10 * 2 = 20 < 25.
        assert_eq!(
            s.on_exit(t0 + 20 * MS, true),
            Verdict::Restart {
                at_ns: t0 + 40 * MS,
                attempt: 3
            }
        );
        assert!(matches!(
            s.on_exit(t0 + 50 * MS, true),
            Verdict::GiveUp { .. }
        ));
        // After the window has slid past the old restarts, restarts are allowed again at once.
        let later = t0 + 2_000 * MS;
        assert_eq!(
            s.on_exit(later, true),
            Verdict::Restart {
                at_ns: later,
                attempt: 1
            }
        );
        assert_eq!(s.restarts(), 4);
    }

    /// The shipped chaos budget: 50 restarts within any 10 s, backoff up to 100 ms.
    fn chaos_budget() -> SupervisorConfig {
        SupervisorConfig {
            restart: RestartPolicy::RestartAndWait,
            max_restarts: 50,
            window_ms: 10_000,
            backoff_ms: 5,
            backoff_max_ms: 100,
        }
    }

    #[test]
    fn restarts_spread_out_never_exhaust_the_window() {
        // Exits exactly window / max_restarts apart (200 ms), for ten windows: every one is
        // restarted, whatever the backoff delayed the restarts by.
        let mut s = Supervisor::new(chaos_budget());
        let gap = 10_000 * MS / 50;
        for i in 0..500u64 {
            let v = s.on_exit(i * gap, true);
            assert!(matches!(v, Verdict::Restart { .. }), "exit {i}: {v:?}");
        }
        assert_eq!(s.restarts(), 500);
    }

    #[test]
    fn a_burst_exhausts_the_window() {
        // The case: 70 kills far faster than 50 per 10 s (one every 50 ms).
        let mut s = Supervisor::new(chaos_budget());
        let mut first_give_up = None;
        for i in 0..70u64 {
            if let Verdict::GiveUp { reason } = s.on_exit(i * 50 * MS, true) {
                assert!(reason.contains("50 restarts within 10000 ms"), "{reason}");
                first_give_up.get_or_insert(i);
            }
        }
        assert_eq!(first_give_up, Some(50));
        assert_eq!(s.restarts(), 50);
    }

    #[test]
    fn the_window_slides() {
        let mut c = chaos_budget();
        c.max_restarts = 3;
        c.window_ms = 1_000;
        let mut s = Supervisor::new(c);
        // A burst of three at 0, 1 and 2 ms fills the window.
        for t in [0, MS, 2 * MS] {
            assert!(matches!(s.on_exit(t, true), Verdict::Restart { .. }));
        }
        // Just inside the window of the first: refused.
        assert!(matches!(
            s.on_exit(1_000 * MS - 1, true),
            Verdict::GiveUp { .. }
        ));
        // Exactly one window after the first exit its slot is free again, and only it.
        assert!(matches!(
            s.on_exit(1_000 * MS, true),
            Verdict::Restart { .. }
        ));
        assert!(matches!(
            s.on_exit(1_000 * MS + 1, true),
            Verdict::GiveUp { .. }
        ));
        // One window after the second, the second's slot.
        assert!(matches!(
            s.on_exit(1_001 * MS, true),
            Verdict::Restart { .. }
        ));
    }

    #[test]
    fn a_replacement_is_not_a_restart() {
        let mut c = cfg(RestartPolicy::Always);
        c.max_restarts = 1;
        let mut s = Supervisor::new(c);
        s.on_replaced(0);
        assert!(s.is_down());
        assert_eq!(s.on_back(7), Some(7));
        // The budget of one is still whole, and the restart is not backed off.
        assert_eq!(
            s.on_exit(10, true),
            Verdict::Restart {
                at_ns: 10,
                attempt: 1
            }
        );
        assert_eq!(s.restarts(), 1);
    }

    #[test]
    fn cap_applies() {
        let mut c = cfg(RestartPolicy::Always);
        c.max_restarts = 10;
        let mut s = Supervisor::new(c);
        let mut last = 0;
        for i in 0..6 {
            if let Verdict::Restart { at_ns, .. } = s.on_exit(i * MS, true) {
                last = at_ns - i * MS;
            }
        }
        assert_eq!(last, 25 * MS);
    }

    #[test]
    fn time_back_in_loop() {
        let mut s = Supervisor::new(cfg(RestartPolicy::Always));
        assert_eq!(s.on_back(10), None);
        s.on_exit(100, true);
        assert!(s.is_down());
        assert_eq!(s.on_back(350), Some(250));
        assert!(!s.is_down());
    }

    #[test]
    fn validation_and_parsing() {
        assert!(SupervisorConfig::default().validate().is_ok());
        let c = SupervisorConfig {
            backoff_max_ms: 1,
            ..SupervisorConfig::default()
        };
        assert!(c
            .validate()
            .unwrap_err()
            .to_string()
            .contains("backoff_max_ms"));
        let z = SupervisorConfig {
            window_ms: 0,
            ..SupervisorConfig::default()
        };
        assert_eq!(z.validate(), Err(SupervisorConfigError::ZeroWindow));
        let huge = SupervisorConfig {
            window_ms: MAX_WINDOW_MS + 1,
            ..SupervisorConfig::default()
        };
        assert!(huge
            .validate()
            .unwrap_err()
            .to_string()
            .contains("window_ms"));
        let none = SupervisorConfig {
            max_restarts: 0,
            ..SupervisorConfig::default()
        };
        assert!(none
            .validate()
            .unwrap_err()
            .to_string()
            .contains("max_restarts = 0"));
        let never = SupervisorConfig {
            restart: RestartPolicy::Never,
            max_restarts: 0,
            ..SupervisorConfig::default()
        };
        assert!(never.validate().is_ok());
        for p in ["never", "on-failure", "always", "restart-and-wait"] {
            assert_eq!(p.parse::<RestartPolicy>().map(|r| r.name()), Ok(p));
        }
        assert_eq!("always".parse(), Ok(RestartPolicy::Always));
        assert_eq!(
            "restart-and-wait".parse(),
            Ok(RestartPolicy::RestartAndWait)
        );
        assert!("sometimes".parse::<RestartPolicy>().is_err());
    }
}
