//! Foreign frames never displace a real answer: a process publishing TD3 frames into a live
//! lockstep `copilot chaos --verify` run (another run's id, a past step, a far-future step, or
//! a flood of them) leaves the run equal to the fault-free run, and every rejected frame is
//! counted with that process's pid as its sender (issue 29, item 4).

use crate::common;
use copilot_runfile::recorder::{read_all, EventKind};
use std::path::Path;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

const STEPS: u64 = 2000;

/// What one chaos run with an injector gave: the chaos JSON, the injector's JSON, the run file.
struct Injected {
    chaos: serde_json::Value,
    injector: serde_json::Value,
    run_file: copilot_runfile::recorder::RunFile,
    /// `copilot report --json` of the run file.
    report: serde_json::Value,
}

/// Wait for the injector to end by itself (it ends when the run's environment is gone); kill
/// it after `within`.
fn reap(mut child: Child, within: Duration) {
    let t0 = Instant::now();
    loop {
        if let Ok(Some(_)) = child.try_wait() {
            return;
        }
        if t0.elapsed() > within {
            let _ = child.kill();
            let _ = child.wait();
            panic!("the injector did not end within {within:?} of the run's end");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn json(path: &Path) -> serde_json::Value {
    let text =
        std::fs::read_to_string(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

/// A lockstep chaos run (restart-and-wait: config/faults/chaos.toml) of `STEPS` steps with the
/// faults `faults`, an injector of `mode` publishing into it from the start.
fn chaos_with_injector(test: &str, mode: &str, faults: &[&str]) -> Injected {
    let dir = tempfile::tempdir().unwrap();
    let run = common::run_name(test);
    let inj_json = dir.path().join("injector.json");
    let chaos_json = dir.path().join("chaos.json");
    let run_path = dir.path().join("chaos.run");
    let injector = common::copilot()
        .args([
            "inject", "--run", &run, "--mode", mode, "--max-ms", "300000",
        ])
        .arg("--json")
        .arg(&inj_json)
        .stdout(Stdio::null())
        .spawn()
        .expect("starting copilot inject");
    let out = common::copilot()
        .args(["chaos", "--scheme", "co-fb", "--run", &run])
        .args(["--steps", &STEPS.to_string(), "--verify"])
        .args(faults)
        .arg("--json")
        .arg(&chaos_json)
        .arg("--record")
        .arg(&run_path)
        .output()
        .unwrap();
    reap(injector, Duration::from_secs(30));
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let report_json = dir.path().join("report.json");
    let rep = common::copilot()
        .arg("report")
        .arg(&run_path)
        .arg("--json")
        .arg(&report_json)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&rep.stdout).into_owned();
    assert!(
        rep.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&rep.stderr)
    );
    let injector = json(&inj_json);
    let pid = injector["pid"].as_u64().unwrap();
    if mode != "past-step" {
        // The report prints the rejected frames per sender.
        assert!(text.contains("rejected frames by sender:"), "{text}");
        assert!(text.contains(&format!("pid {pid}")), "{text}");
    }
    Injected {
        chaos: json(&chaos_json),
        injector,
        run_file: read_all(&run_path).unwrap(),
        report: json(&report_json),
    }
}

/// The run equals the fault-free run and TD3 was never missing.
fn assert_undisturbed(r: &Injected) {
    let v = &r.chaos["verification"];
    assert_eq!(v["must_equal"], true, "{v}");
    assert_eq!(v["against_fault_free"]["steps"], STEPS, "{v}");
    assert_eq!(v["against_fault_free"]["differing_steps"], 0, "{v}");
    assert_eq!(v["resimulation"]["differing_steps"], 0, "{v}");
    assert_eq!(r.chaos["steps_done"], STEPS);
    assert_eq!(r.chaos["degraded_steps"], 0, "{}", r.chaos["degraded_by"]);
    assert!(
        r.injector["frames_sent"].as_u64().unwrap() > STEPS / 2,
        "{}",
        r.injector
    );
}

/// The rejected frames the chaos report and the run file's `rejected` events give the injector
/// (by reason), and that nobody else sent any.
fn rejected_from_injector(r: &Injected) -> std::collections::BTreeMap<String, u64> {
    let pid = r.injector["pid"].as_u64().unwrap();
    let by_sender = r.chaos["rejected_by_sender"]["td3"]
        .as_object()
        .cloned()
        .unwrap_or_default();
    let keys: Vec<&String> = by_sender.keys().collect();
    assert_eq!(keys, [&pid.to_string()], "senders: {by_sender:?}");
    let mut from_report = std::collections::BTreeMap::new();
    for (reason, n) in by_sender[&pid.to_string()].as_object().unwrap() {
        from_report.insert(reason.clone(), n.as_u64().unwrap());
    }
    let mut from_file = std::collections::BTreeMap::new();
    for e in &r.run_file.events {
        if let EventKind::Rejected {
            reason,
            sender,
            frames,
        } = e.kind
        {
            assert_eq!(u64::from(sender), pid, "{e:?}");
            *from_file.entry(reason.name().to_string()).or_insert(0) += u64::from(frames);
        }
        // No frame of the injector made TD3 missing.
        assert!(!matches!(e.kind, EventKind::Malformed { .. }), "{e:?}");
    }
    assert_eq!(from_file, from_report);
    // `copilot report` reads the same counts back from the run file.
    let reported = &r.report["rejected_by_sender"]["td3"][pid.to_string()];
    for (reason, n) in &from_report {
        assert_eq!(
            reported[reason].as_u64(),
            Some(*n),
            "{}",
            r.report["rejected_by_sender"]
        );
        assert_eq!(
            r.report["event_counts"][format!("rejected:{reason}")]["td3"].as_u64(),
            Some(*n)
        );
    }
    from_report
}

#[test]
fn another_runs_frames_leave_the_run_equal_to_the_fault_free_run() {
    let r = chaos_with_injector("inj-run", "wrong-run", &[]);
    assert_undisturbed(&r);
    let by = rejected_from_injector(&r);
    assert!(
        by.get("wrong-run").copied().unwrap_or(0) > STEPS / 2,
        "{by:?}"
    );
}

#[test]
fn far_future_steps_leave_the_run_equal_to_the_fault_free_run() {
    let r = chaos_with_injector("inj-future", "future-step", &[]);
    assert_undisturbed(&r);
    let by = rejected_from_injector(&r);
    assert!(
        by.get("wrong-step").copied().unwrap_or(0) > STEPS / 2,
        "{by:?}"
    );
}

#[test]
fn past_steps_of_another_process_are_no_late_answers_of_td3() {
    let r = chaos_with_injector("inj-past", "past-step", &[]);
    assert_undisturbed(&r);
    // Old steps are late, not malformed: ignored and counted, but not as TD3's late answers.
    assert!(
        r.chaos["late_frames"].as_u64().unwrap() > STEPS / 2,
        "{}",
        r.chaos
    );
    let s = r.run_file.summary.expect("summary");
    assert_eq!(s.late, [0, 0, 0]);
    assert!(r.chaos["rejected_by_sender"].get("td3").is_none());
}

/// A flood (as fast as the injector can) while TD3 is killed and stopped: restart-and-wait
/// still takes the real TD3's answers, the restarted process's among them.
#[test]
fn a_flood_through_td3_restarts_leaves_the_run_equal_to_the_fault_free_run() {
    let r = chaos_with_injector(
        "inj-flood",
        "flood",
        &["--kill", "td3@500", "--stop", "td3@1200+5"],
    );
    assert_undisturbed(&r);
    assert!(
        r.chaos["restarts"]["td3"].as_u64().unwrap() >= 2,
        "{}",
        r.chaos
    );
    let by = rejected_from_injector(&r);
    for reason in ["wrong-run", "wrong-step"] {
        assert!(by.get(reason).copied().unwrap_or(0) > STEPS / 2, "{by:?}");
    }
    assert!(
        r.injector["frames_sent"].as_u64().unwrap() > 10 * STEPS,
        "{}",
        r.injector
    );
}
