//! `copilot chaos --orchestrator-kills N`: the orchestrator itself dies. Each round starts a
//! child `copilot chaos` run (paced, long) whose TD3 role is started by this process instead of
//! the child (so it is not the child's child: it must notice the death through the
//! orchestrator's node, not PR_SET_PDEATHSIG), SIGKILLs the child once every role is up, and
//! measures how long each role process lives on, what the dead run left in /dev/shm, and what is
//! left once the next run has cleaned up. With `--stop-roles`, those roles are SIGSTOPped first:
//! a stopped child must still end (its parent-death signal continues it), a stopped hand-started
//! one is SIGKILLed by the next run's start-up cleanup ([`copilot_runtime::dead_runs`]).

use super::output::fmt_num;
use anyhow::{bail, Context, Result};
use copilot_protocol::frames::Role;
use copilot_protocol::services::RunName;
use copilot_runfile::json::write_json;
use copilot_runfile::latency::percentiles;
use serde::Serialize;
use std::collections::BTreeSet;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// One orchestrator kill.
#[derive(Debug, Serialize)]
pub struct KillRound {
    pub run: String,
    /// The roles SIGSTOPped before the orchestrator's SIGKILL.
    pub stopped: Vec<String>,
    /// Milliseconds from the SIGKILL until each role's process was gone (env, human, td3, blocker).
    pub gone_ms: Vec<f64>,
    /// Until the last one was gone.
    pub last_gone_ms: f64,
    /// New files in /dev/shm once every role was gone (the dead processes' shared memory; other
    /// processes of the machine may add files too, so this is an upper bound).
    pub shm_left: usize,
    /// New files left after the next run's start-up cleanup (an upper bound, likewise).
    pub shm_left_after_cleanup: usize,
    /// The run's nodes and services still registered once every role was gone, and after the
    /// cleanup (exact: only this run has them).
    pub registered_left: usize,
    pub registered_left_after_cleanup: usize,
    /// Stopped roles of the dead run that the cleanup SIGKILLed (those that could not end by
    /// themselves: not the orchestrator's children).
    pub stopped_roles_killed: usize,
    /// Role processes still alive after the cleanup.
    pub roles_left: usize,
}

#[derive(Debug, Serialize)]
pub struct OrchestratorKills {
    pub rounds: Vec<KillRound>,
    /// The roles stopped before each kill (`--stop-roles`).
    pub stopped: Vec<String>,
    /// Role processes alive after the cleanup, summed over the rounds.
    pub roles_left: usize,
    /// Registered nodes and services of the killed runs after the cleanup, summed.
    pub registered_left_after_cleanup: usize,
    pub last_gone_p50_ms: f64,
    pub last_gone_max_ms: f64,
}

/// Kills a child on drop, so that an error cannot leave a long run behind.
struct Guard(Child);
impl Drop for Guard {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn shm_files() -> BTreeSet<String> {
    std::fs::read_dir("/dev/shm")
        .map(|rd| {
            rd.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default()
}

/// A process that is gone: no such process, or one that has exited (a zombie).
fn gone(pid: i32) -> bool {
    !copilot_ipc::orphan::process_alive(pid)
}

/// Start `copilot ARGS` with no stdin, stdout or stderr, killed when the guard drops.
fn spawn_quiet(copilot: &Path, args: &[&str], what: &str) -> Result<Guard> {
    Command::new(copilot)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .map(Guard)
        .with_context(|| format!("starting {what}"))
}

/// The role processes' pids once every role of `run` is up and the orchestrator has seen them.
fn wait_until_up(run: &RunName, child: &mut Guard) -> Result<Vec<i32>> {
    let roles = [Role::Env, Role::Human, Role::Td3, Role::Blocker].map(|r| run.node_name(r));
    let orch = run.node_name(Role::Orchestrator);
    let t = Instant::now();
    loop {
        let nodes = copilot_ipc::nodes::list(&run.prefix())?;
        let alive = |name: &String| nodes.iter().find(|n| n.alive && &n.name == name);
        let pids: Vec<i32> = roles.iter().filter_map(alive).map(|n| n.pid).collect();
        // Running: every role is up and the hand-started one has been seen by the child's
        // health check long enough for it to have seen the orchestrator too.
        if pids.len() == roles.len() && alive(&orch).is_some() && t.elapsed().as_millis() > 1500 {
            return Ok(pids);
        }
        if child.0.try_wait()?.is_some() {
            bail!("the child run {run} ended before its roles were up");
        }
        if t.elapsed() > Duration::from_secs(60) {
            bail!("the roles of {run} were not up within 60 s: {nodes:?}");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Note in `gone_ms` how long after the orchestrator's SIGKILL (at `killed`) each role process
/// was gone, in ms, until every one is, or only the stopped ones in `wait_for_cleanup` (which
/// nothing continues) are left.
fn wait_gone(
    run: &RunName,
    pids: &[i32],
    wait_for_cleanup: &[i32],
    gone_ms: &mut [Option<f64>],
    killed: Instant,
    td3: &mut Guard,
) -> Result<()> {
    loop {
        for (k, &p) in pids.iter().enumerate() {
            if gone_ms[k].is_none() && gone(p) {
                gone_ms[k] = Some(killed.elapsed().as_secs_f64() * 1e3);
            }
        }
        let left = pids
            .iter()
            .zip(gone_ms.iter())
            .any(|(p, g)| g.is_none() && !wait_for_cleanup.contains(p));
        if !left {
            return Ok(());
        }
        // Reap the hand-started TD3 (our child) as soon as it exits.
        let _ = td3.0.try_wait();
        if killed.elapsed() > Duration::from_secs(10) {
            bail!("roles of {run} still running 10 s after their orchestrator's SIGKILL");
        }
        std::thread::sleep(Duration::from_micros(500));
    }
}

/// SIGSTOP `pid` and wait (bounded) until it is stopped.
fn stop(pid: i32) -> Result<()> {
    if !copilot_runtime::liveness::stop(pid) {
        bail!("SIGSTOP to {pid}: no such process");
    }
    let t = Instant::now();
    while !copilot_runtime::dead_runs::stopped_and_ours(pid) {
        if gone(pid) {
            bail!("{pid} exited before it was seen stopped");
        }
        if t.elapsed() > Duration::from_secs(5) {
            bail!("{pid} not stopped 5 s after SIGSTOP");
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    Ok(())
}

const ROLES: [Role; 4] = [Role::Env, Role::Human, Role::Td3, Role::Blocker];

fn round(copilot: &Path, i: usize, stopped: &[Role]) -> Result<KillRound> {
    let run = RunName::new(&format!("orchkill-{}-{i}", std::process::id()))?;
    let before = shm_files();
    let r = run.as_str();
    let mut child = spawn_quiet(
        copilot,
        &[
            "chaos",
            "--steps",
            "100000000",
            "--rate",
            "100",
            "--cmd",
            "td3=-",
            "--run",
            r,
        ],
        "the child chaos run",
    )?;
    let mut td3 = spawn_quiet(
        copilot,
        &["role", "td3", "--run", r],
        "the hand-started TD3 role",
    )?;
    let pids = wait_until_up(&run, &mut child)?;
    let stopped_pids: Vec<i32> = ROLES
        .iter()
        .zip(&pids)
        .filter(|(r, _)| stopped.contains(r))
        .map(|(_, &p)| p)
        .collect();
    // The orchestrator is stopped first: a running one would see its stopped roles and
    // SIGKILL and restart them (a SIGKILL works on a stopped process).
    if !stopped_pids.is_empty() {
        stop(i32::try_from(child.0.id()).unwrap_or(0))?;
    }
    for &p in &stopped_pids {
        stop(p)?;
    }
    // The hand-started TD3 is this process's child, not the orchestrator's: stopped, nothing
    // but the cleanup ends it.
    let td3_pid = i32::try_from(td3.0.id()).unwrap_or(0);
    let for_cleanup: Vec<i32> = stopped_pids
        .iter()
        .copied()
        .filter(|&p| p == td3_pid)
        .collect();
    child
        .0
        .kill()
        .context("SIGKILL to the child orchestrator")?;
    let killed = Instant::now();
    child.0.wait()?;
    let mut gone_ms = vec![None; pids.len()];
    wait_gone(&run, &pids, &for_cleanup, &mut gone_ms, killed, &mut td3)?;
    let new = |now: &BTreeSet<String>| now.difference(&before).count();
    let registered = || -> Result<usize> {
        let nodes = copilot_ipc::nodes::list(&run.prefix())?;
        Ok(nodes.len() + copilot_ipc::nodes::services(&run.prefix())?.len())
    };
    let shm_left = new(&shm_files());
    let registered_left = registered()?;
    // What the next run does first: SIGKILL the stopped roles of dead runs, then remove every
    // dead node's resources.
    let cleaned = copilot_runtime::dead_runs::clean("copilot/")?;
    wait_gone(&run, &pids, &[], &mut gone_ms, killed, &mut td3)?;
    let _ = td3.0.wait();
    // What the killed roles left (their nodes died after the cleanup's removal).
    copilot_ipc::nodes::cleanup_dead(&run.prefix())?;
    let shm_left_after_cleanup = new(&shm_files());
    let gone_ms: Vec<f64> = gone_ms.into_iter().flatten().collect();
    Ok(KillRound {
        run: run.to_string(),
        stopped: stopped.iter().map(|r| r.name().to_string()).collect(),
        last_gone_ms: gone_ms.iter().copied().fold(0.0, f64::max),
        gone_ms,
        shm_left,
        shm_left_after_cleanup,
        registered_left,
        registered_left_after_cleanup: registered()?,
        stopped_roles_killed: cleaned.stopped_roles_killed.len(),
        roles_left: pids.iter().filter(|&&p| !gone(p)).count(),
    })
}

/// Run `n` rounds with the `copilot` executable running this command, SIGSTOPping the roles
/// `stopped` before each kill.
pub fn run(n: usize, stopped: &[Role], json: Option<&Path>) -> Result<()> {
    copilot_ipc::init();
    let copilot = std::env::current_exe().context("locating the copilot executable")?;
    let mut rounds = Vec::new();
    for i in 0..n {
        let r = round(&copilot, i, stopped)?;
        let stops = if r.stopped.is_empty() {
            String::new()
        } else {
            format!("{} stopped, ", r.stopped.join(", "))
        };
        outln!(
            "orchestrator kill {i}: {stops}roles gone after {} ms (env, human, td3 started by hand, blocker: {}); left: {} registered nodes and services -> {} after cleanup (which SIGKILLed {} stopped role(s)), new /dev/shm files {} -> {}, role processes left {}",
            fmt_num(r.last_gone_ms),
            r.gone_ms.iter().map(|v| fmt_num(*v)).collect::<Vec<_>>().join(", "),
            r.registered_left,
            r.registered_left_after_cleanup,
            r.stopped_roles_killed,
            r.shm_left,
            r.shm_left_after_cleanup,
            r.roles_left
        );
        rounds.push(r);
    }
    let last: Vec<f64> = rounds.iter().map(|r| r.last_gone_ms).collect();
    let p = percentiles(&last);
    let out = OrchestratorKills {
        stopped: stopped.iter().map(|r| r.name().to_string()).collect(),
        roles_left: rounds.iter().map(|r| r.roles_left).sum(),
        registered_left_after_cleanup: rounds.iter().map(|r| r.registered_left_after_cleanup).sum(),
        rounds,
        last_gone_p50_ms: p.p50,
        last_gone_max_ms: p.max,
    };
    outln!(
        "last role gone: p50 {} ms, max {} ms over {n} kills; role processes left {}, registered left after cleanup {}",
        fmt_num(out.last_gone_p50_ms),
        fmt_num(out.last_gone_max_ms),
        out.roles_left,
        out.registered_left_after_cleanup
    );
    if let Some(p) = json {
        write_json(p, &out)?;
    }
    if out.registered_left_after_cleanup > 0 {
        bail!("a killed run left nodes or services that the next run's cleanup did not remove");
    }
    if out.roles_left > 0 {
        bail!("role processes of a killed run outlived the next run's cleanup");
    }
    Ok(())
}
