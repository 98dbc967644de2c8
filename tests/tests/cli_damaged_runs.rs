//! `copilot report` and `copilot replay` on damaged and partial run files: the damage first, the
//! steps that could be recovered, a non-zero exit, and an error without a backtrace even with
//! RUST_BACKTRACE set.

use crate::common;

use std::path::Path;
use std::process::Output;

fn cli(args: &[&str], file: &Path) -> Output {
    common::copilot()
        .args(args)
        .arg(file)
        .env("RUST_BACKTRACE", "1")
        .output()
        .unwrap()
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

#[test]
fn a_truncated_run_file_is_reported_damaged_first_and_fails() {
    let dir = tempfile::tempdir().unwrap();
    // 3000 steps: three full chunks of 1024 entries and a rest.
    let whole = common::record_stand_in_run(dir.path(), 3000, "wholefile");
    for cmd in [&["report"][..], &["replay"][..]] {
        let out = cli(cmd, &whole);
        assert!(out.status.success(), "{cmd:?}: {}", text(&out.stderr));
        assert!(
            !text(&out.stdout).contains("damaged after"),
            "{}",
            text(&out.stdout)
        );
    }
    let bytes = std::fs::read(&whole).unwrap();
    let cut = dir.path().join("cut.run");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    for cmd in [&["report"][..], &["replay"][..]] {
        let out = cli(cmd, &cut);
        let (stdout, stderr) = (text(&out.stdout), text(&out.stderr));
        assert!(!out.status.success(), "{cmd:?} exits 0 on a damaged file");
        let first = stdout.lines().next().unwrap_or_default();
        assert!(
            first.contains("damaged after") && first.contains("complete steps recovered"),
            "{cmd:?}: the damage is not the first line: {stdout}"
        );
        // Some complete chunks were recovered, not zero.
        assert!(!first.contains("after 0 steps"), "{first}");
        assert!(stderr.starts_with("error: "), "{stderr}");
        assert!(
            !stderr.contains("backtrace") && !stderr.contains("Stack"),
            "{stderr}"
        );
    }
    // A file that ends inside the header of the first chunk: nothing recovered, still an error.
    let stub = dir.path().join("stub.run");
    std::fs::write(&stub, &bytes[..18]).unwrap();
    let out = cli(&["report"], &stub);
    assert!(!out.status.success());
    assert!(
        text(&out.stdout).starts_with(&format!(
            "run file {} damaged after 0 steps",
            stub.display()
        )) || text(&out.stderr).contains("error: "),
        "{} {}",
        text(&out.stdout),
        text(&out.stderr)
    );
}

#[test]
fn a_missing_file_is_an_error_without_a_backtrace() {
    let dir = tempfile::tempdir().unwrap();
    let out = cli(&["report"], &dir.path().join("nothing.run"));
    assert!(!out.status.success());
    let stderr = text(&out.stderr);
    assert!(
        stderr.starts_with("error: ") && stderr.contains("nothing.run"),
        "{stderr}"
    );
    assert!(!stderr.contains("backtrace"), "{stderr}");
}

#[test]
fn runs_lists_the_recorded_runs_and_report_finds_them_by_name() {
    let cache = tempfile::tempdir().unwrap();
    let name = common::run_name("listed");
    let out = common::copilot()
        .args([
            "run", "--agents", "stand-in", "--steps", "200", "--run", &name,
        ])
        .env("XDG_CACHE_HOME", cache.path())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let runs = cache.path().join("copilot").join("runs");
    assert!(runs.join(format!("{name}.run")).is_file());
    // A run that did not finish leaves a .partial.
    let whole = std::fs::read(runs.join(format!("{name}.run"))).unwrap();
    let partial = runs.join("left-behind.run.partial");
    std::fs::write(&partial, &whole[..whole.len() / 2]).unwrap();
    let json = cache.path().join("runs.json");
    let out = common::copilot()
        .args(["runs", "--json"])
        .arg(&json)
        .env("XDG_CACHE_HOME", cache.path())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let listed = v["runs"].as_array().unwrap();
    let find = |n: &str| listed.iter().find(|r| r["name"] == n).cloned();
    let whole_row = find(&name).expect("the recorded run is listed");
    assert_eq!(whole_row["steps"], 200);
    assert_eq!(whole_row["status"], "complete");
    assert_eq!(whole_row["scheme"], "co-fb");
    let left = find("left-behind").expect("the partial run is listed");
    assert_ne!(left["status"], "complete");
    // report and replay accept the name.
    for cmd in ["report", "replay"] {
        let out = common::copilot()
            .args([cmd, &name])
            .env("XDG_CACHE_HOME", cache.path())
            .output()
            .unwrap();
        assert!(out.status.success(), "{cmd} {name}: {}", text(&out.stderr));
    }
    let out = common::copilot()
        .args(["report", "no-such-run"])
        .env("XDG_CACHE_HOME", cache.path())
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(
        text(&out.stderr).contains("copilot runs"),
        "{}",
        text(&out.stderr)
    );
    // --clean-partial removes only the .partial.
    let out = common::copilot()
        .args(["runs", "--clean-partial"])
        .env("XDG_CACHE_HOME", cache.path())
        .output()
        .unwrap();
    assert!(out.status.success());
    assert!(!partial.exists());
    assert!(runs.join(format!("{name}.run")).is_file());
}
