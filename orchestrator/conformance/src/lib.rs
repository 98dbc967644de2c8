//! The conformance suite: how an implementation of a role proves it can join a run. The suite
//! starts the implementation under test on a fresh run name, plays the other side of its
//! services exactly as the orchestrator and environment would, and reports pass/fail per check
//! with the reason:
//!
//! - `starts`: its node `copilot/<run>/<role>` appears in iceoryx2's registry and its
//!   publisher connects (a wrong type name, size or iceoryx2 version cannot connect);
//! - `answers-steps`: a sequence of valid inputs is answered, each answer valid (frame checks of
//!   docs/PROTOCOL.md), of the input's step, and carrying its timestamps;
//! - bad input it must survive without answering or executing it: another run's id, an unknown
//!   protocol version, a bad magic, NaN / out-of-range fields, an out-of-order step;
//! - `orchestrator-restart`: the other side's node and ports go away and come back; the
//!   implementation keeps running and answers the new one;
//! - `sigterm`: it exits cleanly (code 0) within 2 s and leaves no dead node behind.
//!
//! An online human (`Options::online`) gets EEG blocks of its montage instead of states
//! (`online.rs`): the same checks on blocks, plus its timestamps and `source_ns`, a live block
//! and a block of another montage.

mod agent;
mod env;
mod failure;
mod online;

pub use failure::CheckFailure;
pub use online::Montage;

use copilot_ipc::{self as ipc, now_ns};
use copilot_protocol::frames::Role;
use copilot_protocol::services::RunName;
use copilot_runtime::liveness::{self, send_signal};
use serde::Serialize;
use std::process::{Child, Command, Stdio};

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Check {
    pub name: String,
    pub passed: bool,
    pub detail: String,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    pub role: String,
    pub command: Vec<String>,
    pub run: String,
    pub checks: Vec<Check>,
    /// Input -> answer latency of the valid steps (us), for information.
    pub answer_us_p50: f64,
    pub answer_us_max: f64,
}

impl Report {
    pub fn passed(&self) -> bool {
        !self.checks.is_empty() && self.checks.iter().all(|c| c.passed)
    }
}

#[derive(Debug, Clone)]
pub struct Options {
    pub role: Role,
    pub command: Vec<String>,
    pub run: RunName,
    pub steps: u64,
    /// Longest wait for one answer.
    pub timeout_ms: u64,
    /// How long "no answer" is awaited after a bad input.
    pub quiet_ms: u64,
    pub seed: u64,
    pub show_stderr: bool,
    /// The human role as an online human: the suite sends EEG blocks of this montage instead
    /// of states (`copilot conformance --role human --online`).
    pub online: Option<Montage>,
}

impl Options {
    pub fn new(role: Role, command: Vec<String>, run: RunName) -> Options {
        Options {
            role,
            command,
            run,
            steps: 20,
            timeout_ms: 2_000,
            quiet_ms: 100,
            seed: 1,
            show_stderr: false,
            online: None,
        }
    }
}

/// Collects checks as the suite goes.
pub(crate) struct Checks(Vec<Check>);

impl Checks {
    pub(crate) fn add(&mut self, name: &str, r: Result<String, CheckFailure>) -> bool {
        let (passed, detail) = match r {
            Ok(d) => (true, d),
            Err(e) => (false, e.to_string()),
        };
        if passed {
            tracing::info!(check = name, %detail, "pass");
        } else {
            tracing::warn!(check = name, %detail, "FAIL");
        }
        self.0.push(Check {
            name: name.into(),
            passed,
            detail,
        });
        passed
    }
}

/// The process under test.
pub(crate) struct Subject {
    pub child: Child,
    pub pidfd: liveness::PidFd,
}

impl Subject {
    fn start(o: &Options) -> Result<Subject, CheckFailure> {
        let mut argv: Vec<String> = o
            .command
            .iter()
            .map(|a| {
                a.replace("{run}", o.run.as_str())
                    .replace("{seed}", &o.seed.to_string())
            })
            .collect();
        if !o.command.iter().any(|a| a.contains("{run}")) {
            argv.push("--run".into());
            argv.push(o.run.as_str().into());
        }
        let (prog, args) = argv.split_first().ok_or(CheckFailure::Harness {
            what: "start the command",
            detail: "no command given: put it after --".into(),
        })?;
        let mut child = Command::new(prog)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(if o.show_stderr {
                Stdio::inherit()
            } else {
                Stdio::null()
            })
            .spawn()
            .map_err(|e| CheckFailure::Harness {
                what: "start the command",
                detail: format!("'{prog}': {e}"),
            })?;
        let watched = i32::try_from(child.id())
            .map_err(CheckFailure::harness("watch the process"))
            .and_then(|pid| {
                liveness::PidFd::open(pid).map_err(CheckFailure::harness("watch the process"))
            });
        match watched {
            Ok(pidfd) => Ok(Subject { child, pidfd }),
            Err(e) => {
                // Not watched means not stopped by `Drop`: end it here.
                let _ = child.kill();
                let _ = child.wait();
                Err(e)
            }
        }
    }

    pub fn pid(&self) -> i32 {
        self.pidfd.pid()
    }

    /// Exit status if it has ended (reaps it).
    pub fn exited(&mut self) -> Option<std::process::ExitStatus> {
        self.child.try_wait().ok().flatten()
    }

    pub fn alive(&mut self) -> Result<(), CheckFailure> {
        match self.exited() {
            None => Ok(()),
            Some(s) => Err(CheckFailure::Exited(s)),
        }
    }
}

impl Drop for Subject {
    fn drop(&mut self) {
        if self.exited().is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// The suite's node for the other side of the subject's services: named like the orchestrator
/// would be, plus a generation (two harness nodes may briefly coexist while the old one is
/// dropped).
pub(crate) fn harness_node(
    run: &RunName,
    generation: u32,
) -> Result<ipc::channel::IpcNode, CheckFailure> {
    let name = format!("{}conformance-{generation}", run.prefix());
    let name = iceoryx2::prelude::NodeName::new(&name).map_err(|e| CheckFailure::Harness {
        what: "name the harness node",
        detail: format!("{name}: {e:?}"),
    })?;
    ipc::node_builder()
        .map_err(|e| CheckFailure::Harness {
            what: "set up the iceoryx2 namespace",
            detail: e.to_string(),
        })?
        .name(&name)
        .create::<iceoryx2::prelude::ipc::Service>()
        .map_err(|e| CheckFailure::Harness {
            what: "create the harness node",
            detail: format!("{e:?}"),
        })
}

/// The node of the subject's role, once it is registered.
fn wait_for_node(o: &Options, s: &mut Subject) -> Result<String, CheckFailure> {
    let until = now_ns() + o.timeout_ms.max(5_000) * 1_000_000;
    let name = o.run.node_name(o.role);
    loop {
        s.alive()?;
        let nodes = liveness::list_run_nodes(&o.run)
            .map_err(CheckFailure::harness("read the iceoryx2 registry"))?;
        if let Some(n) = nodes.iter().find(|n| n.alive && n.name == name) {
            return Ok(format!("node {name} alive, pid {}", n.pid));
        }
        if now_ns() > until {
            let seen: Vec<&str> = nodes.iter().map(|n| n.name.as_str()).collect();
            return Err(CheckFailure::Violation(format!(
                "no live node named {name} after {} ms (nodes of the run: {seen:?}); name the node copilot/<run>/<role>",
                o.timeout_ms.max(5_000)
            )));
        }
        // Registry polling at 5 ms: start-up is a one-off, and nothing to wait on exists yet.
        liveness_sleep(5);
    }
}

fn liveness_sleep(ms: u64) {
    std::thread::sleep(std::time::Duration::from_millis(ms));
}

/// SIGTERM: a clean exit within 2 s, and no dead node left in the registry.
fn check_sigterm(o: &Options, s: &mut Subject) -> Result<String, CheckFailure> {
    let t = now_ns();
    if !send_signal(s.pid(), libc::SIGTERM) {
        return Err(CheckFailure::violation("the process was already gone"));
    }
    let until = t + 2_000_000_000;
    let status = loop {
        if let Some(st) = s.exited() {
            break st;
        }
        if now_ns() > until {
            return Err(CheckFailure::violation("still running 2 s after SIGTERM"));
        }
        let mut p = libc::pollfd {
            // SAFETY: the pidfd stays open for the duration of the call.
            fd: unsafe {
                iceoryx2::prelude::FileDescriptorBased::file_descriptor(&s.pidfd).native_handle()
            },
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one valid pollfd.
        unsafe {
            libc::poll(&mut p, 1, 100);
        }
    };
    let ms = (now_ns() - t) as f64 / 1e6;
    if status.code() != Some(0) {
        return Err(CheckFailure::Violation(format!(
            "ended with {status} after SIGTERM (expected exit code 0)"
        )));
    }
    let name = o.run.node_name(o.role);
    let nodes = liveness::list_run_nodes(&o.run)
        .map_err(CheckFailure::harness("read the iceoryx2 registry"))?;
    if nodes.iter().any(|n| n.name == name) {
        return Err(CheckFailure::Violation(format!(
            "exited but its node {name} is still registered (not released at exit)"
        )));
    }
    Ok(format!("exit code 0 after {ms:.1} ms, node released"))
}

/// Run the suite for one implementation.
pub fn run(o: &Options) -> Report {
    copilot_ipc::init();
    let mut checks = Checks(Vec::new());
    let mut lat = Vec::new();
    match Subject::start(o) {
        Err(e) => {
            checks.add("starts", Err(e));
        }
        Ok(mut s) => {
            let r = match o.role {
                Role::Env => env::run(o, &mut s, &mut checks),
                Role::Human if o.online.is_some() => match &o.online {
                    Some(m) => online::run(o, m, &mut s, &mut checks),
                    None => Ok(Vec::new()),
                },
                Role::Human | Role::Td3 | Role::Blocker => agent::run(o, &mut s, &mut checks),
                Role::Orchestrator => Err(CheckFailure::Harness {
                    what: "test the orchestrator",
                    detail: "it is not a role under test".into(),
                }),
                Role::Eeg => Err(CheckFailure::Harness {
                    what: "test the EEG source",
                    detail: "the suite has no EEG-source checks yet; the online human's                              cross-process test covers it"
                        .into(),
                }),
            };
            match r {
                Ok(l) => {
                    lat = l;
                    let sig = check_sigterm(o, &mut s);
                    checks.add("sigterm", sig);
                }
                Err(e) => {
                    checks.add("harness", Err(e));
                }
            }
        }
    }
    let _ = liveness::cleanup_dead_nodes(&o.run);
    let sum = copilot_runfile::latency::percentiles(&lat);
    Report {
        role: o.role.name().into(),
        command: o.command.clone(),
        run: o.run.to_string(),
        checks: checks.0,
        answer_us_p50: sum.p50,
        answer_us_max: sum.max,
    }
}
