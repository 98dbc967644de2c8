//! `copilot top` against a live paced run of the built binaries: `--once --json` gives a snapshot
//! that matches the run, and the terminal UI, started inside a detached tmux session, shows its
//! panels, quits on `q` with exit status 0 and gives the terminal back (main screen, cooked
//! mode). Also: a run name nobody publishes under is said plainly, with a non-zero exit.
//! Every wait below polls with sleeps and has a generous bound; nothing asserts a duration.

use crate::common;

use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// The run (and its roles, which hold this test's pipes) is killed when the test ends, however.
struct KillOnDrop(Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// A tmux server of this test alone (its own socket), killed when the test ends.
struct Tmux {
    socket: String,
}

impl Tmux {
    fn new(test: &str) -> Tmux {
        let probe = Command::new("tmux").arg("-V").output();
        match probe {
            Ok(o) if o.status.success() => {}
            other => panic!(
                "this test needs tmux (it drives `copilot top` in a real terminal): install it (apt-get install tmux); `tmux -V` gave {other:?}"
            ),
        }
        Tmux {
            socket: format!("copilot-{}-{}", test, std::process::id()),
        }
    }

    fn cmd(&self, args: &[&str]) -> Output {
        let out = Command::new("tmux")
            .arg("-L")
            .arg(&self.socket)
            .args(args)
            .stdin(Stdio::null())
            .output()
            .expect("running tmux");
        assert!(
            out.status.success(),
            "tmux {args:?} failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        out
    }

    fn text(&self, args: &[&str]) -> String {
        String::from_utf8_lossy(&self.cmd(args).stdout).into_owned()
    }

    fn pane(&self) -> String {
        self.text(&["capture-pane", "-p", "-t", "top"])
    }

    fn alternate_screen(&self) -> String {
        self.text(&["display-message", "-p", "-t", "top", "#{alternate_on}"])
            .trim()
            .to_string()
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        let _ = Command::new("tmux")
            .arg("-L")
            .arg(&self.socket)
            .arg("kill-server")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status();
    }
}

/// Poll `what` every 200 ms until it returns `Some`, failing with `describe` after `bound`.
fn poll<T>(
    bound: Duration,
    mut what: impl FnMut() -> Option<T>,
    describe: impl Fn() -> String,
) -> T {
    let start = Instant::now();
    loop {
        if let Some(v) = what() {
            return v;
        }
        assert!(start.elapsed() < bound, "gave up waiting: {}", describe());
        std::thread::sleep(Duration::from_millis(200));
    }
}

fn once(run: &str, json: &Path) -> serde_json::Value {
    let out = common::copilot()
        .args(["top", "--run", run, "--once", "--sample-ms", "500"])
        .args(["--timeout-ms", "120000", "--json"])
        .arg(json)
        .stdin(Stdio::null())
        .output()
        .expect("running copilot top --once");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "copilot top --once failed: {}\n{stdout}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("p99") && stdout.contains("co-fb"),
        "{stdout}"
    );
    let text = std::fs::read_to_string(json).expect("the --json file");
    serde_json::from_str(&text).expect("the snapshot is JSON")
}

#[test]
fn top_shows_a_live_run_once_as_json_and_in_tmux() {
    let tmux = Tmux::new("top");
    let dir = tempfile::tempdir().expect("temp dir");
    let run = common::run_name("top");
    let log = dir.path().join("run.stderr");
    let _orch = common::copilot()
        .args([
            "run", "--agents", "stand-in", "--scheme", "co-fb", "--run", &run,
        ])
        .args(["--rate", "200", "--steps", "1000000", "--record"])
        .arg(dir.path().join("top.run"))
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).expect("log file"))
        .spawn()
        .map(KillOnDrop)
        .expect("starting copilot run");
    let run_log = || std::fs::read_to_string(&log).unwrap_or_default();

    // (a) One snapshot for scripts, twice: the run goes on between them.
    let first = once(&run, &dir.path().join("a.json"));
    assert_eq!(first["run"], run.as_str());
    assert_eq!(first["scheme"], "co-fb", "{first:#}");
    assert_eq!(first["steps_requested"], 1_000_000);
    assert_eq!(first["finished"], false);
    let roles: Vec<(&str, bool)> = first["roles"]
        .as_array()
        .expect("roles")
        .iter()
        .map(|r| (r["role"].as_str().unwrap_or(""), r["alive"] == true))
        .collect();
    assert_eq!(
        roles,
        [
            ("env", true),
            ("human", true),
            ("td3", true),
            ("blocker", true)
        ],
        "{first:#}"
    );
    for r in first["roles"].as_array().expect("roles") {
        assert_eq!(r["state"], "alive");
        assert_eq!(r["restarts"], 0, "{r}");
        assert_eq!(r["malformed"], 0, "{r}");
    }
    assert!(
        first["steps_per_s"].as_f64().expect("rate") > 0.0,
        "{first:#}"
    );
    assert!(first["window_steps"].as_u64().expect("window") > 0);
    let stages = first["stages"].as_array().expect("stages");
    for name in [
        "state->human",
        "state->td3",
        "state->blocker",
        "decision",
        "end-to-end",
    ] {
        let st = stages
            .iter()
            .find(|s| s["stage"] == name)
            .unwrap_or_else(|| panic!("stage {name} missing: {first:#}"));
        let (p50, p99) = (
            st["p50_us"].as_f64().unwrap(),
            st["p99_us"].as_f64().unwrap(),
        );
        assert!(p50 > 0.0 && p99 >= p50, "{st}");
        assert!(st["n"].as_u64().unwrap() > 0, "{st}");
    }
    let second = once(&run, &dir.path().join("b.json"));
    let (s1, s2) = (
        first["step"].as_u64().expect("step"),
        second["step"].as_u64().expect("step"),
    );
    assert!(s2 > s1, "the step count did not increase: {s1} then {s2}");
    assert!(
        second["totals"]["closer"].as_u64().unwrap() >= first["totals"]["closer"].as_u64().unwrap()
    );

    // (b) The terminal UI in a detached 120x40 tmux session.
    let bin = common::bin_dir().join("copilot");
    let status = dir.path().join("top.status");
    let script = format!(
        "'{}' top --run '{}' --timeout-ms 120000; echo \"top-exit=$?\" > '{}'; echo top-exit-shown; stty -a; sleep 600",
        bin.display(),
        run,
        status.display()
    );
    tmux.cmd(&[
        "new-session",
        "-d",
        "-s",
        "top",
        "-x",
        "120",
        "-y",
        "40",
        "sh",
        "-c",
        &script,
    ]);
    let want = [
        "copilot top",
        "scheme co-fb",
        "roles",
        "env",
        "human",
        "td3",
        "blocker",
        "p50",
        "p99",
        "end-to-end",
        "[live]",
        "q: quit",
    ];
    let shown = poll(
        Duration::from_secs(120),
        || {
            let p = tmux.pane();
            want.iter().all(|w| p.contains(w)).then_some(p)
        },
        || {
            format!(
                "panels not shown; pane:\n{}\nrun log:\n{}",
                tmux.pane(),
                run_log()
            )
        },
    );
    assert!(shown.contains(&format!("run {run}")), "{shown}");
    assert_eq!(
        tmux.alternate_screen(),
        "1",
        "the view is on the alternate screen"
    );

    tmux.cmd(&["send-keys", "-t", "top", "q"]);
    let exit = poll(
        Duration::from_secs(60),
        || std::fs::read_to_string(&status).ok(),
        || format!("copilot top did not exit on q; pane:\n{}", tmux.pane()),
    );
    assert_eq!(exit.trim(), "top-exit=0", "pane:\n{}", tmux.pane());
    // The terminal is given back: the main screen (without the view), cooked mode with echo.
    let pane = poll(
        Duration::from_secs(30),
        || {
            let p = tmux.pane();
            p.contains("top-exit-shown").then_some(p)
        },
        || format!("the shell did not go on after top; pane:\n{}", tmux.pane()),
    );
    assert_eq!(
        tmux.alternate_screen(),
        "0",
        "still on the alternate screen"
    );
    assert!(
        !pane.contains("p99"),
        "the view is still on screen:\n{pane}"
    );
    let pane = poll(
        Duration::from_secs(30),
        || {
            let p = tmux.pane();
            p.contains("icanon").then_some(p)
        },
        || format!("no stty output; pane:\n{}", tmux.pane()),
    );
    let flags: Vec<&str> = pane.split_whitespace().collect();
    for f in ["icanon", "echo", "icrnl", "opost"] {
        assert!(
            flags.contains(&f),
            "the terminal is left in raw mode ({f} off):\n{pane}"
        );
    }
}

#[test]
fn top_says_clearly_that_no_run_of_that_name_is_publishing() {
    let run = common::run_name("nobody");
    let out = common::copilot()
        .args(["top", "--run", &run, "--once", "--timeout-ms", "300"])
        .stdin(Stdio::null())
        .output()
        .expect("running copilot top");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "exit 0 without a run: {err}");
    for w in [
        format!("no run named '{run}' is publishing"),
        format!("copilot/{run}/orchestrator/telemetry"),
        format!("copilot run --run {run}"),
        "check the name".to_string(),
    ] {
        assert!(err.contains(&w), "{w:?} missing in: {err}");
    }
    assert!(!err.contains("panicked"), "{err}");
    // The live view without a terminal says what to use instead.
    let out = common::copilot()
        .args(["top", "--run", &run, "--timeout-ms", "300"])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .output()
        .expect("running copilot top");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("--once"), "{err}");
}
