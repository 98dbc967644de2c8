//! Service names and QoS of a run. Every service lives under `copilot/<run>/`, so several runs
//! (and parallel tests) never collide, and every process opens every service with the same QoS
//! (iceoryx2 lets the creator fix the limits and refuses openers that ask for more).
//!
//! Each publish-subscribe service has an event service of the same name: a publisher sends,
//! then notifies; receivers sleep on the event and then drain the subscriber.

use crate::frames::Role;
use thiserror::Error;

#[derive(Debug, Error, PartialEq)]
pub enum RunNameError {
    #[error(
        "run name '{0}' is invalid: use 1-64 characters from A-Z a-z 0-9 - _ . that start with a \
         letter or a digit (e.g. session1-s03)"
    )]
    Invalid(String),
}

/// A validated run name: the `<run>` of `copilot/<run>/...` and of the run file `<run>.run`.
/// It starts with a letter or a digit: `.` and `..` would make hidden files (`..run`) and name
/// folders, and a leading `-` would reach the role processes as an option (`--run -x`).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct RunName(String);

impl RunName {
    pub fn new(s: &str) -> Result<RunName, RunNameError> {
        let ok = s.len() <= 64
            && s.bytes().next().is_some_and(|b| b.is_ascii_alphanumeric())
            && s.bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_' || b == b'.');
        if ok {
            Ok(RunName(s.to_string()))
        } else {
            Err(RunNameError::Invalid(s.to_string()))
        }
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The run id carried in every frame header: FNV-1a 64 of the name.
    pub fn run_id(&self) -> u64 {
        run_id(&self.0)
    }

    /// `copilot/<run>/<path>`.
    pub fn service(&self, spec: &ServiceSpec) -> String {
        format!("copilot/{}/{}", self.0, spec.path)
    }

    /// The iceoryx2 node name of a role's process.
    pub fn node_name(&self, role: Role) -> String {
        format!("copilot/{}/{}", self.0, role.name())
    }

    /// The prefix of every service and node of this run.
    pub fn prefix(&self) -> String {
        format!("copilot/{}/", self.0)
    }
}

impl std::fmt::Display for RunName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::str::FromStr for RunName {
    type Err = RunNameError;
    fn from_str(s: &str) -> Result<RunName, RunNameError> {
        RunName::new(s)
    }
}

/// FNV-1a 64 of a run name.
pub fn run_id(name: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in name.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// One publish-subscribe service (and its paired event service).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServiceSpec {
    /// Relative to `copilot/<run>/`.
    pub path: &'static str,
    pub publisher: Role,
    /// Who may subscribe: the information boundary is who is given which service.
    pub subscribers: &'static [Role],
}

/// QoS shared by every publish-subscribe service of a run.
pub mod qos {
    /// A late or restarted subscriber receives the last sample at once.
    pub const HISTORY: usize = 1;
    /// Holds a late frame of the previous step beside the current one.
    pub const SUBSCRIBER_BUFFER: usize = 4;
    /// Two, so that a replacement process can attach before the dead one is cleaned up.
    pub const MAX_PUBLISHERS: usize = 2;
    pub const MAX_SUBSCRIBERS: usize = 8;
    pub const MAX_NODES: usize = 16;
    pub const MAX_NOTIFIERS: usize = 4;
    pub const MAX_LISTENERS: usize = 8;
    /// Only event id 0 is ever notified. A listener drains one counter per possible id on every
    /// wake-up, and iceoryx2's default (255) made that scan the hottest user-space code of a step.
    pub const EVENT_ID_MAX_VALUE: usize = 1;
    /// Safe overflow: the newest sample replaces the oldest, a dead subscriber never blocks
    /// its publisher.
    pub const SAFE_OVERFLOW: bool = true;
}

pub const STATE: ServiceSpec = ServiceSpec {
    path: "env/state",
    publisher: Role::Env,
    // The EEG source plays the simulated human's brain: it sees what the human sees.
    subscribers: &[Role::Human, Role::Orchestrator, Role::Eeg],
};
pub const OBSERVATION: ServiceSpec = ServiceSpec {
    path: "env/observation",
    publisher: Role::Env,
    subscribers: &[Role::Td3, Role::Blocker],
};
pub const HUMAN: ServiceSpec = ServiceSpec {
    path: "human/command",
    publisher: Role::Human,
    subscribers: &[Role::Orchestrator],
};
pub const TD3: ServiceSpec = ServiceSpec {
    path: "td3/action",
    publisher: Role::Td3,
    subscribers: &[Role::Orchestrator],
};
pub const BLOCKER: ServiceSpec = ServiceSpec {
    path: "blocker/risk",
    publisher: Role::Blocker,
    subscribers: &[Role::Orchestrator],
};
pub const ACTION: ServiceSpec = ServiceSpec {
    path: "orchestrator/action",
    publisher: Role::Orchestrator,
    subscribers: &[Role::Env],
};
/// The environment's snapshot after each state, for resuming a restarted environment.
pub const ENV_SNAPSHOT: ServiceSpec = ServiceSpec {
    path: "env/snapshot",
    publisher: Role::Env,
    subscribers: &[Role::Orchestrator],
};
/// Raw EEG blocks, source -> online human (a slice service with the block header as its user
/// header; see [`crate::eeg`]). Not in [`ALL`]: only runs with an EEG source open it, and its
/// payload type differs from the frames'.
pub const EEG: ServiceSpec = ServiceSpec {
    path: "eeg/block",
    publisher: Role::Eeg,
    subscribers: &[Role::Human],
};
pub const TELEMETRY: ServiceSpec = ServiceSpec {
    path: "orchestrator/telemetry",
    publisher: Role::Orchestrator,
    subscribers: &[],
};

pub const ALL: [ServiceSpec; 8] = [
    STATE,
    OBSERVATION,
    HUMAN,
    TD3,
    BLOCKER,
    ACTION,
    TELEMETRY,
    ENV_SNAPSHOT,
];

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn names_and_boundary() {
        let r = RunName::new("t-1.a_b").unwrap();
        assert_eq!(r.service(&STATE), "copilot/t-1.a_b/env/state");
        assert!(!OBSERVATION.subscribers.contains(&Role::Human));
        assert!(!STATE.subscribers.contains(&Role::Td3));
        assert!(!STATE.subscribers.contains(&Role::Blocker));
        assert_ne!(run_id("a"), run_id("b"));
        assert!(RunName::new("").is_err());
        assert!(RunName::new("a/b").is_err());
        assert!(RunName::new(&"x".repeat(65)).is_err());
        assert!(RunName::new(&"x".repeat(64)).is_ok());
    }

    #[test]
    fn names_that_are_paths_or_options_are_refused() {
        for bad in [".", "..", ".hidden", "-x", "--run", "_a"] {
            let e = RunName::new(bad).unwrap_err();
            assert!(
                e.to_string().contains("start with a letter or a digit"),
                "{bad}: {e}"
            );
        }
        assert!(RunName::new("9lives").is_ok());
        assert!(RunName::new("a..b").is_ok());
    }

    proptest! {
        #[test]
        fn run_names_never_escape_their_prefix(s in "\\PC{0,80}") {
            if let Ok(r) = RunName::new(&s) {
                prop_assert!(!r.as_str().contains('/'));
                prop_assert!(!r.as_str().starts_with(['.', '-', '_']));
                prop_assert!(r.service(&ACTION).starts_with(&r.prefix()));
            }
        }
    }
}
