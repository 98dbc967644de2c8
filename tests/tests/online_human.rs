//! The online human on real EEG: EEGMMIDB S001 from the tree is calibrated, then a lockstep
//! run streams its raw windows from the EEG source process (`copilot role eeg`) to the human
//! process, which decodes every window in the loop. The run records exactly the steps of the
//! run whose human replays the calibration's out-of-fold outputs, and its latency splits the
//! human's time into state -> EEG block, EEG block -> human and decode.

use crate::common;

use copilot_runfile::recorder::read_all;
use std::path::{Path, PathBuf};

const STEPS: u64 = 150;
const SEED: u64 = 5;

/// A launch file with the given human (and, for the online human, the EEG source), the oracle
/// in the TD3 role and the exact wall blocker.
fn launch(dir: &Path, online: bool) -> PathBuf {
    let role = |name: &str, args: &str| {
        format!(
            "[roles.{name}]\ncommand = [\"{{bin_dir}}/copilot\", \"role\", \"{name}\", \"--run\", \"{{run}}\", \"--seed\", \"{{seed}}\"{args}]\n"
        )
    };
    let mut text = role("env", ", \"--env\", \"{env}\"");
    text += &role("td3", ", \"--policy\", \"oracle\"");
    text += &role("blocker", ", \"--model\", \"wall\"");
    if online {
        text += &role("eeg", ", \"--artifact\", \"{calibration}\"");
        text += &role(
            "human",
            ", \"--mode\", \"online\", \"--artifact\", \"{calibration}\"",
        );
    } else {
        text += &role(
            "human",
            ", \"--mode\", \"replay\", \"--artifact\", \"{calibration}\"",
        );
    }
    let path = dir.join(if online { "online.toml" } else { "replay.toml" });
    std::fs::write(&path, text).unwrap();
    path
}

fn run(dir: &Path, cal: &Path, online: bool) -> (PathBuf, serde_json::Value) {
    run_with(dir, cal, online, &[])
}

fn run_with(dir: &Path, cal: &Path, online: bool, extra: &[&str]) -> (PathBuf, serde_json::Value) {
    let tag = match (online, extra.is_empty()) {
        (true, true) => "online",
        (false, _) => "replay",
        (true, false) => "online-paced",
    };
    let record = dir.join(format!("{tag}.run"));
    let json = dir.join(format!("{tag}.json"));
    let out = common::copilot()
        .args(["run", "--scheme", "co-fb", "--env", "invisible", "--quiet"])
        .args(["--steps", &STEPS.to_string(), "--seed", &SEED.to_string()])
        .arg("--launch")
        .arg(launch(dir, online))
        .arg("--calibration")
        .arg(cal)
        .args(["--run", &common::run_name(tag), "--record"])
        .arg(&record)
        .arg("--json")
        .arg(&json)
        .arg("--cache")
        .arg(dir.join("cache"))
        .args(extra)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{tag}: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let doc = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    (record, doc)
}

/// The S001 calibration artifact, made in `dir`.
fn calibrate(dir: &Path) -> PathBuf {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/eegmmidb/S001");
    let out = common::copilot()
        .args(["calibrate", "--dataset", "eegmmidb", "--permutations", "0"])
        .arg("--path")
        .arg(&data)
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

#[test]
fn online_decoding_of_s001_records_the_replayed_runs_steps() {
    let dir = tempfile::tempdir().unwrap();
    let cal = calibrate(dir.path());
    let (online_file, online_json) = run(dir.path(), &cal, true);
    let (replay_file, _) = run(dir.path(), &cal, false);
    let online = read_all(&online_file).unwrap();
    let replay = read_all(&replay_file).unwrap();
    assert_eq!(online.damaged, None);
    assert_eq!(online.steps.len() as u64, STEPS);
    assert!(
        online.header.commands.iter().any(|(r, _)| r == "eeg"),
        "{:?}",
        online.header.commands
    );
    for (a, b) in online.steps.iter().zip(&replay.steps) {
        assert_eq!(a.record, b.record, "step {} differs", b.record.step);
        assert!(a.times.human_source_ns > 0, "step {}", a.record.step);
        assert_eq!(b.times.human_source_ns, 0);
    }
    assert_eq!(online.summary.unwrap().misses, [0; 3]);

    // Every step after the first has the three online stages.
    let stages = &online_json["latency"]["stages"];
    for stage in ["state->eeg-block", "eeg-block->human", "decode.human"] {
        assert_eq!(stages[stage]["n"], STEPS - 1, "{stage}: {stages}");
        assert!(stages[stage]["p50_us"].as_f64().unwrap() > 0.0, "{stage}");
    }
    assert!(stages["compute.human"].is_null(), "{stages}");
}

/// Paced at 100 Hz the source streams S001 at its own 160 Hz (1 or 2 samples a step after a
/// priming window) and the human decodes a sliding window every step: the run completes with
/// every step decided and the online stages measured.
#[test]
fn a_paced_online_run_streams_at_the_sampling_rate() {
    let dir = tempfile::tempdir().unwrap();
    let cal = calibrate(dir.path());
    let (file, json) = run_with(dir.path(), &cal, true, &["--rate", "100"]);
    let f = read_all(&file).unwrap();
    assert_eq!(f.steps.len() as u64, STEPS);
    let decoded = f
        .steps
        .iter()
        .filter(|s| s.times.human_source_ns > 0)
        .count();
    // A slow step may miss its deadline (how many depends on the machine's load: timing is
    // measured in scripts/bench_online.sh, not asserted here); a step not decoded online is a
    // step whose human answer is missing, never one decided from another source, and steps are
    // decoded (a broken online path decodes none). How many is the machine's load (131 of 150
    // on an idle CI machine, 31 beside five cargo builds), so only "some" is asserted.
    for s in f.steps.iter().filter(|s| s.times.human_source_ns == 0) {
        assert!(
            s.record.inputs.human.is_none(),
            "step {} has a human answer without an EEG block",
            s.record.step
        );
    }
    assert!(decoded > 0, "{decoded} of {STEPS}");
    let stages = &json["latency"]["stages"];
    assert!(stages["decode.human"]["n"].as_u64().unwrap() + 1 >= decoded as u64);
    assert!(stages["jitter"]["n"].as_u64().unwrap() > 0, "{stages}");
}

/// Killing the EEG source, and stopping it, costs the run nothing under restart-and-wait: the
/// killed source is restarted through its pidfd, the stopped one is killed at the human's
/// deadline and restarted (the human, silent through no fault of its own, is waited for), and
/// every step equals the fault-free run's.
#[test]
fn a_killed_or_stopped_eeg_source_is_restarted_and_the_run_unchanged() {
    let dir = tempfile::tempdir().unwrap();
    let cal = calibrate(dir.path());
    let launch = std::fs::read_to_string(launch(dir.path(), true))
        .unwrap()
        .replace("{calibration}", cal.to_str().unwrap());
    let launch_file = dir.path().join("chaos.toml");
    std::fs::write(&launch_file, launch).unwrap();
    let json = dir.path().join("chaos.json");
    let faults = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/faults/default.toml");
    let out = common::copilot()
        .args(["chaos", "--steps", "400", "--seed", "3", "--verify"])
        .args(["--kill", "eeg@100", "--stop", "eeg@250+5"])
        .arg("--launch")
        .arg(&launch_file)
        .arg("--faults")
        .arg(&faults)
        .args(["--run", &common::run_name("eeg-chaos"), "--record"])
        .arg(dir.path().join("chaos.run"))
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("fault-free run, same seed    400 steps, 0 differ"),
        "{stdout}"
    );
    assert!(
        stdout.contains("by deadline (EEG source stopped)"),
        "{stdout}"
    );
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(doc["restarts"]["eeg"], 2, "{doc}");
}

/// The README's `copilot run --human online` with nothing else: the built-in online launch file
/// calibrates EEGMMIDB S001 from the tree on first use (cached after), and the lockstep Co-FB
/// run streams and decodes its EEG with the trained agents, latency table included.
#[test]
fn the_default_online_run_calibrates_and_streams_s001_from_the_tree() {
    let dir = tempfile::tempdir().unwrap();
    let go = |tag: &str| {
        let json = dir.path().join(format!("{tag}.json"));
        let record = dir.path().join(format!("{tag}.run"));
        let out = common::copilot()
            .args(["run", "--human", "online", "--quiet", "--steps", "60"])
            .args(["--run", &common::run_name(tag), "--record"])
            .arg(&record)
            .arg("--json")
            .arg(&json)
            .arg("--cache")
            .arg(dir.path().join("cache"))
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr).to_string();
        assert!(
            out.status.success(),
            "{tag}: {}\n{stderr}",
            String::from_utf8_lossy(&out.stdout)
        );
        let doc: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        (stderr, doc, read_all(&record).unwrap())
    };
    let (first, doc, file) = go("default-online");
    assert!(
        first.contains("EEG subject S001: calibrated from"),
        "{first}"
    );
    assert_eq!(file.steps.len(), 60);
    let eeg = file
        .header
        .commands
        .iter()
        .find(|(r, _)| r == "eeg")
        .expect("an EEG source");
    assert!(
        eeg.1.iter().any(|a| a.contains("eegmmidb-s01")),
        "{:?}",
        eeg.1
    );
    let decode = &doc["latency"]["stages"]["decode.human"];
    assert_eq!(decode["n"], 59, "{doc}");
    assert!(decode["p99_us"].as_f64().unwrap() > 0.0);
    let (second, _, _) = go("default-online-again");
    assert!(second.contains("EEG subject S001: cached"), "{second}");
}
