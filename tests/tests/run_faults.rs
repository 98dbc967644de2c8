//! `copilot run` goes through the supervised loop: an agent SIGKILLed during a recorded run is
//! detected, restarted and back in the loop, and the run file holds those events in order, with
//! no step lost or executed twice; `copilot replay` confirms every decision, degraded ones
//! included. `copilot chaos --record` writes the same kind of run file.

use crate::common;

use copilot_protocol::frames::Role;
use copilot_protocol::services::RunName;
use copilot_runfile::recorder::{read_all, EventKind, RunEvent};
use copilot_runtime::liveness;
use std::process::Stdio;
use std::time::{Duration, Instant};

/// Linux's SIGKILL.
const SIGKILL: i32 = 9;

fn first(events: &[RunEvent], role: Role, kind: EventKind, after: usize) -> Option<usize> {
    events
        .iter()
        .enumerate()
        .skip(after)
        .find(|(_, e)| e.role == Some(role) && e.kind == kind)
        .map(|(i, _)| i)
}

fn replay_matches(path: &std::path::Path) -> String {
    let out = common::copilot().arg("replay").arg(path).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        out.status.success(),
        "{text} {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains(" 0 differ"), "{text}");
    text
}

#[test]
fn a_killed_agent_is_detected_restarted_and_recorded() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("kill.run");
    let run = common::run_name("runkill");
    let steps = 1500;
    let mut child = common::copilot()
        .args([
            "run", "--agents", "stand-in", "--scheme", "co-fb", "--rate", "250",
        ])
        .args([
            "--deadline-us",
            "2000",
            "--steps",
            &steps.to_string(),
            "--run",
            &run,
        ])
        .arg("--record")
        .arg(&path)
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let name = RunName::new(&run).unwrap();
    let end = Instant::now() + Duration::from_secs(30);
    let pid = loop {
        if let Ok(Some(pid)) = liveness::find_role_pid(&name, Role::Td3) {
            break pid;
        }
        assert!(Instant::now() < end, "the td3 process never joined the run");
        std::thread::sleep(Duration::from_millis(20));
    };
    // A second into the 6 s run: well inside it.
    std::thread::sleep(Duration::from_secs(1));
    assert!(liveness::send_signal(pid, SIGKILL), "SIGKILL to {pid}");
    let st = child.wait().unwrap();
    assert!(st.success(), "copilot run failed after the kill");

    let f = read_all(&path).unwrap();
    assert_eq!(f.damaged, None);
    let s = f.summary.expect("summary");
    assert_eq!(s.steps_run, steps);
    assert_eq!(f.steps.len() as u64, steps);
    assert_eq!((s.lost_steps, s.duplicated_steps), (0, 0));
    assert_eq!(s.restarts, [0, 0, 1, 0], "one td3 restart: {:?}", f.events);
    for (i, row) in f.steps.iter().enumerate() {
        assert_eq!(row.record.step, i as u64, "every step once, in order");
    }
    let ev = &f.events;
    let died = first(ev, Role::Td3, EventKind::Died, 0).expect("a detection event");
    let sched = first(ev, Role::Td3, EventKind::RestartScheduled, died).expect("restart");
    let spawned = first(ev, Role::Td3, EventKind::Spawned, sched).expect("respawn");
    let back = first(ev, Role::Td3, EventKind::BackInLoop, spawned).expect("back in loop");
    let chain = [died, sched, spawned, back].map(|i| &ev[i]);
    for w in chain.windows(2) {
        assert!(w[0].t_ns <= w[1].t_ns && w[0].step <= w[1].step, "{w:?}");
    }
    assert!(chain[0].step > 0 && chain[3].step < steps, "{chain:?}");
    // The back-in-loop answer is at most the restart policy's backoff plus a start away.
    assert!(chain[3].t_ns - chain[0].t_ns < 5_000_000_000, "{chain:?}");
    // Event timestamps share the steps' monotonic clock. An event tagged step k happened after
    // step k-1's action went out and before step k's did (the state of step k may still be on
    // its way: a death seen in the gap between steps is tagged with the coming step).
    let k = chain[0].step as usize;
    let (before, this) = (&f.steps[k - 1].times, &f.steps[k].times);
    assert!(
        before.action_sent > 0
            && before.action_sent <= chain[0].t_ns
            && chain[0].t_ns <= this.action_sent,
        "{:?} between {} and {}",
        chain[0],
        before.action_sent,
        this.action_sent
    );
    // While TD3 was down its input is recorded as missing.
    let degraded = f
        .steps
        .iter()
        .filter(|r| r.record.inputs.td3.is_none())
        .count();
    assert!(degraded >= 1, "no degraded step recorded");
    assert!(ev
        .iter()
        .any(|e| matches!(e.kind, EventKind::Fallback { missing, .. } if missing & 2 != 0)));
    assert!(ev.iter().any(|e| e.kind == EventKind::Finished));

    let text = replay_matches(&path);
    assert!(text.contains(&format!("{steps} decisions match")), "{text}");

    let json = dir.path().join("r.json");
    let out = common::copilot()
        .arg("report")
        .arg(&path)
        .arg("--events")
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("died") && text.contains("td3 1"), "{text}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["event_counts"]["died"]["td3"], 1);
    assert_eq!(v["summary"]["restarts"]["td3"], 1);
    assert!(v["events"]
        .as_array()
        .unwrap()
        .iter()
        .any(|e| e["kind"] == "back-in-loop"));
}

#[test]
fn chaos_records_its_faults_in_a_run_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("chaos.run");
    let run = common::run_name("chaosrec");
    let out = common::copilot()
        .args([
            "chaos", "--scheme", "co-fb", "--steps", "300", "--run", &run,
        ])
        .args([
            "--kill",
            "blocker@100",
            "--stop",
            "human@150+10",
            "--record",
        ])
        .arg(&path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let f = read_all(&path).unwrap();
    let s = f.summary.expect("summary");
    assert_eq!((s.steps_run, s.lost_steps, s.duplicated_steps), (300, 0, 0));
    let has = |role, kind| {
        f.events
            .iter()
            .any(|e| e.role == Some(role) && e.kind == kind)
    };
    assert!(has(Role::Blocker, EventKind::FaultInjected));
    assert!(has(Role::Blocker, EventKind::Died));
    assert!(has(Role::Blocker, EventKind::BackInLoop));
    assert!(has(Role::Human, EventKind::Unresponsive), "{:?}", f.events);
    assert!(f.events.windows(2).all(|w| w[0].t_ns <= w[1].t_ns));
    replay_matches(&path);
}
