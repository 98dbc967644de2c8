//! One cache rule for every command (`copilot_runfile::folder::cache_dir`): `--cache DIR`, else
//! `$COPILOT_CACHE`, else `$XDG_CACHE_HOME/copilot`. `reproduce` trains the default TD3 into the
//! cache and `run` then loads it (trains nothing, the file untouched), with the flag or with
//! the variable; `runs` and `report` find the runs recorded there.

use crate::common;

use std::path::Path;
use std::process::{Command, Output};
use std::time::SystemTime;

/// A `copilot` command whose default cache ($XDG_CACHE_HOME) is a folder that must stay empty.
fn copilot(xdg: &Path) -> Command {
    let mut c = common::copilot();
    c.env("XDG_CACHE_HOME", xdg)
        .env_remove(copilot_runfile::folder::CACHE_ENV);
    c
}

fn ok(o: Output, what: &str) -> String {
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(o.status.success(), "{what} failed: {text}");
    text
}

/// The cached TD3 weights of the invisible grid, and when they were written.
fn td3_invisible(cache: &Path) -> (std::path::PathBuf, SystemTime) {
    let f = std::fs::read_dir(cache)
        .unwrap_or_else(|e| panic!("{}: {e}", cache.display()))
        .map(|e| e.unwrap().path())
        .find(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("td3-invisible-") && n.ends_with(".td3w"))
        })
        .unwrap_or_else(|| panic!("no TD3 of the invisible grid in {}", cache.display()));
    let t = std::fs::metadata(&f).unwrap().modified().unwrap();
    (f, t)
}

#[test]
fn reproduce_and_run_share_one_cache_by_flag_or_variable() {
    let dir = tempfile::tempdir().unwrap();
    let (cache, xdg) = (dir.path().join("cache"), dir.path().join("xdg"));
    std::fs::create_dir(&xdg).unwrap();

    let out = dir.path().join("results");
    let text = ok(
        copilot(&xdg)
            .args([
                "reproduce",
                "--subjects",
                "1",
                "--steps",
                "20",
                "--workers",
                "1",
            ])
            .args(["--schemes", "td3", "--quiet", "--out"])
            .arg(&out)
            .arg("--cache")
            .arg(&cache)
            .output()
            .unwrap(),
        "reproduce",
    );
    let (td3, written) = td3_invisible(&cache);
    // The report's notes say what the study trained and what it loaded.
    let report = std::fs::read_to_string(out.join("REPORT.md")).unwrap();
    assert!(
        report.contains("TD3 (invisible) trained now"),
        "reproduce did not train the TD3: {text}\n{report}"
    );

    // `run --cache DIR`: the reproduce's TD3, loaded.
    let first = common::run_name("cache-flag");
    let text = ok(
        copilot(&xdg)
            .args([
                "run", "--steps", "20", "--quiet", "--run", &first, "--cache",
            ])
            .arg(&cache)
            .output()
            .unwrap(),
        "run --cache",
    );
    assert!(
        text.contains(&format!("TD3 (invisible): cached {}", td3.display())),
        "{text}"
    );
    assert!(!text.contains("trained"), "run trained something: {text}");

    // `$COPILOT_CACHE` names the same cache for a command given no flag.
    let second = common::run_name("cache-env");
    let text = ok(
        copilot(&xdg)
            .env(copilot_runfile::folder::CACHE_ENV, &cache)
            .args(["run", "--steps", "20", "--quiet", "--run", &second])
            .output()
            .unwrap(),
        "run with $COPILOT_CACHE",
    );
    assert!(
        text.contains(&format!("TD3 (invisible): cached {}", td3.display())),
        "{text}"
    );
    assert_eq!(
        td3_invisible(&cache),
        (td3, written),
        "the cached TD3 was written again"
    );
    let left: Vec<_> = std::fs::read_dir(&xdg).unwrap().collect();
    assert!(left.is_empty(), "the default cache was used: {left:?}");

    // Both runs were recorded in that cache, and the run commands find them there.
    for run in [&first, &second] {
        assert!(cache.join("runs").join(format!("{run}.run")).is_file());
    }
    let listed = ok(
        copilot(&xdg)
            .args(["runs", "--cache"])
            .arg(&cache)
            .output()
            .unwrap(),
        "runs --cache",
    );
    assert!(
        listed.contains(&first) && listed.contains(&second),
        "{listed}"
    );
    for cmd in ["report", "replay"] {
        ok(
            copilot(&xdg)
                .args([cmd, &first, "--cache"])
                .arg(&cache)
                .output()
                .unwrap(),
            cmd,
        );
    }
}

/// The same flag, with the same help, on every command that reads or writes the cache.
#[test]
fn every_cache_command_has_the_same_cache_flag() {
    let help = |cmd: &str| {
        let o = common::copilot().args([cmd, "--help"]).output().unwrap();
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let line = "The artifact and run cache, shared by every command";
    for cmd in [
        "run",
        "chaos",
        "reproduce",
        "train",
        "runs",
        "report",
        "replay",
    ] {
        let h = help(cmd);
        assert!(h.contains("--cache <DIR>"), "{cmd}: {h}");
        assert!(h.contains(line), "{cmd}: {h}");
        assert!(h.contains("$COPILOT_CACHE"), "{cmd}: {h}");
    }
}
