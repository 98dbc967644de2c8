//! One CLI convention: `--steps` and `--rate` are checked the same way by every command, with
//! the same words; `--env` has one default; `--agents` one vocabulary.

use crate::common;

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
        "session",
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

/// `copilot train` feeds and reads the one artifact cache: the second call with the same master
/// seed, grid and config loads what the first trained (same bytes), `--retrain` trains again,
/// and both report the training seed that `run` and `reproduce` derive from the master seed.
#[test]
fn train_shares_the_artifact_cache_and_derives_the_training_seed() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("tiny.toml");
    std::fs::write(
        &cfg,
        "[td3]\ntotal_steps = 500\nwarmup_steps = 300\nbatch_size = 16\neval_every = 200\n\
         eval_steps = 50\neval_seeds = 1\nmax_attempts = 1\n\
         [blocker]\nupdates = 50\nreplay_steps = 500\nlabelled_pairs = 64\nverify_targets = 2\n",
    )
    .unwrap();
    let cache = dir.path().join("cache");
    let train = |out: &str, extra: &[&str]| {
        let out_dir = dir.path().join(out);
        let json = dir.path().join(format!("{out}.json"));
        let mut args = vec![
            "train".to_string(),
            "--env".into(),
            "visible".into(),
            "--seed".into(),
            "3".into(),
            "--config".into(),
            cfg.display().to_string(),
            "--cache".into(),
            cache.display().to_string(),
            "--out".into(),
            out_dir.display().to_string(),
            "--eval-runs".into(),
            "1".into(),
            "--eval-steps".into(),
            "20".into(),
            "--json".into(),
            json.display().to_string(),
        ];
        args.extend(extra.iter().map(|s| s.to_string()));
        let o = common::copilot().args(&args).output().unwrap();
        let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
        assert!(
            o.status.success(),
            "{stdout}{}",
            String::from_utf8_lossy(&o.stderr)
        );
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        let w = copilot_td3::Td3Weights::load(&out_dir.join("td3.td3w")).unwrap();
        (stdout, v, w)
    };
    let (first, v1, w1) = train("a", &[]);
    assert!(first.contains("TD3: trained now"), "{first}");
    assert!(first.contains("blocker: trained now"), "{first}");
    assert_eq!(v1["cached"], false);
    let seed = v1["training_seed"].as_u64().unwrap();
    assert_ne!(seed, 3, "the master seed is not the training seed");
    assert!(first.contains(&format!("training seed {seed}")), "{first}");
    let cached: Vec<_> = std::fs::read_dir(&cache)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    assert!(
        cached.iter().any(|f| f.starts_with("td3-visible-"))
            && cached.iter().any(|f| f.starts_with("blocker-visible-")),
        "{cached:?}"
    );

    let (second, v2, w2) = train("b", &[]);
    assert!(second.contains("TD3: loaded from the cache"), "{second}");
    assert!(
        second.contains("blocker: loaded from the cache"),
        "{second}"
    );
    assert_eq!(v2["cached"], true);
    assert_eq!(
        w1, w2,
        "the cached weights are the trained ones, summary included"
    );

    let (third, v3, w3) = train("c", &["--retrain"]);
    assert!(third.contains("TD3: trained now"), "{third}");
    assert_eq!(v3["cached"], false);
    // Same master seed, same training seed: retraining gives the same networks (only the
    // wall-clock seconds of the summary differ).
    assert_eq!(
        (&w1.actor, &w1.critic1, &w1.critic2),
        (&w3.actor, &w3.critic1, &w3.critic2)
    );
}

#[test]
fn run_names_that_are_paths_or_options_are_refused_at_once() {
    for cmd in ["run", "chaos"] {
        for bad in ["--run=..", "--run=.", "--run=-x"] {
            let (ok, err) = run(&[cmd, bad, "--steps", "5"]);
            assert!(!ok, "{cmd} {bad} was accepted");
            assert!(
                err.contains("start with a letter or a digit"),
                "{cmd} {bad}: {err}"
            );
        }
    }
}

#[test]
fn a_json_path_in_a_missing_folder_is_refused_and_no_folder_is_made() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nonexist");
    let json = missing.join("x.json");
    let out = common::copilot()
        .args(["runs", "--dir"])
        .arg(dir.path())
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "accepted: {err}");
    assert!(err.contains("does not exist"), "{err}");
    assert!(!missing.exists(), "the folder was made");
}

#[test]
fn an_export_extension_that_contradicts_the_format_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let run = common::record_stand_in_run(dir.path(), 50, "extension");
    let csv = dir.path().join("x.csv");
    let out = common::copilot()
        .args(["export"])
        .arg(&run)
        .args(["--format", "parquet", "--out"])
        .arg(&csv)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "accepted: {err}");
    assert!(
        err.contains("--format parquet") && err.contains("csv"),
        "{err}"
    );
    assert!(!csv.exists(), "a file was written");
    // The same format twice is fine.
    let out = common::copilot()
        .args(["export"])
        .arg(&run)
        .args(["--format", "csv", "--out"])
        .arg(&csv)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn a_subject_beside_a_calibration_file_is_refused_not_recorded() {
    let dir = tempfile::tempdir().unwrap();
    let cal = dir.path().join("s.calb");
    std::fs::write(&cal, b"not read").unwrap();
    let (ok, err) = run(&[
        "run",
        "--subject",
        "3",
        "--calibration",
        cal.to_str().unwrap(),
    ]);
    assert!(!ok, "accepted");
    assert!(
        err.contains("--subject 3 with --calibration") && err.contains("drop --subject"),
        "{err}"
    );
}

#[test]
fn calibrate_leave_one_run_out_labels_its_p_and_writes_the_csv_schema() {
    let dir = tempfile::tempdir().unwrap();
    let data = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/eegmmidb/S001");
    let (json, csv) = (dir.path().join("acc.json"), dir.path().join("post.csv"));
    let out = common::copilot()
        .args(["calibrate", "--dataset", "eegmmidb", "--cv", "grouped"])
        .args([
            "--channels",
            "C3,Cz,C4,FC3,FC4",
            "--permutations",
            "5",
            "--path",
        ])
        .arg(&data)
        .arg("--out")
        .arg(dir.path().join("cal"))
        .arg("--json")
        .arg(&json)
        .arg("--posteriors-csv")
        .arg(&csv)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("leave-one-run-out folds"), "{stdout}");
    assert!(stdout.contains("accuracy over 6 folds"), "{stdout}");
    assert!(
        stdout.contains("balanced accuracy and Wolpaw ITR (4.00 s per trial"),
        "{stdout}"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let s = &v["subjects"][0];
    // What the p line says is what the JSON marks: a bound at the floor, else a value.
    let p = &s["permutation"];
    assert_eq!(p["p_floor"].as_f64().unwrap(), 1.0 / 6.0);
    let fused_p = if p["p_is_floor"]["fused"].as_bool().unwrap() {
        "fused p <= 0.1667 (floor, 5 permutations)".to_string()
    } else {
        format!("fused p = {:.4}", p["p_fused"].as_f64().unwrap())
    };
    assert!(stdout.contains(&fused_p), "{fused_p}: {stdout}");
    assert!(s["trials_per_class"].is_array() && s.get("per_class").is_none());
    assert!(s["balanced_accuracy"]["fused"].as_f64().unwrap() > 0.0);
    let header = std::fs::read_to_string(&csv).unwrap();
    let header = header.lines().next().unwrap();
    assert!(
        header.starts_with("subject,trial,run,onset_sample,onset_s,fold,true_class,")
            && header.ends_with(",p_fused_both_feet"),
        "{header}"
    );
    // Grouped folds have no --folds; a --cv it does not know lists the two it does.
    let (ok, err) = run(&[
        "calibrate",
        "--dataset",
        "eegmmidb",
        "--path",
        "/",
        "--cv",
        "grouped",
        "--folds",
        "3",
        "--out",
        "/nonexistent/x",
    ]);
    assert!(
        !ok && err.contains("--folds 3 does not apply to --cv grouped"),
        "{err}"
    );
    let (ok, err) = run(&[
        "calibrate",
        "--dataset",
        "synthetic",
        "--cv",
        "runs",
        "--out",
        "x",
    ]);
    assert!(
        !ok && err.contains("stratified") && err.contains("grouped"),
        "{err}"
    );
}
