//! Run states from the truth (issue 28): the `.partial` file of a live run survives `copilot runs
//! --clean-partial`; a second run of a live run's name is refused at once with the owner's pid
//! and leaves the first run whole; a run stopped by Ctrl-C is listed and reported as
//! interrupted, with its steps done and asked.

use crate::common;

use copilot_protocol::services::RunName;
use std::path::Path;
use std::process::{Child, Output};
use std::time::{Duration, Instant};

/// A paced run with the stand-in agents, recorded into `dir/<run>.run`.
fn paced(dir: &Path, run: &str, steps: u64, rate: u32) -> Child {
    common::copilot()
        .args(["run", "--agents", "stand-in", "--quiet", "--run", run])
        .args(["--steps", &steps.to_string(), "--rate", &rate.to_string()])
        .arg("--record")
        .arg(dir.join(format!("{run}.run")))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap()
}

/// Wait (sleeping, up to 60 s) until the run's orchestrator is in the node registry and its
/// `.partial` file exists.
fn wait_live(dir: &Path, run: &str) {
    let name = RunName::new(run).unwrap();
    let partial = dir.join(format!("{run}.run.partial"));
    let until = Instant::now() + Duration::from_secs(60);
    loop {
        let live = copilot_runtime::liveness::other_orchestrator(&name)
            .unwrap()
            .is_some();
        if live && partial.is_file() {
            return;
        }
        assert!(Instant::now() < until, "run {run} never became live");
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn runs_json(dir: &Path, extra: &[&str]) -> serde_json::Value {
    let json = dir.join("runs.json");
    let out = common::copilot()
        .args(["runs", "--dir"])
        .arg(dir)
        .args(extra)
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap()
}

fn listed<'a>(v: &'a serde_json::Value, run: &str) -> &'a serde_json::Value {
    v["runs"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["name"] == run)
        .unwrap_or_else(|| panic!("{run} not listed: {v}"))
}

fn text(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn a_live_run_keeps_its_file_and_its_name() {
    let dir = tempfile::tempdir().unwrap();
    let run = common::run_name("live");
    let first = paced(dir.path(), &run, 400, 100);
    let pid = first.id();
    wait_live(dir.path(), &run);

    let v = runs_json(dir.path(), &["--clean-partial"]);
    let row = listed(&v, &run);
    assert_eq!(row["state"], "live", "{row}");
    assert!(row["status"].as_str().unwrap().contains(&pid.to_string()));
    assert_eq!(v["removed"].as_array().unwrap().len(), 0, "{v}");
    assert!(dir.path().join(format!("{run}.run.partial")).is_file());

    // The same name again, recording elsewhere: refused before it starts anything.
    let other = dir.path().join("other");
    std::fs::create_dir(&other).unwrap();
    let second = paced(&other, &run, 5, 100).wait_with_output().unwrap();
    assert!(!second.status.success(), "the second run was not refused");
    let err = text(&second);
    assert!(
        err.contains("is in use") && err.contains(&format!("pid {pid}")),
        "{err}"
    );
    assert!(
        std::fs::read_dir(&other).unwrap().next().is_none(),
        "the refused run wrote a file"
    );

    let first = first.wait_with_output().unwrap();
    assert!(first.status.success(), "{}", text(&first));
    let v = runs_json(dir.path(), &[]);
    let row = listed(&v, &run);
    assert_eq!(row["state"], "complete", "{row}");
    assert_eq!(row["steps"], 400);
}

#[test]
fn a_run_stopped_by_ctrl_c_is_interrupted_not_complete() {
    let dir = tempfile::tempdir().unwrap();
    let run = common::run_name("ctrlc");
    let child = paced(dir.path(), &run, 100_000, 200);
    wait_live(dir.path(), &run);
    std::thread::sleep(Duration::from_millis(300));
    // SAFETY: kill(2) on the pid of a child this test started and has not reaped.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGINT) }, 0);
    // The run says it was interrupted (and exits non-zero: it did not run what was asked).
    let out = child.wait_with_output().unwrap();
    assert!(text(&out).contains("interrupted after"), "{}", text(&out));

    let v = runs_json(dir.path(), &[]);
    let row = listed(&v, &run);
    assert_eq!(row["state"], "interrupted", "{row}");
    let status = row["status"].as_str().unwrap();
    assert!(status.ends_with("of 100000 steps"), "{status}");

    let report = common::copilot()
        .arg("report")
        .arg(dir.path().join(format!("{run}.run")))
        .output()
        .unwrap();
    assert!(report.status.success(), "{}", text(&report));
    let said = String::from_utf8_lossy(&report.stdout);
    assert!(
        said.lines()
            .next()
            .unwrap_or("")
            .contains("interrupted after"),
        "{said}"
    );
    assert!(said.contains("paced 200 Hz"), "{said}");
}
