//! After a run with deaths: no zombie processes, and no iceoryx2 node or service of the run
//! left in the registry (the stale resources of SIGKILLed processes are removed).

use crate::common::faults as fault_util;

use copilot_core::scheme::Scheme;
use copilot_protocol::frames::Role;
use copilot_runtime::supervised::{self, Fault, FaultKind};

#[test]
fn nothing_left_behind_after_kills() {
    let mut s = fault_util::spec("cleanup", Scheme::CoFb, 300);
    let run = s.run.clone();
    for (role, step) in [(Role::Td3, 50), (Role::Human, 100), (Role::Env, 150)] {
        s.schedule.push(Fault {
            role,
            step,
            kind: FaultKind::Kill,
        });
    }
    // The blocker is killed and not restarted: only the orchestrator can clean it up.
    s.faults = s.faults.clone();
    s.faults
        .roles
        .get_mut(&Role::Blocker)
        .expect("blocker settings")
        .restart = copilot_runtime::supervisor::RestartPolicy::Never;
    s.schedule.push(Fault {
        role: Role::Blocker,
        step: 200,
        kind: FaultKind::Kill,
    });
    let r = supervised::run(s).expect("run");
    assert_eq!(r.steps_done, 300);
    assert!(
        fault_util::zombie_children().is_empty(),
        "zombies: {:?}",
        fault_util::zombie_children()
    );
    let (services, nodes) = fault_util::leftovers(&run);
    assert!(nodes.is_empty(), "nodes left: {nodes:?}");
    assert!(services.is_empty(), "services left: {services:?}");
}

/// A SIGKILLed orchestrator takes its roles with it: each role process gets SIGTERM from the
/// kernel (PR_SET_PDEATHSIG), releases its iceoryx2 resources and exits; what the dead
/// orchestrator itself left is removed by the next cleanup.
#[test]
fn roles_end_with_a_killed_orchestrator() {
    use std::time::{Duration, Instant};
    let run = fault_util::run_name("orphans");
    // Killed on drop too: a failed assertion must not leave a 2000 s run (and its roles, which
    // hold this test's output pipes) behind.
    struct KillOnDrop(std::process::Child);
    impl Drop for KillOnDrop {
        fn drop(&mut self) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
    let mut orch = std::process::Command::new(fault_util::bin("copilot"))
        .args(["run", "--agents", "stand-in", "--run", run.as_str()])
        .args(["--rate", "50", "--steps", "100000"])
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .spawn()
        .map(KillOnDrop)
        .expect("starting copilot run");
    let roles = ["env", "human", "td3", "blocker"].map(|r| run.node_name(r.parse().unwrap()));
    let started = Instant::now();
    let pids = loop {
        let nodes = copilot_runtime::liveness::list_run_nodes(&run).expect("listing nodes");
        let pids: Vec<i32> = roles
            .iter()
            .filter_map(|name| nodes.iter().find(|n| n.alive && &n.name == name))
            .map(|n| n.pid)
            .collect();
        if pids.len() == roles.len() {
            break pids;
        }
        assert!(
            orch.0.try_wait().expect("polling copilot run").is_none(),
            "copilot run ended before its roles were up"
        );
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "roles not up: {nodes:?}"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    orch.0.kill().expect("SIGKILL");
    orch.0.wait().expect("reaping copilot run");
    let killed = Instant::now();
    // Gone: no such process, or a zombie waiting for its new parent (init) to reap it.
    let gone = |pid: i32| {
        std::fs::read_to_string(format!("/proc/{pid}/stat")).map_or(true, |st| {
            st.rsplit_once(") ")
                .is_some_and(|(_, rest)| rest.starts_with('Z'))
        })
    };
    let mut gone_after = vec![None; pids.len()];
    while !pids.iter().all(|&p| gone(p)) {
        for (i, &p) in pids.iter().enumerate() {
            if gone_after[i].is_none() && gone(p) {
                gone_after[i] = Some(killed.elapsed());
            }
        }
        assert!(
            killed.elapsed() < Duration::from_secs(10),
            "roles still running 10 s after their orchestrator was killed: {:?}",
            pids.iter().filter(|&&p| !gone(p)).collect::<Vec<_>>()
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    eprintln!(
        "every role gone {:?} after the orchestrator's SIGKILL ({roles:?}: {gone_after:?})",
        killed.elapsed()
    );
    copilot_ipc::nodes::cleanup_dead(&run.prefix()).expect("cleaning up");
    let (services, nodes) = fault_util::leftovers(&run);
    assert!(nodes.is_empty(), "nodes left: {nodes:?}");
    assert!(services.is_empty(), "services left: {services:?}");
}

/// `copilot chaos --orchestrator-kills`: the orchestrator of a child run is SIGKILLed; every role
/// ends, the one started by hand (not the orchestrator's child) through the orchestrator node
/// watch, and the next run's cleanup leaves nothing of the dead run registered.
#[test]
fn chaos_kills_the_orchestrator_and_every_role_ends() {
    let dir = std::env::temp_dir().join(format!("orchkill-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let json = dir.join("kills.json");
    let out = std::process::Command::new(fault_util::bin("copilot"))
        .args(["chaos", "--orchestrator-kills", "2", "--json"])
        .arg(&json)
        .stdin(std::process::Stdio::null())
        .output()
        .expect("running copilot chaos");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let rounds = v["rounds"].as_array().expect("rounds");
    assert_eq!(rounds.len(), 2);
    for r in rounds {
        assert_eq!(r["gone_ms"].as_array().map(|g| g.len()), Some(4), "{r}");
        assert_eq!(r["registered_left_after_cleanup"], 0, "{r}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
