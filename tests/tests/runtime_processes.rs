//! Process-level behaviour of the runtime: paced runs, clean shutdown of every role on SIGTERM,
//! and no iceoryx2 resources of a run left behind.

use crate::common;

use copilot_ipc::nodes;
use copilot_runfile::recorder::read_all;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn files_under(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    if let Ok(rd) = std::fs::read_dir(dir) {
        for e in rd.flatten() {
            let p = e.path();
            if p.is_dir() {
                files_under(&p, out);
            } else {
                out.push(p);
            }
        }
    }
}

/// Hashes (file stems) of the iceoryx2 services whose static config names this run.
fn service_hashes(run: &str) -> Vec<String> {
    // The registry of the user's iceoryx2 namespace (docs/PROTOCOL.md).
    let cfg = copilot_ipc::namespace::config().unwrap();
    let prefix = cfg.global.prefix.as_str();
    let mut files = Vec::new();
    files_under(Path::new(&cfg.global.service_dir().to_string()), &mut files);
    files
        .into_iter()
        .filter(|p| p.extension().is_some_and(|e| e == "service"))
        .filter(|p| {
            std::fs::read(p)
                .map(|b| b.windows(run.len()).any(|w| w == run.as_bytes()))
                .unwrap_or(false)
        })
        .filter_map(|p| {
            p.file_stem()
                .map(|s| s.to_string_lossy().trim_start_matches(prefix).to_string())
        })
        .collect()
}

fn sleep_until<F: FnMut() -> bool>(timeout: Duration, mut cond: F) -> bool {
    let end = Instant::now() + timeout;
    while Instant::now() < end {
        if cond() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    cond()
}

#[test]
fn paced_run_leaves_no_iceoryx2_resources_behind() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("paced.run");
    let run = common::run_name("paced");
    let prefix = format!("copilot/{run}/");
    let mut child = common::copilot()
        .args([
            "run", "--agents", "stand-in", "--rate", "200", "--steps", "400", "--run", &run,
            "--record",
        ])
        .arg(&path)
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    // While it runs: five nodes and sixteen services (eight pub-sub + their events).
    let up = sleep_until(Duration::from_secs(20), || {
        nodes::list(&prefix).map(|n| n.len() == 5).unwrap_or(false)
    });
    assert!(up, "the five nodes of the run never appeared");
    let hashes = service_hashes(&run);
    assert_eq!(hashes.len(), 16, "{hashes:?}");
    assert!(child.wait().unwrap().success());

    assert_eq!(nodes::list(&prefix).unwrap(), vec![]);
    assert!(service_hashes(&run).is_empty());
    let mut files = Vec::new();
    files_under(Path::new("/dev/shm"), &mut files);
    let root = copilot_ipc::namespace::config()
        .unwrap()
        .global
        .root_path()
        .to_string();
    files_under(Path::new(&root), &mut files);
    for f in files {
        let name = f.to_string_lossy().to_string();
        for h in &hashes {
            assert!(!name.contains(h.as_str()), "stale iceoryx2 file {name}");
        }
    }

    let f = read_all(&path).unwrap();
    let s = f.summary.unwrap();
    assert_eq!(s.steps_run, 400);
    // Paced: every step after the first has a schedule, and the states follow it in order:
    // one period after the previous time, or (the default --late anchor, after a release more
    // than half a period late, which a loaded machine makes) one period after that release.
    for w in f.steps.windows(2).skip(1) {
        let (prev, next) = (&w[0].times, &w[1].times);
        assert!(next.scheduled > prev.scheduled);
        assert!(prev.state_sent >= prev.scheduled, "a state before its time");
        if prev.state_sent - prev.scheduled > 2_500_000 {
            assert_eq!(next.scheduled - prev.state_sent, 5_000_000);
        } else {
            assert_eq!(next.scheduled - prev.scheduled, 5_000_000);
        }
    }
}

#[test]
fn every_role_exits_cleanly_on_sigterm() {
    let bins = common::bin_dir();
    for (bin, extra) in [
        ("copilot-env", vec![]),
        ("copilot-human", vec!["--mode", "scripted"]),
        ("copilot-td3", vec!["--policy", "random"]),
        ("copilot-blocker", vec!["--model", "wall"]),
    ] {
        let run = common::run_name("sigterm");
        let prefix = format!("copilot/{run}/");
        let mut child = Command::new(bins.join(bin))
            .args(["--run", &run])
            .args(extra)
            .spawn()
            .unwrap();
        let up = sleep_until(Duration::from_secs(10), || {
            nodes::list(&prefix).map(|n| n.len() == 1).unwrap_or(false)
        });
        assert!(up, "{bin} never registered its node");
        let st = Command::new("kill")
            .args(["-TERM", &child.id().to_string()])
            .status()
            .unwrap();
        assert!(st.success());
        let exited = sleep_until(Duration::from_secs(3), || {
            matches!(child.try_wait(), Ok(Some(_)))
        });
        assert!(exited, "{bin} ignored SIGTERM");
        assert!(
            child.wait().unwrap().success(),
            "{bin} exited with an error"
        );
        // A clean exit removes the node; nothing is left for cleanup.
        assert_eq!(nodes::list(&prefix).unwrap(), vec![], "{bin}");
    }
}

#[test]
fn a_bad_launch_command_fails_fast_with_a_named_error() {
    let dir = tempfile::tempdir().unwrap();
    let launch = dir.path().join("launch.toml");
    let bins = common::bin_dir();
    let b = bins.display();
    std::fs::write(
        &launch,
        format!(
            r#"[roles.env]
command = ["{b}/copilot-env", "--run", "{{run}}"]
[roles.human]
command = ["{b}/copilot-human", "--run", "{{run}}"]
[roles.td3]
command = ["{b}/copilot-td3", "--run", "{{run}}", "--policy", "no-such-policy"]
[roles.blocker]
command = ["{b}/copilot-blocker", "--run", "{{run}}"]
"#
        ),
    )
    .unwrap();
    let run = common::run_name("badlaunch");
    let t0 = Instant::now();
    let out = common::copilot()
        .args(["run", "--steps", "10", "--run", &run, "--launch"])
        .arg(&launch)
        .arg("--record")
        .arg(dir.path().join("x.run"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("td3 process exited"), "{err}");
    assert!(t0.elapsed() < Duration::from_secs(10));
    assert_eq!(nodes::list(&format!("copilot/{run}/")).unwrap(), vec![]);
}
