//! `copilot report` and `copilot replay` on damaged and partial run files: the damage first, the
//! steps that could be recovered, a non-zero exit, and an error without a backtrace even with
//! RUST_BACKTRACE set.

mod common;

use std::path::Path;
use std::process::Output;

fn record(dir: &Path, steps: u64) -> std::path::PathBuf {
    let path = dir.join("whole.run");
    let out = common::copilot()
        .args(["run", "--agents", "stand-in", "--scheme", "co-fb"])
        .args([
            "--steps",
            &steps.to_string(),
            "--run",
            &common::run_name("wholefile"),
        ])
        .arg("--record")
        .arg(&path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    path
}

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
    let whole = record(dir.path(), 3000);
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
