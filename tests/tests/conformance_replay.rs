//! The EEG agent in replay mode (`copilot-human --mode replay --artifact CALB`) passes the
//! conformance suite, with a small calibration artifact made here by `copilot calibrate`.

use crate::common;

use copilot_conformance::{self as conformance, Options};
use copilot_protocol::frames::Role;
use copilot_protocol::services::RunName;

#[test]
fn human_replay_mode() {
    let dir = tempfile::tempdir().unwrap();
    let out = common::copilot()
        .args([
            "calibrate",
            "--dataset",
            "synthetic",
            "--subjects",
            "1",
            "--permutations",
            "0",
            "--out",
        ])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let cal = dir.path().join("synthetic-kaya-s01.calb");
    assert!(cal.exists(), "no calibration artifact at {}", cal.display());
    let argv = vec![
        common::bin_dir()
            .join("copilot-human")
            .display()
            .to_string(),
        "--mode".into(),
        "replay".into(),
        "--artifact".into(),
        cal.display().to_string(),
    ];
    let run = RunName::new(&common::run_name("conf-replay")).unwrap();
    let mut o = Options::new(Role::Human, argv, run);
    o.steps = 15;
    let r = conformance::run(&o);
    let failed: Vec<_> = r.checks.iter().filter(|c| !c.passed).collect();
    assert!(r.passed(), "{}: {failed:?}", r.command.join(" "));
    assert!(r.checks.len() >= 8, "{:?}", r.checks);

    // The same through the CLI: the command a new implementation proves itself with.
    let out = common::copilot()
        .args(["conformance", "--role", "human", "--run"])
        .arg(common::run_name("conf-replay-cli"))
        .arg("--")
        .arg(common::bin_dir().join("copilot-human"))
        .args(["--mode", "replay", "--artifact"])
        .arg(&cal)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}
