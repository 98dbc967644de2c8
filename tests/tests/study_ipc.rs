//! `copilot reproduce --ipc` runs the study through the multi-process runtime and gets the
//! in-process study's per-run rows exactly, for the trained agents (replayed EEG subjects, TD3
//! and DQN weights, blocker weights, handed to the role processes as the cached artifacts) and
//! for the stand-ins; it says which runtime produced the numbers and leaves no iceoryx2
//! resources behind.

use crate::common;

use std::path::Path;

/// A training configuration small enough for a test: the weights are poor, which does not matter
/// for the comparison (both runtimes load the same files).
const SMALL_TRAINING: &str = r#"
[td3]
total_steps = 3000
warmup_steps = 1000
eval_every = 1000
eval_steps = 200
eval_seeds = 2
max_attempts = 1

[dqn]
total_steps = 3000
warmup_steps = 1000
eps_decay_steps = 1000
eval_every = 1000
eval_steps = 200
eval_seeds = 2

[blocker]
updates = 2000
replay_steps = 5000
labelled_pairs = 5000
verify_targets = 2
"#;

fn reproduce(out: &Path, extra: &[&str]) -> String {
    let o = common::copilot()
        .args(["reproduce", "--quiet", "--out"])
        .arg(out)
        .args(extra)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "copilot reproduce {extra:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Every iceoryx2 service and node whose name starts with `prefix`.
fn leftovers(prefix: &str) -> Vec<String> {
    use iceoryx2::prelude::*;
    set_log_level(LogLevel::Error);
    let mut left = Vec::new();
    let _ = ipc::Service::list(copilot_ipc::namespace::config().unwrap(), |s| {
        let name = s.static_details.name().as_str().to_string();
        if name.starts_with(prefix) {
            left.push(name);
        }
        CallbackProgression::Continue
    });
    for n in copilot_ipc::nodes::list(prefix).unwrap() {
        left.push(format!("node {} (alive {})", n.name, n.alive));
    }
    left
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// Runs the same small study in-process and with `--ipc` and compares them.
fn compare(agents: &str, subjects: &str, steps: &str) {
    compare_with(agents, subjects, steps, &[]);
}

/// [`compare`] with more arguments for the multi-process study.
fn compare_with(agents: &str, subjects: &str, steps: &str, ipc_extra: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("train.toml");
    std::fs::write(&cfg, SMALL_TRAINING).unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    let cache = a.join("cache");
    let cache = cache.to_str().unwrap();
    let cfg = cfg.to_str().unwrap();
    let common_args = [
        "--agents",
        agents,
        "--subjects",
        subjects,
        "--steps",
        steps,
        "--train-config",
        cfg,
        "--cache",
        cache,
    ];
    reproduce(&a, &common_args);
    let prefix = common::run_name("study");
    let mut ipc_args = common_args.to_vec();
    ipc_args.extend(["--ipc", "--ipc-prefix", &prefix]);
    ipc_args.extend_from_slice(ipc_extra);
    let stdout = reproduce(&b, &ipc_args);
    assert!(stdout.contains("multi-process (iceoryx2)"), "{stdout}");

    let (ra, rb) = (read(&a.join("runs.csv")), read(&b.join("runs.csv")));
    let n: usize = subjects.parse().unwrap();
    // 2 environments x (6 schemes on the main set + 8 on the low-accuracy set) per subject.
    assert_eq!(ra.lines().count(), 1 + n * 2 * (6 + 8), "{ra}");
    for (x, y) in ra.lines().zip(rb.lines()) {
        assert_eq!(x, y, "in-process and multi-process rows differ");
    }
    assert_eq!(ra, rb);
    assert_eq!(read(&a.join("summary.csv")), read(&b.join("summary.csv")));

    // Which runtime produced the numbers, with the latency summary for the multi-process one.
    let rep_a = read(&a.join("REPORT.md"));
    let rep_b = read(&b.join("REPORT.md"));
    assert!(rep_a.contains("- runtime: **in-process**"), "{rep_a}");
    assert!(rep_b.contains("- runtime: **multi-process (iceoryx2)**"));
    assert!(rep_b.contains("end-to-end") && rep_b.contains("p99"));
    let sa: serde_json::Value = serde_json::from_str(&read(&a.join("statistics.json"))).unwrap();
    let sb: serde_json::Value = serde_json::from_str(&read(&b.join("statistics.json"))).unwrap();
    assert_eq!(sa["runtime"]["runtime"], "in-process");
    assert!(sa["runtime"]["ipc"].is_null());
    let ipc = &sb["runtime"]["ipc"];
    let runs = (n * 2 * 14) as u64;
    assert_eq!(ipc["runs"], runs);
    let online = ipc_extra.windows(2).any(|w| w == ["--human", "online"]);
    assert_eq!(ipc["processes_per_run"], if online { 5 } else { 4 });
    assert_eq!(ipc["deadline_misses"], 0);
    assert!(ipc["end_to_end_p50_us"].as_f64().unwrap() > 0.0);
    let steps: u64 = steps.parse().unwrap();
    assert_eq!(ipc["latency_steps"], runs * (steps - 1));
    assert_eq!(sa["claims"], sb["claims"]);

    let left = leftovers(&format!("copilot/{prefix}-"));
    assert!(left.is_empty(), "iceoryx2 resources left behind: {left:?}");
    let work = std::env::temp_dir().join(format!("copilot-study-{prefix}"));
    assert!(!work.exists(), "{} left behind", work.display());
}

#[test]
fn ipc_study_equals_in_process_study_with_trained_agents() {
    compare("real", "2", "150");
}

#[test]
fn an_online_decoding_study_equals_the_replayed_one() {
    // Every EEG subject's human decodes its calibration's raw windows in the loop, streamed by
    // a fifth process: the per-run rows are the in-process (replayed) study's.
    compare_with("real", "1", "100", &["--human", "online"]);
}

#[test]
fn ipc_study_equals_in_process_study_with_dqn_and_stand_ins() {
    compare("trained-dqn", "1", "100");
    compare("stand-in", "1", "100");
}

#[test]
fn a_bad_ipc_prefix_is_refused_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let o = common::copilot()
        .args(["reproduce", "--quiet", "--agents", "stand-in", "--ipc"])
        .args(["--ipc-prefix", "no/slashes", "--out"])
        .arg(dir.path().join("out"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("run prefix 'no/slashes'"), "{err}");
    assert!(!dir.path().join("out").join("REPORT.md").exists());
}

#[test]
fn an_interrupted_ipc_study_leaves_nothing_behind() {
    let dir = tempfile::tempdir().unwrap();
    let prefix = common::run_name("stop");
    let work = std::env::temp_dir().join(format!("copilot-study-{prefix}"));
    let out = dir.path().join("out");
    let cache = dir.path().join("cache");
    let mut child = common::copilot()
        .args([
            "reproduce",
            "--quiet",
            "--agents",
            "stand-in",
            "--steps",
            "300",
        ])
        .args(["--subjects", "2", "--ipc", "--ipc-prefix", &prefix, "--out"])
        .arg(&out)
        .arg("--cache")
        .arg(&cache)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until the multi-process runs have started (the work folder holds their files).
    let end = std::time::Instant::now() + std::time::Duration::from_secs(120);
    while !work.exists() {
        assert!(
            std::time::Instant::now() < end,
            "the study never started its runs"
        );
        assert!(child.try_wait().unwrap().is_none(), "the study ended early");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    std::thread::sleep(std::time::Duration::from_millis(300));
    // SIGTERM to the study alone: the run in flight finishes, the next one is not started.
    assert!(copilot_runtime::liveness::send_signal(
        child.id() as i32,
        15
    ));
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "an interrupted study must fail: {err}");
    assert!(err.contains("interrupted"), "{err}");
    assert!(!work.exists(), "{} left behind", work.display());
    assert!(!out.join("REPORT.md").exists(), "no partial report");
    let left = leftovers(&format!("copilot/{prefix}-"));
    assert!(left.is_empty(), "iceoryx2 resources left behind: {left:?}");
}
