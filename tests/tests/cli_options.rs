//! One CLI convention: `--steps` and `--rate` are checked the same way by every command, with
//! the same words; `--env` has one default; `--agents` one vocabulary.

mod common;

fn run(args: &[&str]) -> (bool, String) {
    let out = common::copilot()
        .args(args)
        .env("RUST_BACKTRACE", "1")
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn steps_must_be_positive_in_every_command() {
    for cmd in ["run", "eval", "chaos", "reproduce", "conformance"] {
        for bad in ["-5", "0"] {
            let (ok, err) = run(&[cmd, "--steps", bad]);
            assert!(!ok, "{cmd} --steps {bad} was accepted");
            assert!(
                err.contains("must be positive") && err.contains(bad),
                "{cmd} --steps {bad}: {err}"
            );
            assert!(!err.contains("unexpected argument"), "{cmd}: {err}");
        }
        let (ok, err) = run(&[cmd, "--steps", "1000000000000"]);
        assert!(
            !ok && err.contains("at most 100000000 steps"),
            "{cmd}: {err}"
        );
        let (ok, err) = run(&[cmd, "--steps", "ten"]);
        assert!(!ok && err.contains("not a whole number"), "{cmd}: {err}");
    }
}

#[test]
fn every_pacing_command_checks_the_rate_the_same_way() {
    for cmd in ["run", "chaos"] {
        for bad in ["0", "-100"] {
            let (ok, err) = run(&[cmd, "--rate", bad, "--steps", "10"]);
            assert!(!ok, "{cmd} --rate {bad} was accepted");
            assert!(err.contains("--rate"), "{cmd} --rate {bad}: {err}");
            assert!(!err.contains("'-1'"), "{cmd}: {err}");
        }
    }
}

#[test]
fn one_env_default_and_one_agents_vocabulary() {
    for cmd in ["run", "eval", "chaos"] {
        let out = common::copilot().args([cmd, "--help"]).output().unwrap();
        let help = String::from_utf8_lossy(&out.stdout).into_owned();
        let env = help
            .split("--env <ENV>")
            .nth(1)
            .unwrap_or_else(|| panic!("{cmd} --help has no --env: {help}"));
        let default = env.split("[default: ").nth(1).unwrap_or_default();
        assert!(default.starts_with("invisible]"), "{cmd}: {env}");
    }
    for cmd in ["run", "reproduce"] {
        let out = common::copilot().args([cmd, "--help"]).output().unwrap();
        let help = String::from_utf8_lossy(&out.stdout).into_owned();
        assert!(
            help.contains("stand-in") && help.contains("trained"),
            "{cmd}: {help}"
        );
    }
    // The old words still parse (an invalid value would be a usage error naming it).
    let (_, err) = run(&["reproduce", "--agents", "real", "--steps", "0"]);
    assert!(!err.contains("invalid value 'real'"), "{err}");
    let (_, err) = run(&["run", "--agents", "builtin", "--steps", "0"]);
    assert!(!err.contains("invalid value 'builtin'"), "{err}");
}

#[test]
fn a_real_subject_runs_from_its_calibration_file_and_the_run_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let data = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/eegmmidb/S001");
    let out = common::copilot()
        .args([
            "calibrate",
            "--permutations",
            "0",
            "--dataset",
            "eegmmidb",
            "--path",
        ])
        .arg(&data)
        .arg("--out")
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let cal = std::fs::read_dir(dir.path())
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| p.extension().is_some_and(|x| x == "calb"))
        .expect("a calibration artifact");
    // The stand-in launch file has no {calibration}: the file would be ignored, so it is refused.
    let (ok, err) = run(&[
        "run",
        "--agents",
        "stand-in",
        "--steps",
        "5",
        "--calibration",
        cal.to_str().unwrap(),
    ]);
    assert!(!ok && err.contains("no {calibration} placeholder"), "{err}");
    // A launch file whose human replays {calibration}; the other roles are the stand-ins.
    let launch = dir.path().join("launch.toml");
    std::fs::write(
        &launch,
        r#"[roles.env]
command = ["{bin_dir}/copilot", "role", "env", "--run", "{run}", "--seed", "{seed}", "--env", "{env}"]
[roles.human]
command = ["{bin_dir}/copilot", "role", "human", "--run", "{run}", "--seed", "{seed}", "--mode", "replay", "--artifact", "{calibration}"]
[roles.td3]
command = ["{bin_dir}/copilot", "role", "td3", "--run", "{run}", "--seed", "{seed}", "--policy", "oracle"]
[roles.blocker]
command = ["{bin_dir}/copilot", "role", "blocker", "--run", "{run}", "--seed", "{seed}", "--model", "wall"]
"#,
    )
    .unwrap();
    let json = dir.path().join("run.json");
    let out = common::copilot()
        .args([
            "run",
            "--steps",
            "50",
            "--run",
            &common::run_name("realsubject"),
        ])
        .arg("--launch")
        .arg(&launch)
        .arg("--calibration")
        .arg(&cal)
        .arg("--record")
        .arg(dir.path().join("r.run"))
        .arg("--json")
        .arg(&json)
        .env("XDG_CACHE_HOME", dir.path().join("cache"))
        .output()
        .unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    );
    assert!(out.status.success(), "{stdout}\n{stderr}");
    let human = stdout
        .lines()
        .find(|l| l.trim_start().starts_with("human"))
        .unwrap_or_default();
    assert!(human.contains(cal.to_str().unwrap()), "{stdout}");
    // Nothing synthetic was calibrated or trained for this run.
    assert!(
        !stderr.contains("EEG subject") && !stderr.contains("TD3 ("),
        "{stderr}"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["artifacts"]["calibration"], cal.to_str().unwrap());
    assert!(v["commands"]["human"]
        .as_array()
        .unwrap()
        .iter()
        .any(|a| a == cal.to_str().unwrap()));
}

#[test]
fn every_command_that_prints_figures_documents_its_json_and_logs_without_colour_off_a_terminal() {
    for cmd in [
        "calibrate",
        "eval",
        "run",
        "runs",
        "report",
        "replay",
        "chaos",
        "conformance",
        "reproduce",
        "train",
    ] {
        let out = common::copilot().args([cmd, "--help"]).output().unwrap();
        let help = String::from_utf8_lossy(&out.stdout).into_owned();
        assert!(
            help.contains("--json"),
            "{cmd} --help has no --json: {help}"
        );
    }
    // Info logs of a short run, into a pipe: no colour codes.
    let out = common::copilot()
        .args([
            "run",
            "--agents",
            "stand-in",
            "--steps",
            "5",
            "--run",
            &common::run_name("nocolour"),
        ])
        .env("RUST_LOG", "info")
        .output()
        .unwrap();
    assert!(out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("INFO"), "no log line to check: {stderr}");
    assert!(
        !stderr.contains('\u{1b}'),
        "colour codes in a pipe: {stderr:?}"
    );
}
