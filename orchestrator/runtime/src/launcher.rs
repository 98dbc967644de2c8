//! Starting and stopping the four role processes of a run from a launch file (TOML) that names
//! each role's command line, so another implementation is chosen by editing the file.
//!
//! Placeholders in every argument: `{bin_dir}` (the directory of the running `copilot`
//! executable), `{run}`, `{seed}`, `{env}`, `{subject}`, `{steps}`, `{cache_dir}` (the run's
//! cache: `--cache`, else [`cache_dir`]'s default) and the artifacts' `{td3_weights}`,
//! `{blocker_weights}`, `{calibration}`; any other `{name}` is an error naming it. The default file is
//! `config/launch.toml`, compiled in.

use copilot_protocol::frames::Role;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// The compiled-in default launch file.
pub const DEFAULT_LAUNCH: &str = include_str!("../../../config/launch.toml");
/// The launch file with the learned agents (`copilot run --agents trained`).
pub const TRAINED_LAUNCH: &str = include_str!("../../../config/launch-trained.toml");
/// The learned agents with the online human and its EEG source (`copilot run --human online`).
pub const ONLINE_LAUNCH: &str = include_str!("../../../config/launch-online.toml");
/// Every placeholder a launch file may use; any other `{name}` is refused when the file is read.
pub const PLACEHOLDERS: [&str; 11] = [
    "bin_dir",
    "rate",
    "cache_dir",
    "run",
    "seed",
    "env",
    "subject",
    "steps",
    "td3_weights",
    "blocker_weights",
    "calibration",
];

/// The `{name}` placeholders (lowercase letters, digits, `_`) in `s` that are not in
/// [`PLACEHOLDERS`].
fn unknown_placeholders(s: &str) -> Vec<&str> {
    let mut out = Vec::new();
    let mut rest = s;
    while let Some(open) = rest.find('{') {
        let after = &rest[open + 1..];
        let Some(close) = after.find('}') else { break };
        let name = &after[..close];
        let is_name = !name.is_empty()
            && name
                .bytes()
                .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_');
        if is_name && !PLACEHOLDERS.contains(&name) {
            out.push(name);
        }
        rest = if is_name { &after[close + 1..] } else { after };
    }
    out
}

#[derive(Debug, Error)]
pub enum LaunchError {
    #[error("{path}: {detail}")]
    File { path: String, detail: String },
    #[error("launch file {path}: role '{role}': {detail}")]
    Role {
        path: String,
        role: String,
        detail: String,
    },
    #[error("the launch file's {role} command is empty: give the program and its arguments")]
    EmptyCommand { role: Role },
    #[error("starting {role} ({program}): {detail}")]
    Spawn {
        role: Role,
        program: String,
        detail: String,
    },
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoleSpec {
    /// Program and arguments; placeholders are expanded.
    pub command: Vec<String>,
    /// Extra environment variables for the process.
    #[serde(default)]
    pub env: BTreeMap<String, String>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaunchFile {
    pub roles: BTreeMap<String, RoleSpec>,
}

/// Where trained artifacts and runs are cached (the one rule of every command: the run file
/// crate's, which resolves runs).
pub use copilot_runfile::folder::cache_dir;

/// The directory of the running executable (where the role binaries are built beside it).
pub fn bin_dir() -> PathBuf {
    std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(Path::to_path_buf))
        .unwrap_or_else(|| PathBuf::from("."))
}

/// The placeholders every launch of a run expands: `{bin_dir}`, `{cache_dir}` (`cache`: the
/// run's, by [`cache_dir`]), `{env}`, `{subject}`, `{steps}` and `{rate}` (the step rate in Hz, 0
/// in lockstep; add `{run}`, `{seed}` and the artifacts' own where known).
pub fn run_vars(
    bin_dir: &Path,
    cache: &Path,
    env: &str,
    subject: u32,
    steps: u64,
    rate_hz: Option<f64>,
) -> BTreeMap<&'static str, String> {
    let mut vars = BTreeMap::new();
    vars.insert("rate", rate_hz.unwrap_or(0.0).to_string());
    vars.insert("bin_dir", bin_dir.display().to_string());
    vars.insert("cache_dir", cache.display().to_string());
    vars.insert("env", env.to_string());
    vars.insert("subject", subject.to_string());
    vars.insert("steps", steps.to_string());
    vars
}

impl LaunchFile {
    pub fn parse(text: &str, origin: &str) -> Result<LaunchFile, LaunchError> {
        let f: LaunchFile = toml::from_str(text).map_err(|e| LaunchError::File {
            path: origin.to_string(),
            detail: format!("not a valid launch file: {e}"),
        })?;
        for (name, spec) in &f.roles {
            let role: Role = name
                .parse()
                .map_err(
                    |d: copilot_protocol::frames::UnknownRole| LaunchError::Role {
                        path: origin.to_string(),
                        role: name.clone(),
                        detail: d.to_string(),
                    },
                )?;
            if role == Role::Orchestrator {
                return Err(LaunchError::Role {
                    path: origin.to_string(),
                    role: name.clone(),
                    detail: "the orchestrator is this process; it has no command".into(),
                });
            }
            if spec.command.is_empty() {
                return Err(LaunchError::Role {
                    path: origin.to_string(),
                    role: name.clone(),
                    detail: "command is empty: give the program and its arguments".into(),
                });
            }
            let texts = spec.command.iter().chain(spec.env.values());
            if let Some(bad) = texts.flat_map(|t| unknown_placeholders(t)).next() {
                return Err(LaunchError::Role {
                    path: origin.to_string(),
                    role: name.clone(),
                    detail: format!(
                        "unknown placeholder {{{bad}}}: the placeholders are {}",
                        PLACEHOLDERS.map(|p| format!("{{{p}}}")).join(", ")
                    ),
                });
            }
        }
        for r in [Role::Env, Role::Human, Role::Td3, Role::Blocker] {
            if !f.roles.contains_key(r.name()) {
                return Err(LaunchError::Role {
                    path: origin.to_string(),
                    role: r.name().into(),
                    detail: format!("missing: add a [roles.{}] table with a command", r.name()),
                });
            }
        }
        Ok(f)
    }

    pub fn load(path: &Path) -> Result<LaunchFile, LaunchError> {
        let text = copilot_protocol::artifact::read_text_bounded(
            path,
            copilot_protocol::artifact::MAX_TEXT_BYTES,
        )
        .map_err(|e| LaunchError::File {
            path: path.display().to_string(),
            detail: format!("cannot read: {e}"),
        })?;
        LaunchFile::parse(&text, &path.display().to_string())
    }

    pub fn default_file() -> Result<LaunchFile, LaunchError> {
        LaunchFile::parse(DEFAULT_LAUNCH, "config/launch.toml (built in)")
    }

    pub fn trained_file() -> Result<LaunchFile, LaunchError> {
        LaunchFile::parse(TRAINED_LAUNCH, "config/launch-trained.toml (built in)")
    }

    pub fn online_file() -> Result<LaunchFile, LaunchError> {
        LaunchFile::parse(ONLINE_LAUNCH, "config/launch-online.toml (built in)")
    }

    /// Each role's expanded command line, in start order (env first, then the optional EEG
    /// source before the human that reads it).
    pub fn commands(
        &self,
        vars: &BTreeMap<&str, String>,
    ) -> Vec<(Role, Vec<String>, BTreeMap<String, String>)> {
        let expand = |s: &str| {
            let mut out = s.to_string();
            for (k, v) in vars {
                out = out.replace(&format!("{{{k}}}"), v);
            }
            out
        };
        Role::PROCESSES
            .into_iter()
            .filter_map(|r| {
                self.roles.get(r.name()).map(|spec| {
                    (
                        r,
                        spec.command.iter().map(|a| expand(a)).collect(),
                        spec.env
                            .iter()
                            .map(|(k, v)| (k.clone(), expand(v)))
                            .collect(),
                    )
                })
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_file_parses_and_expands() {
        let f = LaunchFile::default_file().unwrap();
        let mut vars = BTreeMap::new();
        vars.insert("bin_dir", "/b".to_string());
        vars.insert("run", "r1".to_string());
        vars.insert("seed", "5".to_string());
        vars.insert("env", "invisible".to_string());
        vars.insert("subject", "3".to_string());
        vars.insert("steps", "10".to_string());
        vars.insert("cache_dir", "/c".to_string());
        let cmds = f.commands(&vars);
        assert_eq!(cmds.len(), 4);
        assert_eq!(cmds[0].0, Role::Env);
        assert_eq!(cmds[0].1[..3], ["/b/copilot", "role", "env"]);
        for (_, argv, _) in &cmds {
            assert!(argv.iter().all(|a| !a.contains('{')), "{argv:?}");
            assert!(argv.windows(2).any(|w| w[0] == "--run" && w[1] == "r1"));
        }
    }

    /// `{cache_dir}` is the run's cache (`--cache`), not the default one.
    #[test]
    fn the_cache_placeholder_is_the_runs_cache() {
        let vars = run_vars(
            Path::new("/b"),
            Path::new("/my-cache"),
            "invisible",
            1,
            10,
            None,
        );
        assert_eq!(vars["cache_dir"], "/my-cache");
    }

    #[test]
    fn an_unknown_placeholder_is_refused_by_name() {
        let file = |arg: &str, env: &str| {
            let mut t = String::new();
            for r in ["env", "human", "td3", "blocker"] {
                t.push_str(&format!("[roles.{r}]\ncommand = [\"{{bin_dir}}/x\"]\n"));
            }
            t.push_str(&format!(
                "[roles.td3]\ncommand = [\"p\", \"{arg}\"]\nenv = {{ K = \"{env}\" }}\n"
            ));
            t.replace("[roles.td3]\ncommand = [\"{bin_dir}/x\"]\n", "")
        };
        let e = LaunchFile::parse(&file("{bindir}/td3", "v"), "x.toml").unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("unknown placeholder {bindir}"), "{msg}");
        assert!(
            msg.contains("role 'td3'") && msg.contains("{bin_dir}"),
            "{msg}"
        );
        let e = LaunchFile::parse(&file("a", "{seeds}"), "x.toml").unwrap_err();
        assert!(e.to_string().contains("{seeds}"), "{e}");
        // Every known placeholder, and braces that are no placeholder, pass.
        let all = PLACEHOLDERS.map(|p| format!("{{{p}}}")).join("-");
        assert!(LaunchFile::parse(&file(&all, "{}"), "x.toml").is_ok());
        assert!(LaunchFile::parse(&file("{A} {x y} {", "}{"), "x.toml").is_ok());
        assert_eq!(unknown_placeholders("{run}{seedz}{a-b}{q}"), ["seedz", "q"]);
    }

    #[test]
    fn bad_files_are_named_errors() {
        let e = LaunchFile::parse("[roles.env]\ncommand = []\n", "x.toml").unwrap_err();
        assert!(e.to_string().contains("command is empty"), "{e}");
        let e = LaunchFile::parse("[roles.pilot]\ncommand = [\"a\"]\n", "x.toml").unwrap_err();
        assert!(e.to_string().contains("unknown role"), "{e}");
        let e = LaunchFile::parse("[roles.env]\ncommand = [\"a\"]\n", "x.toml").unwrap_err();
        assert!(e.to_string().contains("missing"), "{e}");
        assert!(LaunchFile::parse("roles = 3", "x.toml").is_err());
    }
}
