//! Runs of different users never see each other: two "users" are two iceoryx2 namespaces of
//! this test process's user ($COPILOT_IPC_NAMESPACE, docs/PROTOCOL.md "The iceoryx2
//! namespace"). The same run name runs in both at once without a malformed frame or a restart,
//! and `copilot top --once` of one namespace finds only that namespace's runs.

use crate::common;

use copilot_ipc::namespace;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// A paced stand-in run in a namespace, stopped with SIGTERM (so that it removes its
/// iceoryx2 resources) when the test ends, however.
struct LiveRun {
    child: Child,
    log: PathBuf,
}

impl LiveRun {
    fn start(token: &str, run: &str, dir: &Path) -> LiveRun {
        let log = dir.join(format!("{token}-{run}.stderr"));
        let child = common::copilot()
            .env(namespace::NAMESPACE_ENV, token)
            .args([
                "run", "--agents", "stand-in", "--scheme", "co-fb", "--run", run,
            ])
            .args(["--rate", "50", "--steps", "1000000", "--record"])
            .arg(dir.join(format!("{token}-{run}.run")))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).expect("log file"))
            .spawn()
            .expect("starting copilot run");
        LiveRun { child, log }
    }

    fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for LiveRun {
    fn drop(&mut self) {
        if let Ok(pid) = i32::try_from(self.child.id()) {
            // SAFETY: kill(2) on our own child's pid.
            unsafe { libc::kill(pid, libc::SIGTERM) };
        }
        let start = Instant::now();
        while start.elapsed() < Duration::from_secs(20) {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn top(token: &str, args: &[&str], json: Option<&Path>) -> Output {
    let mut c: Command = common::copilot();
    c.env(namespace::NAMESPACE_ENV, token)
        .args(["top", "--once", "--sample-ms", "300"])
        .args(args);
    if let Some(j) = json {
        c.arg("--json").arg(j);
    }
    c.stdin(Stdio::null())
        .output()
        .expect("running copilot top")
}

/// `top --once --run RUN` in a namespace (waiting for the run to come up), as JSON.
fn snapshot(token: &str, run: &str, json: &Path) -> serde_json::Value {
    let out = top(token, &["--run", run, "--timeout-ms", "120000"], Some(json));
    assert!(
        out.status.success(),
        "top of {run} in {token}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_str(&std::fs::read_to_string(json).expect("the --json file"))
        .expect("the snapshot is JSON")
}

fn assert_healthy(snap: &serde_json::Value, run: &str) {
    assert_eq!(snap["run"], run, "{snap:#}");
    assert_eq!(snap["finished"], false, "{snap:#}");
    for r in snap["roles"].as_array().expect("roles") {
        assert_eq!(r["state"], "alive", "{r}");
        assert_eq!(r["restarts"], 0, "{r}");
        assert_eq!(r["malformed"], 0, "{r}");
    }
}

#[test]
fn two_users_run_the_same_name_apart_and_top_lists_only_its_users_runs() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (a, b) = (
        format!("t{}a", std::process::id()),
        format!("t{}b", std::process::id()),
    );
    let twin = common::run_name("twin");
    let only_b = common::run_name("onlyb");

    let a_twin = LiveRun::start(&a, &twin, dir.path());
    let b_twin = LiveRun::start(&b, &twin, dir.path());
    let b_only = LiveRun::start(&b, &only_b, dir.path());

    // The same run name, live in both namespaces at once: each healthy, each advancing.
    let sa = snapshot(&a, &twin, &dir.path().join("a1.json"));
    let sb = snapshot(&b, &twin, &dir.path().join("b1.json"));
    assert_healthy(&sa, &twin);
    assert_healthy(&sb, &twin);
    let _ = snapshot(&b, &only_b, &dir.path().join("b-only.json"));
    let sa2 = snapshot(&a, &twin, &dir.path().join("a2.json"));
    assert_healthy(&sa2, &twin);
    assert!(
        sa2["step"].as_u64() > sa["step"].as_u64(),
        "{sa:#} then {sa2:#}"
    );

    // Without --run, top picks the only run of its namespace: A has one, B has two.
    let json = dir.path().join("a-any.json");
    let out = top(&a, &["--timeout-ms", "5000"], Some(&json));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let any: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(any["run"], twin.as_str());
    let out = top(&b, &["--timeout-ms", "5000"], None);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success());
    assert!(err.contains("2 runs are publishing"), "{err}");
    assert!(err.contains(&twin) && err.contains(&only_b), "{err}");

    // A run of the other namespace is not found, and the runs A sees are A's alone.
    let out = top(&a, &["--run", &only_b, "--timeout-ms", "500"], None);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success());
    // "...; runs publishing now: a, b. Start it with ..." (the sentence names the run asked for).
    let seen = err
        .split("runs publishing now: ")
        .nth(1)
        .and_then(|rest| rest.split(". ").next())
        .unwrap_or_else(|| panic!("no list of the runs publishing: {err}"));
    assert!(seen.contains(&twin) && !seen.contains(&only_b), "{err}");

    // Each namespace has its own root folder, of this user only.
    for token in [&a, &b] {
        let ns = namespace::namespace(namespace::euid(), Some(token)).unwrap();
        let root = namespace::root_path(&ns);
        let m = std::fs::metadata(&root).unwrap_or_else(|e| panic!("{root}: {e}"));
        use std::os::unix::fs::PermissionsExt;
        assert_eq!(m.permissions().mode() & 0o022, 0, "{root}");
    }
    for r in [&a_twin, &b_twin, &b_only] {
        let log = r.log();
        assert!(!log.contains("malformed"), "{log}");
    }
    drop((a_twin, b_twin, b_only));
    // The stopped runs left nothing registered in either namespace.
    for token in [&a, &b] {
        let out = top(token, &["--timeout-ms", "200"], None);
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(err.contains("no run is publishing"), "{token}: {err}");
    }
    // The namespaces are this test's alone: remove their folders and shared-memory files
    // together (removing only one half would confuse iceoryx2's registry).
    for token in [&a, &b] {
        let ns = namespace::namespace(namespace::euid(), Some(token)).unwrap();
        let _ = std::fs::remove_dir_all(namespace::root_path(&ns));
        let prefix = namespace::prefix("iox2_", &ns);
        for e in std::fs::read_dir("/dev/shm")
            .into_iter()
            .flatten()
            .flatten()
        {
            if e.file_name().to_string_lossy().starts_with(&prefix) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
}
