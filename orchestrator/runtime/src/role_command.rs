//! How a role's process is started ([`RoleCommand`]): from the shipped defaults, from a launch
//! file, or from a swap request of the control channel.

use crate::launcher::{LaunchError, LaunchFile};
use copilot_protocol::frames::Role;
use copilot_protocol::services::RunName;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

/// How to start one role's process. `{run}` and `{seed}` in the arguments are replaced.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RoleCommand {
    pub program: PathBuf,
    pub args: Vec<String>,
    /// Extra environment variables of the process.
    pub env: BTreeMap<String, String>,
}

impl RoleCommand {
    pub fn new(program: impl Into<PathBuf>, args: &[&str]) -> RoleCommand {
        RoleCommand {
            program: program.into(),
            args: args.iter().map(|s| s.to_string()).collect(),
            env: BTreeMap::new(),
        }
    }

    /// `argv` as given on a command line (`CMD ARGS...`).
    pub fn from_argv(argv: &[String]) -> Option<RoleCommand> {
        let (p, rest) = argv.split_first()?;
        Some(RoleCommand {
            program: PathBuf::from(p),
            args: rest.to_vec(),
            env: BTreeMap::new(),
        })
    }

    /// The command with the placeholders of `vars` expanded in its program, arguments and
    /// environment, as a launch file's are (`{run}` and `{seed}` stay for each start).
    pub fn expanded(&self, vars: &BTreeMap<&'static str, String>) -> RoleCommand {
        let expand = |s: &str| {
            let mut out = s.to_string();
            for (k, v) in vars {
                if *k != "run" && *k != "seed" {
                    out = out.replace(&format!("{{{k}}}"), v);
                }
            }
            out
        };
        RoleCommand {
            program: PathBuf::from(expand(&self.program.display().to_string())),
            args: self.args.iter().map(|a| expand(a)).collect(),
            env: self
                .env
                .iter()
                .map(|(k, v)| (k.clone(), expand(v)))
                .collect(),
        }
    }

    /// The arguments as the process for run `run` with `seed` gets them.
    fn args_for(&self, run: &RunName, seed: u64) -> Vec<String> {
        self.args
            .iter()
            .map(|a| {
                a.replace("{run}", run.as_str())
                    .replace("{seed}", &seed.to_string())
            })
            .collect()
    }

    /// The command line the process for run `run` with `seed` is started with.
    pub fn argv_for(&self, run: &RunName, seed: u64) -> Vec<String> {
        let mut v = vec![self.program.display().to_string()];
        v.extend(self.args_for(run, seed));
        v
    }

    /// Start the process for run `run` with `seed` (stdin and stdout closed; stderr inherited
    /// unless `quiet`), at the priority the roles run at.
    pub fn spawn(&self, run: &RunName, seed: u64, quiet: bool) -> std::io::Result<Child> {
        let args = self.args_for(run, seed);
        let mut cmd = Command::new(&self.program);
        crate::rt_priority::start_children_at_original(&mut cmd);
        die_with_parent(&mut cmd);
        cmd.args(&args)
            .envs(&self.env)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(if quiet {
                Stdio::null()
            } else {
                Stdio::inherit()
            })
            .spawn()
    }

    /// The program and its arguments, as a command line's words.
    pub fn argv(&self) -> Vec<String> {
        let mut v = vec![self.program.display().to_string()];
        v.extend(self.args.iter().cloned());
        v
    }

    pub fn display(&self) -> String {
        let mut s = self.program.display().to_string();
        for a in &self.args {
            s.push(' ');
            s.push_str(a);
        }
        s
    }
}

/// Make the process end when the one starting it dies: PR_SET_PDEATHSIG sends it SIGTERM, which
/// every shipped role handles by releasing its iceoryx2 node and ports, so a killed orchestrator
/// leaves no orphans holding shared memory. The signal follows the *thread* that spawns; the
/// step loop starts (and restarts) its roles from its own thread, which lives as long as the run.
/// A stopped process would not act on a SIGTERM until continued: the shipped roles turn it into
/// SIGCONT at start-up and shut down from that signal's handler when the parent is gone
/// (`copilot_ipc::signals`); a foreign role keeps the SIGTERM.
pub fn die_with_parent(cmd: &mut Command) {
    use std::os::unix::process::CommandExt;
    let parent = libc::pid_t::try_from(std::process::id()).unwrap_or(0);
    // SAFETY: the closure runs in the forked child before exec and makes only the
    // async-signal-safe prctl and getppid system calls.
    unsafe {
        cmd.pre_exec(move || {
            if libc::prctl(
                libc::PR_SET_PDEATHSIG,
                libc::SIGTERM as libc::c_ulong,
                0,
                0,
                0,
            ) != 0
            {
                return Err(std::io::Error::last_os_error());
            }
            // The parent may have died between fork and prctl: then no signal would come.
            if libc::getppid() != parent {
                return Err(std::io::Error::other("the starting process is gone"));
            }
            Ok(())
        });
    }
}

/// The shipped roles: the built-in `config/launch.toml` (the one list of default roles), each
/// started as `copilot role <name>` from the `copilot` in `bin_dir` on the `env` grid.
pub fn default_commands(
    bin_dir: &Path,
    env: &str,
) -> Result<BTreeMap<Role, RoleCommand>, LaunchError> {
    let vars = BTreeMap::from([
        ("bin_dir", bin_dir.display().to_string()),
        ("env", env.to_string()),
    ]);
    from_launch(&LaunchFile::default_file()?, &vars)
}

/// A swap request from the control channel, pending execution.
pub struct SwapRequest {
    pub role: Role,
    pub command: RoleCommand,
}

/// The role commands of a launch file, with its placeholders expanded from `vars` except
/// `{run}` and `{seed}` (filled in at every start, so a restart gets its own).
pub fn from_launch(
    file: &LaunchFile,
    vars: &BTreeMap<&str, String>,
) -> Result<BTreeMap<Role, RoleCommand>, LaunchError> {
    let mut out = BTreeMap::new();
    for (role, argv, env) in file.commands(vars) {
        let mut c = RoleCommand::from_argv(&argv).ok_or(LaunchError::EmptyCommand { role })?;
        c.env = env;
        out.insert(role, c);
    }
    Ok(out)
}
/// A launch file may name the role packages' own binaries (`copilot-env`, ...), which
/// `cargo run --bin copilot` does not build (the shipped files use `copilot role` instead). A
/// command whose program should be in `bin_dir` and is not is refused before anything starts,
/// with the build command that makes it: no command starts a build by itself.
pub fn ensure_role_binaries(
    cmds: &BTreeMap<Role, RoleCommand>,
    bin_dir: &Path,
) -> Result<(), LaunchError> {
    let missing = cmds
        .iter()
        .find(|(_, c)| c.program.starts_with(bin_dir) && !c.program.exists());
    let Some((role, c)) = missing else {
        return Ok(());
    };
    let release = if bin_dir.file_name().is_some_and(|n| n == "release") {
        " --release"
    } else {
        ""
    };
    Err(LaunchError::Spawn {
        role: *role,
        program: c.program.display().to_string(),
        detail: format!(
            "not built: build the role binaries with `cargo build{release}` (the workspace's default members)"
        ),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_swapped_in_command_gets_the_runs_placeholders_and_each_start_its_name_and_seed() {
        let vars = BTreeMap::from([
            ("bin_dir", "/b".to_string()),
            ("env", "visible".to_string()),
            ("run", "never-here".to_string()),
        ]);
        let argv: Vec<String> = [
            "{bin_dir}/copilot",
            "role",
            "env",
            "--env",
            "{env}",
            "--run",
            "{run}",
        ]
        .map(String::from)
        .to_vec();
        let c = RoleCommand::from_argv(&argv).unwrap().expanded(&vars);
        assert_eq!(c.program, PathBuf::from("/b/copilot"));
        assert_eq!(c.args[2..], ["--env", "visible", "--run", "{run}"]);
        let run = RunName::new("r1").unwrap();
        assert_eq!(c.argv_for(&run, 4).last().map(String::as_str), Some("r1"));
    }
}
