//! Fault-tolerance settings of a run, as data (config/faults/*.toml, in the spirit of dora-rs'
//! per-node `restart_policy` / health-check / input-timeout settings):
//!
//! ```toml
//! input_timeout_ms = 50        # per-step deadline for each agent's answer
//! health_check_ms = 200        # iceoryx2 Node::list scan for processes we did not spawn
//! blocker_missing = "halt"     # or "unguarded"
//! [defaults]                   # supervisor settings of every role
//! restart = "restart-and-wait" # never | on-failure | always | restart-and-wait
//! max_restarts = 5            # restarts within any window_ms; one more and the role stays down
//! window_ms = 10000            # the sliding window (default 10000 when a file sets only max_restarts)
//! backoff_ms = 10
//! backoff_max_ms = 1000
//! [roles.td3]                  # per-role overrides (env, human, td3, blocker)
//! restart = "always"
//! ```

use crate::supervisor::{RestartPolicy, SupervisorConfig};
use copilot_core::decision_tree::BlockerMissing;
use copilot_protocol::frames::Role;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;
use thiserror::Error;

/// Why a fault configuration was refused; each says where (the file, the table) and what.
#[derive(Debug, Error)]
pub enum FaultConfigError {
    #[error("{0}")]
    Toml(String),
    #[error("input_timeout_ms must be > 0")]
    ZeroTimeout,
    /// A table (`[defaults]`, `[roles.NAME]`) holds a bad value.
    #[error("[{table}]: {detail}")]
    Table { table: String, detail: String },
    #[error("reading fault config {path}: {detail}")]
    Read { path: String, detail: String },
    /// Any of the above, in the file `path`.
    // `inner` is printed in the message, so it is not also reported as a source.
    #[error("fault config {path}: {inner} (see config/faults/default.toml for the format)")]
    InFile {
        path: String,
        inner: Box<FaultConfigError>,
    },
}

impl FaultConfigError {
    fn table(table: impl Into<String>, detail: impl ToString) -> FaultConfigError {
        FaultConfigError::Table {
            table: table.into(),
            detail: detail.to_string(),
        }
    }
}

#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
struct RoleOverride {
    restart: Option<RestartPolicy>,
    max_restarts: Option<u32>,
    window_ms: Option<u64>,
    backoff_ms: Option<u64>,
    backoff_max_ms: Option<u64>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileForm {
    #[serde(default = "default_timeout")]
    input_timeout_ms: u64,
    #[serde(default = "default_health")]
    health_check_ms: u64,
    #[serde(default)]
    blocker_missing: BlockerMissing,
    #[serde(default)]
    defaults: SupervisorConfig,
    #[serde(default)]
    roles: BTreeMap<String, RoleOverride>,
}

fn default_timeout() -> u64 {
    50
}
fn default_health() -> u64 {
    200
}

#[derive(Debug, Clone, PartialEq)]
pub struct FaultConfig {
    pub input_timeout_ms: u64,
    pub health_check_ms: u64,
    pub blocker_missing: BlockerMissing,
    pub roles: BTreeMap<Role, SupervisorConfig>,
}

impl Default for FaultConfig {
    fn default() -> Self {
        FaultConfig::parse("").unwrap_or_else(|_| FaultConfig {
            input_timeout_ms: default_timeout(),
            health_check_ms: default_health(),
            blocker_missing: BlockerMissing::Halt,
            roles: BTreeMap::new(),
        })
    }
}

impl FaultConfig {
    pub fn parse(text: &str) -> Result<FaultConfig, FaultConfigError> {
        let f: FileForm =
            toml::from_str(text).map_err(|e| FaultConfigError::Toml(e.to_string()))?;
        if f.input_timeout_ms == 0 {
            return Err(FaultConfigError::ZeroTimeout);
        }
        f.defaults
            .validate()
            .map_err(|e| FaultConfigError::table("defaults", e))?;
        let mut roles = BTreeMap::new();
        for r in Role::PROCESSES {
            roles.insert(r, f.defaults);
        }
        for (name, o) in &f.roles {
            let table = || format!("roles.{name}");
            let role: Role = name
                .parse()
                .map_err(|e: copilot_protocol::frames::UnknownRole| {
                    FaultConfigError::table(table(), e)
                })?;
            let c = roles.get_mut(&role).ok_or_else(|| {
                FaultConfigError::table(table(), "the orchestrator is not supervised by itself")
            })?;
            c.restart = o.restart.unwrap_or(c.restart);
            c.max_restarts = o.max_restarts.unwrap_or(c.max_restarts);
            c.window_ms = o.window_ms.unwrap_or(c.window_ms);
            c.backoff_ms = o.backoff_ms.unwrap_or(c.backoff_ms);
            c.backoff_max_ms = o.backoff_max_ms.unwrap_or(c.backoff_max_ms);
            c.validate()
                .map_err(|e| FaultConfigError::table(table(), e))?;
        }
        Ok(FaultConfig {
            input_timeout_ms: f.input_timeout_ms,
            health_check_ms: f.health_check_ms.max(1),
            blocker_missing: f.blocker_missing,
            roles,
        })
    }

    pub fn load(path: &Path) -> Result<FaultConfig, FaultConfigError> {
        let text = copilot_protocol::artifact::read_text_bounded(
            path,
            copilot_protocol::artifact::MAX_TEXT_BYTES,
        )
        .map_err(|e| FaultConfigError::Read {
            path: path.display().to_string(),
            detail: e.to_string(),
        })?;
        FaultConfig::parse(&text).map_err(|e| FaultConfigError::InFile {
            path: path.display().to_string(),
            inner: Box::new(e),
        })
    }

    pub fn role(&self, r: Role) -> SupervisorConfig {
        self.roles.get(&r).copied().unwrap_or_default()
    }

    /// Every role restarted whatever its exit (chaos runs terminate roles cleanly too).
    pub fn with_restart(mut self, p: RestartPolicy) -> FaultConfig {
        for c in self.roles.values_mut() {
            c.restart = p;
        }
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_and_overrides() {
        let c = FaultConfig::parse("").unwrap();
        assert_eq!(c.input_timeout_ms, 50);
        assert_eq!(c.role(Role::Td3).restart, RestartPolicy::RestartAndWait);
        let c = FaultConfig::parse(
            "input_timeout_ms = 5\nblocker_missing = \"unguarded\"\n[defaults]\nrestart = \"never\"\n[roles.td3]\nrestart = \"always\"\nmax_restarts = 2\n",
        )
        .unwrap();
        assert_eq!(c.blocker_missing, BlockerMissing::Unguarded);
        assert_eq!(c.role(Role::Td3).restart, RestartPolicy::Always);
        assert_eq!(c.role(Role::Td3).max_restarts, 2);
        assert_eq!(c.role(Role::Human).restart, RestartPolicy::Never);
    }

    #[test]
    fn errors_name_the_problem() {
        let msg = |t: &str| FaultConfig::parse(t).unwrap_err().to_string();
        assert!(msg("[roles.pilot]\n").contains("[roles.pilot]"));
        assert!(msg("[roles.orchestrator]\n").contains("orchestrator"));
        assert!(msg("input_timeout_ms = 0").contains("input_timeout_ms"));
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f.toml");
        std::fs::write(&p, "[roles.pilot]\n").unwrap();
        let e = FaultConfig::load(&p).unwrap_err().to_string();
        assert!(e.contains("f.toml") && e.contains("pilot"), "{e}");
        assert!(FaultConfig::parse("bogus = 1").is_err());
        assert!(FaultConfig::parse("[defaults]\nrestart = \"maybe\"").is_err());
    }

    #[test]
    fn a_file_with_only_max_restarts_keeps_the_ten_second_window() {
        let c = FaultConfig::parse("[defaults]\nmax_restarts = 7\n[roles.td3]\nmax_restarts = 2\n")
            .unwrap();
        assert_eq!(c.role(Role::Human).max_restarts, 7);
        assert_eq!(c.role(Role::Human).window_ms, 10_000);
        assert_eq!(c.role(Role::Td3).max_restarts, 2);
        assert_eq!(c.role(Role::Td3).window_ms, 10_000);
        let c = FaultConfig::parse("[defaults]\nwindow_ms = 500\n[roles.env]\nwindow_ms = 2000\n")
            .unwrap();
        assert_eq!(c.role(Role::Blocker).window_ms, 500);
        assert_eq!(c.role(Role::Env).window_ms, 2_000);
        assert_eq!(c.role(Role::Env).max_restarts, 5);
    }

    #[test]
    fn bad_budget_values_name_the_key() {
        let msg = |t: &str| FaultConfig::parse(t).unwrap_err().to_string();
        let cases = [
            ("[defaults]\nwindow_ms = 0\n", "window_ms", "[defaults]"),
            ("[roles.td3]\nwindow_ms = 0\n", "window_ms", "[roles.td3]"),
            (
                "[defaults]\nwindow_ms = 86400001\n",
                "window_ms",
                "[defaults]",
            ),
            (
                "[defaults]\nmax_restarts = 0\n",
                "max_restarts",
                "[defaults]",
            ),
            (
                "[roles.env]\nmax_restarts = 0\n",
                "max_restarts",
                "[roles.env]",
            ),
            // Type errors: the TOML reader quotes the line with its key.
            (
                "[defaults]\nmax_restarts = -1\n",
                "max_restarts = -1",
                "line 2",
            ),
            (
                "[defaults]\nwindow_ms = \"10s\"\n",
                "window_ms = \"10s\"",
                "line 2",
            ),
            ("[roles.td3]\nwindow_ms = -5\n", "window_ms = -5", "line 2"),
            (
                "[defaults]\nmax_restarts = 5000000000\n",
                "max_restarts = 5000000000",
                "line 2",
            ),
            (
                "[defaults]\nwindow = 10000\n",
                "unknown field `window`",
                "line 2",
            ),
        ];
        for (text, key, table) in cases {
            let m = msg(text);
            assert!(m.contains(key) && m.contains(table), "{text:?}: {m}");
        }
        // Nothing to restart: a zero budget is fine.
        assert!(FaultConfig::parse("[defaults]\nrestart = \"never\"\nmax_restarts = 0\n").is_ok());
    }

    #[test]
    fn shipped_fixtures_parse() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/faults");
        let mut n = 0;
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "toml") {
                FaultConfig::load(&p).unwrap();
                n += 1;
            }
        }
        assert!(n >= 2);
    }
}
