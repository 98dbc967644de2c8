//! `copilot conformance --role human --online`: the suite plays the EEG source (blocks of the
//! calibration's montage) and judges the online human's answers. The Rust online human
//! (`copilot role human --mode online`) and the Python SDK's LDA example pass it; the plain
//! (state-driven) suite fails an online human, and the online suite fails a human that
//! answers states.

use crate::common;
use std::path::{Path, PathBuf};

/// The S001 calibration artifact, made in `dir`.
fn calibrate(dir: &Path) -> PathBuf {
    let out = common::copilot()
        .args(["calibrate", "--dataset", "eegmmidb", "--permutations", "0"])
        .arg("--path")
        .arg(common::repo().join("tests/data/eegmmidb/S001"))
        .arg("--out")
        .arg(dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    dir.join("eegmmidb-s01.calb")
}

/// `copilot conformance --role human [--online --calibration CAL] -- CMD`: success, stdout and
/// the JSON report.
fn conformance(
    dir: &Path,
    cal: Option<&Path>,
    tag: &str,
    extra: &[&str],
    cmd: &[String],
) -> (bool, String, serde_json::Value) {
    let json = dir.join(format!("{tag}.json"));
    let mut c = common::copilot();
    c.args(["conformance", "--role", "human", "--steps", "8"]);
    if let Some(cal) = cal {
        c.arg("--online").arg("--calibration").arg(cal);
    }
    c.args(extra);
    c.args(["--run", &common::run_name(tag), "--json"])
        .arg(&json)
        .arg("--")
        .args(cmd);
    let out = c.output().unwrap();
    let doc = serde_json::from_str(&std::fs::read_to_string(&json).unwrap_or_default())
        .unwrap_or(serde_json::Value::Null);
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        doc,
    )
}

fn rust_online_human(cal: &Path) -> Vec<String> {
    vec![
        common::bin_dir().join("copilot").display().to_string(),
        "role".into(),
        "human".into(),
        "--mode".into(),
        "online".into(),
        "--artifact".into(),
        cal.display().to_string(),
    ]
}

#[test]
fn the_rust_online_human_passes_the_online_suite_and_fails_the_state_suite() {
    let dir = tempfile::tempdir().unwrap();
    let cal = calibrate(dir.path());
    let (ok, out, doc) = conformance(
        dir.path(),
        Some(&cal),
        "conf-online",
        &[],
        &rust_online_human(&cal),
    );
    assert!(ok, "{out}");
    let names: Vec<&str> = doc["checks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["name"].as_str().unwrap())
        .collect();
    for want in [
        "starts",
        "answers-blocks",
        "live-block",
        "answer-depends-on-step-and-block",
        "ignores-other-montage",
        "ignores-non-finite-samples",
        "orchestrator-restart",
        "sigterm",
    ] {
        assert!(names.contains(&want), "{want}: {names:?}");
    }
    // Fed states, an online human answers none: the suite of the state-driven human fails it.
    let (ok, out, _) = conformance(
        dir.path(),
        None,
        "conf-online-states",
        &[],
        &rust_online_human(&cal),
    );
    assert!(!ok, "{out}");
    assert!(out.contains("FAIL  answers-steps"), "{out}");
}

#[test]
fn a_human_that_answers_states_fails_the_online_suite() {
    let dir = tempfile::tempdir().unwrap();
    let cal = calibrate(dir.path());
    let scripted = vec![
        common::bin_dir().join("copilot").display().to_string(),
        "role".into(),
        "human".into(),
        "--mode".into(),
        "scripted".into(),
    ];
    let (ok, out, _) = conformance(
        dir.path(),
        Some(&cal),
        "conf-online-scripted",
        &[],
        &scripted,
    );
    assert!(!ok, "{out}");
    assert!(out.contains("FAIL  answers-blocks"), "{out}");
}

#[test]
fn the_python_lda_online_human_passes_the_online_suite() {
    if copilot_testkit::skipped("the Python online human's conformance") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let cal = calibrate(dir.path());
    let py = copilot_testkit::python_path().display().to_string();
    let cmd = vec![
        "env".to_string(),
        format!("PYTHONPATH={}", common::repo().join("python/src").display()),
        py,
        "-B".into(),
        common::repo()
            .join("python/examples/lda_online_human.py")
            .display()
            .to_string(),
        "--run".into(),
        "{run}".into(),
    ];
    // It trains on S001 when it starts (MNE reads the six runs): more than the suite's default
    // 5 s before its node must appear.
    let (ok, out, _) = conformance(
        dir.path(),
        Some(&cal),
        "conf-online-py",
        &["--timeout-ms", "20000"],
        &cmd,
    );
    assert!(ok, "{out}");
}
