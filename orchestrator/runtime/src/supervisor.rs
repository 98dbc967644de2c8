//! Restart decisions for one role's process: a pure state machine (no clock, no processes; the
//! caller passes monotonic nanoseconds), so every policy is unit-tested without spawning.
//!
//! Policies follow the usual supervisors (systemd, dora-rs): `never`, `on-failure` (a non-zero
//! exit or a signal), `always` (also after a clean exit while the run still needs the role). At
//! most `max_restarts` restarts within a sliding `window`; the first restart after a quiet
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
    /// Restarts allowed within `window_ms`; one more and the role stays down.
    pub max_restarts: u32,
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
    #[error("window_ms must be > 0")]
    ZeroWindow,
    #[error("backoff_max_ms ({max}) must be >= backoff_ms ({min})")]
    Backoff { min: u64, max: u64 },
}

impl SupervisorConfig {
    pub fn validate(&self) -> Result<(), SupervisorConfigError> {
        if self.window_ms == 0 {
            return Err(SupervisorConfigError::ZeroWindow);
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
    /// Times of the restarts inside the current window, oldest first.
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
        self.recent.push_back(at_ns);
        self.total += 1;
        Verdict::Restart {
            at_ns,
            attempt: in_window + 1,
        }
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
        assert_eq!("always".parse(), Ok(RestartPolicy::Always));
        assert_eq!(
            "restart-and-wait".parse(),
            Ok(RestartPolicy::RestartAndWait)
        );
        assert!("sometimes".parse::<RestartPolicy>().is_err());
    }
}
