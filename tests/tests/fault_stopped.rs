//! A stopped role outlives its orchestrator no more. SIGSTOP a role, SIGKILL `copilot run`: a
//! role the orchestrator started is continued by the kernel (its parent-death signal is SIGCONT)
//! and exits cleanly; one that is not its child (here a launch command's `sh` wrapper forks it)
//! is SIGKILLed by `copilot runs --clean` (or the next run's start-up), which then removes the
//! dead nodes' shared memory and registry files. A live run's stopped role is never touched.
//!
//! Each test runs in an iceoryx2 namespace of its own (`COPILOT_IPC_NAMESPACE`), so every
//! shared-memory segment and registry file it finds is its run's: the counts are exact.

use crate::common::faults as fault_util;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Kills the orchestrator on drop: a failed assertion must not leave a 2000 s run behind.
struct KillOnDrop(Child);
impl Drop for KillOnDrop {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The namespace token of one test of this process.
fn token(test: &str) -> String {
    format!("st{}{test}", std::process::id())
}

/// The shared-memory segments (without the per-prefix 16-byte `.global_mgmt` file, which stays
/// by design) and the registry files of namespace `token`.
fn ipc_files(token: &str) -> (Vec<String>, Vec<PathBuf>) {
    // SAFETY: geteuid has no preconditions.
    let euid = unsafe { libc::geteuid() };
    let mark = format!("u{euid}-{token}_");
    let shm = std::fs::read_dir("/dev/shm")
        .map(|rd| {
            rd.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.contains(&mark) && !n.ends_with(".global_mgmt"))
                .collect()
        })
        .unwrap_or_default();
    let mut registry = Vec::new();
    let mut dirs = vec![PathBuf::from(format!("/tmp/copilot-iox2-u{euid}-{token}"))];
    while let Some(d) = dirs.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() {
                dirs.push(p);
            } else {
                registry.push(p);
            }
        }
    }
    (shm, registry)
}

fn stat_field(pid: i32) -> Option<String> {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|s| s.rsplit_once(") ").map(|(_, rest)| rest.to_string()))
}

/// Alive: there and not exited (a zombie waits only for its parent to reap it).
fn alive(pid: i32) -> bool {
    stat_field(pid).is_some_and(|r| !r.starts_with('Z') && !r.starts_with('X'))
}

fn stopped(pid: i32) -> bool {
    stat_field(pid).is_some_and(|r| r.starts_with('T'))
}

/// The live children of `pid` with their command lines.
fn children(pid: i32) -> Vec<(i32, String)> {
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let Some(p) = e.file_name().to_str().and_then(|s| s.parse::<i32>().ok()) else {
            continue;
        };
        let ppid = stat_field(p).and_then(|r| r.split(' ').nth(1).and_then(|s| s.parse().ok()));
        if ppid == Some(pid) && alive(p) {
            let cmd = std::fs::read(format!("/proc/{p}/cmdline"))
                .map(|b| String::from_utf8_lossy(&b).replace('\0', " "))
                .unwrap_or_default();
            out.push((p, cmd));
        }
    }
    out
}

/// Poll `cond` every 20 ms until it holds or `bound` passes; whether it held.
fn within(bound: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let t = Instant::now();
    loop {
        if cond() {
            return true;
        }
        if t.elapsed() >= bound {
            return false;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// `copilot run` of run `run` in namespace `token` (paced, long; recorded in `dir`), with
/// `launch` if given.
fn start_run(run: &str, token: &str, dir: &Path, launch: Option<&Path>) -> KillOnDrop {
    let mut cmd = Command::new(fault_util::bin("copilot"));
    cmd.args(["run", "--agents", "stand-in", "--run", run])
        .arg("--record")
        .arg(dir.join("killed.run"))
        .args(["--rate", "50", "--steps", "100000"])
        .env("COPILOT_IPC_NAMESPACE", token)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    if let Some(l) = launch {
        cmd.arg("--launch").arg(l);
    }
    KillOnDrop(cmd.spawn().expect("starting copilot run"))
}

/// The pid of the process running `copilot role <role>` among `procs` (not a shell whose
/// command line names it).
fn role_pid(procs: &[(i32, String)], role: &str) -> Option<i32> {
    let program = format!("{} role {role} ", fault_util::bin("copilot"));
    procs
        .iter()
        .find(|(_, c)| c.starts_with(&program))
        .map(|p| p.0)
}

/// The four role processes (env, human, td3, blocker) of the orchestrator `orch`, looking one
/// level deeper for a role its launch command's wrapper forked; once every one is up and
/// has had time to see the orchestrator's node (the run steps at 50 Hz).
fn wait_for_roles(orch: &mut KillOnDrop) -> [i32; 4] {
    let pid = orch.0.id() as i32;
    let mut found = None;
    let up = within(Duration::from_secs(60), || {
        assert!(
            orch.0.try_wait().expect("polling copilot run").is_none(),
            "copilot run ended before its roles were up"
        );
        let mut procs = children(pid);
        let grand: Vec<(i32, String)> = procs.iter().flat_map(|(p, _)| children(*p)).collect();
        procs.extend(grand);
        let pids: Vec<i32> = ["env", "human", "td3", "blocker"]
            .iter()
            .filter_map(|r| role_pid(&procs, r))
            .collect();
        found = <[i32; 4]>::try_from(pids).ok();
        found.is_some()
    });
    assert!(up, "the roles of copilot run were not up within 60 s");
    std::thread::sleep(Duration::from_millis(1500));
    found.expect("roles found")
}

fn stop(pid: i32) {
    // SAFETY: kill takes plain integers.
    assert_eq!(
        unsafe { libc::kill(pid, libc::SIGSTOP) },
        0,
        "SIGSTOP {pid}"
    );
    assert!(
        within(Duration::from_secs(5), || stopped(pid)),
        "{pid} not stopped"
    );
}

/// `copilot runs --clean` in namespace `token`; its JSON.
fn runs_clean(token: &str, dir: &Path) -> serde_json::Value {
    let json = dir.join("runs.json");
    let out = Command::new(fault_util::bin("copilot"))
        .args(["runs", "--clean", "--dir"])
        .arg(dir)
        .arg("--json")
        .arg(&json)
        .env("COPILOT_IPC_NAMESPACE", token)
        .stdin(Stdio::null())
        .output()
        .expect("running copilot runs --clean");
    assert!(
        out.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&std::fs::read(&json).expect("runs.json")).expect("runs JSON")
}

fn killed_pids(v: &serde_json::Value) -> Vec<i64> {
    v["cleaned"]["stopped_roles_killed"]
        .as_array()
        .expect("cleaned.stopped_roles_killed")
        .iter()
        .filter_map(|s| s["pid"].as_i64())
        .collect()
}

#[test]
fn stopped_roles_end_with_their_killed_orchestrator() {
    let token = token("a");
    let run = fault_util::run_name("stopped");
    let dir = tempfile::tempdir().expect("temp dir");
    let mut orch = start_run(run.as_str(), &token, dir.path(), None);
    let pids = wait_for_roles(&mut orch);
    // The orchestrator first: running, it would SIGKILL and restart its stopped roles.
    stop(orch.0.id() as i32);
    // The environment and the TD3 role stopped, the others running.
    stop(pids[0]);
    stop(pids[2]);
    orch.0.kill().expect("SIGKILL");
    orch.0.wait().expect("reaping copilot run");
    let gone = within(Duration::from_secs(10), || pids.iter().all(|&p| !alive(p)));
    assert!(
        gone,
        "roles still alive 10 s after their orchestrator's SIGKILL: {:?} (stopped: {:?})",
        pids.iter().filter(|&&p| alive(p)).collect::<Vec<_>>(),
        pids.iter().filter(|&&p| stopped(p)).collect::<Vec<_>>()
    );
    // Every role exited by itself: the cleanup has nothing to kill, only what the SIGKILLed
    // orchestrator left to remove.
    let v = runs_clean(&token, dir.path());
    assert_eq!(killed_pids(&v), Vec::<i64>::new(), "{v}");
    let (shm, registry) = ipc_files(&token);
    assert!(shm.is_empty(), "shared memory left: {shm:?}");
    assert!(registry.is_empty(), "registry files left: {registry:?}");
}

/// A launch file whose TD3 command is a shell that forks the role: the role is not the
/// orchestrator's child and has no parent-death signal.
fn forking_launch(dir: &Path) -> PathBuf {
    let path = dir.join("launch.toml");
    let bin = fault_util::bin("copilot");
    let text = format!(
        r#"[roles.env]
command = ["{bin}", "role", "env", "--run", "{{run}}", "--seed", "{{seed}}", "--env", "{{env}}"]
[roles.human]
command = ["{bin}", "role", "human", "--run", "{{run}}", "--seed", "{{seed}}", "--mode", "scripted", "--acc-fc", "0.7", "--acc-bp", "0.6"]
[roles.td3]
command = ["/bin/sh", "-c", "'{bin}' role td3 --run {{run}} --seed {{seed}} --policy oracle & wait"]
[roles.blocker]
command = ["{bin}", "role", "blocker", "--run", "{{run}}", "--seed", "{{seed}}", "--model", "wall"]
"#
    );
    std::fs::write(&path, text).expect("writing the launch file");
    path
}

#[test]
fn a_stopped_role_that_is_not_a_child_is_killed_by_runs_clean_once_its_run_is_dead() {
    let token = token("b");
    let run = fault_util::run_name("stopped-fork");
    let dir = tempfile::tempdir().expect("temp dir");
    let launch = forking_launch(dir.path());
    let mut orch = start_run(run.as_str(), &token, dir.path(), Some(&launch));
    let pids = wait_for_roles(&mut orch);
    let td3 = pids[2];
    let orch_pid = orch.0.id() as i32;
    assert!(
        !children(orch_pid).iter().any(|(p, _)| *p == td3),
        "the forked TD3 must not be the orchestrator's child"
    );
    // The orchestrator first (stopped, it is still alive: its run is live).
    stop(orch_pid);
    stop(td3);
    // While the run is live its stopped role is not touched.
    let v = runs_clean(&token, dir.path());
    assert_eq!(killed_pids(&v), Vec::<i64>::new(), "a live run's role: {v}");
    assert!(alive(td3), "runs --clean killed a live run's role");

    stop(pids[0]);
    orch.0.kill().expect("SIGKILL");
    orch.0.wait().expect("reaping copilot run");
    let others = [pids[0], pids[1], pids[3]];
    assert!(
        within(Duration::from_secs(10), || others
            .iter()
            .all(|&p| !alive(p))),
        "the orchestrator's children outlived it: {:?}",
        others.iter().filter(|&&p| alive(p)).collect::<Vec<_>>()
    );
    // Nothing continues the forked one: it stays, and so do its node and segments.
    assert!(stopped(td3), "the forked TD3 is still there, stopped");
    assert!(!ipc_files(&token).0.is_empty());

    let v = runs_clean(&token, dir.path());
    assert_eq!(killed_pids(&v), vec![i64::from(td3)], "{v}");
    assert_eq!(
        v["cleaned"]["stopped_roles_killed"][0]["role"], "td3",
        "{v}"
    );
    assert_eq!(v["cleaned"]["stopped_roles_killed"][0]["run"], run.as_str());
    assert!(
        v["cleaned"]["nodes_cleaned"]
            .as_u64()
            .is_some_and(|n| n >= 1),
        "{v}"
    );
    assert!(!alive(td3), "td3 survived runs --clean");
    let (shm, registry) = ipc_files(&token);
    assert!(shm.is_empty(), "shared memory left: {shm:?}");
    assert!(registry.is_empty(), "registry files left: {registry:?}");
}

/// The next run's start-up does the same for a dead run of the same name.
#[test]
fn the_next_run_kills_a_dead_runs_stopped_role_before_it_starts() {
    let token = token("c");
    let run = fault_util::run_name("stopped-next");
    let dir = tempfile::tempdir().expect("temp dir");
    let launch = forking_launch(dir.path());
    let mut orch = start_run(run.as_str(), &token, dir.path(), Some(&launch));
    let pids = wait_for_roles(&mut orch);
    let td3 = pids[2];
    stop(orch.0.id() as i32);
    stop(td3);
    orch.0.kill().expect("SIGKILL");
    orch.0.wait().expect("reaping copilot run");
    let out = Command::new(fault_util::bin("copilot"))
        .args(["run", "--agents", "stand-in", "--run", run.as_str()])
        .args(["--steps", "50", "--record"])
        .arg(dir.path().join("next.run"))
        .env("COPILOT_IPC_NAMESPACE", &token)
        .stdin(Stdio::null())
        .output()
        .expect("running the next copilot run");
    assert!(
        out.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        !alive(td3),
        "the next run left the stopped TD3 of the dead one"
    );
    let v = runs_clean(&token, dir.path());
    assert_eq!(killed_pids(&v), Vec::<i64>::new(), "{v}");
    let (shm, registry) = ipc_files(&token);
    assert!(shm.is_empty(), "shared memory left: {shm:?}");
    assert!(registry.is_empty(), "registry files left: {registry:?}");
}

#[test]
fn stop_roles_names_a_role_and_goes_with_orchestrator_kills() {
    let run = |args: &[&str]| {
        let out = crate::common::copilot()
            .args(args)
            .stdin(Stdio::null())
            .output()
            .expect("running copilot chaos");
        (
            out.status.success(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let (ok, err) = run(&[
        "chaos",
        "--orchestrator-kills",
        "1",
        "--stop-roles",
        "orchestrator",
    ]);
    assert!(
        !ok && err.contains("--stop-roles orchestrator: only env, human, td3 and blocker"),
        "{err}"
    );
    let (ok, err) = run(&[
        "chaos",
        "--orchestrator-kills",
        "1",
        "--stop-roles",
        "env,nobody",
    ]);
    assert!(!ok && err.contains("unknown role 'nobody'"), "{err}");
    let (ok, err) = run(&["chaos", "--steps", "10", "--stop-roles", "env"]);
    assert!(
        !ok && err.contains("--stop-roles goes with --orchestrator-kills"),
        "{err}"
    );
}
