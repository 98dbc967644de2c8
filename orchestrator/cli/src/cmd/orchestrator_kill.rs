//! `copilot chaos --orchestrator-kills N`: the orchestrator itself dies. Each round starts a
//! child `copilot chaos` run (paced, long) whose TD3 role is started by this process instead of
//! the child (so it is not the child's child: it must notice the death through the
//! orchestrator's node, not PR_SET_PDEATHSIG), SIGKILLs the child once every role is up, and
//! measures how long each role process lives on, what the dead run left in /dev/shm, and what is
//! left once the next run has cleaned up.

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
}

#[derive(Debug, Serialize)]
pub struct OrchestratorKills {
    pub rounds: Vec<KillRound>,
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

/// How long after the orchestrator's SIGKILL (at `killed`) each role process was gone, in ms.
fn wait_gone(run: &RunName, pids: &[i32], killed: Instant, td3: &mut Guard) -> Result<Vec<f64>> {
    let mut gone_ms: Vec<Option<f64>> = vec![None; pids.len()];
    while gone_ms.iter().any(Option::is_none) {
        for (k, &p) in pids.iter().enumerate() {
            if gone_ms[k].is_none() && gone(p) {
                gone_ms[k] = Some(killed.elapsed().as_secs_f64() * 1e3);
            }
        }
        // Reap the hand-started TD3 (our child) as soon as it exits.
        let _ = td3.0.try_wait();
        if killed.elapsed() > Duration::from_secs(10) {
            bail!("roles of {run} still running 10 s after their orchestrator's SIGKILL");
        }
        std::thread::sleep(Duration::from_micros(500));
    }
    Ok(gone_ms.into_iter().flatten().collect())
}

fn round(copilot: &Path, i: usize) -> Result<KillRound> {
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
    child
        .0
        .kill()
        .context("SIGKILL to the child orchestrator")?;
    let killed = Instant::now();
    child.0.wait()?;
    let gone_ms = wait_gone(&run, &pids, killed, &mut td3)?;
    let _ = td3.0.wait();
    let new = |now: &BTreeSet<String>| now.difference(&before).count();
    let registered = || -> Result<usize> {
        let nodes = copilot_ipc::nodes::list(&run.prefix())?;
        Ok(nodes.len() + copilot_ipc::nodes::services(&run.prefix())?.len())
    };
    let shm_left = new(&shm_files());
    let registered_left = registered()?;
    // What the next run does first: remove every dead node's resources.
    copilot_ipc::nodes::cleanup_dead("copilot/")?;
    let shm_left_after_cleanup = new(&shm_files());
    Ok(KillRound {
        run: run.to_string(),
        last_gone_ms: gone_ms.iter().copied().fold(0.0, f64::max),
        gone_ms,
        shm_left,
        shm_left_after_cleanup,
        registered_left,
        registered_left_after_cleanup: registered()?,
    })
}

/// Run `n` rounds with the `copilot` executable running this command.
pub fn run(n: usize, json: Option<&Path>) -> Result<()> {
    copilot_ipc::init();
    let copilot = std::env::current_exe().context("locating the copilot executable")?;
    let mut rounds = Vec::new();
    for i in 0..n {
        let r = round(&copilot, i)?;
        outln!(
            "orchestrator kill {i}: roles gone after {} ms (env, human, td3 started by hand, blocker: {}); left: {} registered nodes and services -> {} after cleanup, new /dev/shm files {} -> {}",
            fmt_num(r.last_gone_ms),
            r.gone_ms.iter().map(|v| fmt_num(*v)).collect::<Vec<_>>().join(", "),
            r.registered_left,
            r.registered_left_after_cleanup,
            r.shm_left,
            r.shm_left_after_cleanup
        );
        rounds.push(r);
    }
    let last: Vec<f64> = rounds.iter().map(|r| r.last_gone_ms).collect();
    let p = percentiles(&last);
    let out = OrchestratorKills {
        rounds,
        last_gone_p50_ms: p.p50,
        last_gone_max_ms: p.max,
    };
    outln!(
        "last role gone: p50 {} ms, max {} ms over {n} kills",
        fmt_num(out.last_gone_p50_ms),
        fmt_num(out.last_gone_max_ms)
    );
    if let Some(p) = json {
        write_json(p, &out)?;
    }
    if out
        .rounds
        .iter()
        .any(|r| r.registered_left_after_cleanup > 0)
    {
        bail!("a killed run left nodes or services that the next run's cleanup did not remove");
    }
    Ok(())
}
