//! `copilot session PROTOCOL.toml`: a session of three short blocks (stand-in agents, lockstep)
//! runs; a second session is SIGKILLed after its first block's run file is complete, resumes
//! when started again and ends with every block recorded exactly once; `copilot reproduce
//! --session` and `copilot export` take the session folder.

use crate::common;
use copilot_runfile::recorder::{Entry, RunReader};
use copilot_runtime::run_state::RunState;
use copilot_runtime::study_session::{latin, SessionIndex};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// A protocol of three blocks listed b1, b2, b3 with `steps` steps each, participant 2.
fn protocol(dir: &Path, name: &str, steps: [u64; 3]) -> PathBuf {
    let mut t = format!(
        "[session]\nname = \"{name}\"\nparticipant = 2\npause = 0\n\n[run]\nagents = \"stand-in\"\n"
    );
    for (i, (scheme, env)) in [
        ("co-fb", "invisible"),
        ("co-nb", "visible"),
        ("td3", "visible"),
    ]
    .iter()
    .enumerate()
    {
        t.push_str(&format!(
            "\n[[block]]\nscheme = \"{scheme}\"\nenv = \"{env}\"\nsteps = {}\nseed = {}\n",
            steps[i],
            i + 1
        ));
    }
    let p = dir.join(format!("{name}.toml"));
    std::fs::write(&p, t).unwrap();
    p
}

/// A unique session name per test process.
fn name(tag: &str) -> String {
    format!("t{}-{tag}", std::process::id())
}

fn session(proto: &Path, runs: &Path, cache: &Path) -> std::process::Command {
    let mut c = common::copilot();
    c.arg("session")
        .arg(proto)
        .arg("--dir")
        .arg(runs)
        .env("XDG_CACHE_HOME", cache);
    c
}

/// Steps and state of a finished run file.
fn steps_of(file: &Path) -> (u64, RunState) {
    let (h, mut r) = RunReader::open(file).unwrap();
    let (mut steps, mut summary) = (0, None);
    for e in r.by_ref() {
        match e {
            Entry::Step(_) => steps += 1,
            Entry::Summary(s) => summary = Some(s),
            _ => {}
        }
    }
    (
        steps,
        RunState::of(&h, r.damaged.as_deref(), summary.as_ref()),
    )
}

/// Every block in the index once, complete, with its file complete with its steps, and no
/// other run file (no duplicate, no leftover `.partial`) in the folder.
fn assert_every_block_once(dir: &Path, steps: [u64; 3]) -> SessionIndex {
    let index = SessionIndex::load(dir).unwrap();
    let order: Vec<usize> = index.block.iter().map(|b| b.listed - 1).collect();
    assert_eq!(order, latin::order_of(3, 2), "{index:?}");
    let mut names: Vec<&str> = index.block.iter().map(|b| b.name.as_str()).collect();
    names.sort();
    assert_eq!(names, ["b1", "b2", "b3"]);
    for b in &index.block {
        assert_eq!(b.state, "complete", "{b:?}");
        let want = steps[b.listed - 1];
        assert_eq!((b.steps, b.steps_run), (want, want), "{b:?}");
        let (n, state) = steps_of(&dir.join(&b.file));
        assert_eq!((n, state), (want, RunState::Complete), "{}", b.file);
    }
    let mut files: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|f| f != "session.toml")
        .collect();
    files.sort();
    assert_eq!(files, ["b1.run", "b2.run", "b3.run"], "{files:?}");
    index
}

#[test]
fn a_session_runs_every_block_in_its_order_and_reproduce_and_export_take_its_folder() {
    let tmp = tempfile::tempdir().unwrap();
    let runs = tmp.path().join("runs");
    std::fs::create_dir(&runs).unwrap();
    let steps = [60, 40, 50];
    let n = name("whole");
    let proto = protocol(tmp.path(), &n, steps);
    let out = session(&proto, &runs, tmp.path()).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("balanced Latin square of 3 blocks"), "{text}");
    let dir = runs.join(&n);
    let index = assert_every_block_once(&dir, steps);
    assert!(index.block.iter().all(|b| b.attempts == 1), "{index:?}");
    // Run again: nothing to do, nothing recorded twice.
    let again = session(&proto, &runs, tmp.path()).output().unwrap();
    let text = String::from_utf8_lossy(&again.stdout);
    assert!(again.status.success(), "{text}");
    assert_eq!(text.matches("done (").count(), 3, "{text}");
    assert_every_block_once(&dir, steps);
    // reproduce re-decides every block's run.
    let json = tmp.path().join("check.json");
    let out = common::copilot()
        .args(["reproduce", "--session"])
        .arg(&dir)
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(v["ok"], true, "{v}");
    assert_eq!(v["blocks"].as_array().map(Vec::len), Some(3));
    // A block's file damaged: reproduce says which and fails.
    let b2 = dir.join("b2.run");
    let bytes = std::fs::read(&b2).unwrap();
    let kept = tmp.path().join("b2.keep");
    std::fs::write(&kept, &bytes).unwrap();
    std::fs::write(&b2, &bytes[..bytes.len() / 2]).unwrap();
    let out = common::copilot()
        .args(["reproduce", "--session"])
        .arg(&dir)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("block b2"), "{err}");
    std::fs::rename(&kept, &b2).unwrap();
    // export writes every block's tables into one folder.
    let exported = tmp.path().join("exported");
    let out = common::copilot()
        .arg("export")
        .arg(&dir)
        .args(["--format", "csv", "--out"])
        .arg(&exported)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for b in ["b1", "b2", "b3"] {
        let csv = std::fs::read_to_string(exported.join(format!("{b}.csv"))).unwrap();
        let rows = csv.lines().count() as u64 - 1;
        assert_eq!(rows, steps[b[1..].parse::<usize>().unwrap() - 1], "{b}");
    }
}

#[test]
fn a_killed_session_resumes_at_its_next_block_and_records_every_block_once() {
    let tmp = tempfile::tempdir().unwrap();
    let runs = tmp.path().join("runs");
    std::fs::create_dir(&runs).unwrap();
    // Long enough blocks that the kill falls inside the second one.
    let steps = [3000, 3000, 3000];
    let n = name("killed");
    let proto = protocol(tmp.path(), &n, steps);
    let dir = runs.join(&n);
    let first = format!("b{}", latin::order_of(3, 2)[0] + 1);
    let second = format!("b{}", latin::order_of(3, 2)[1] + 1);
    let mut child = session(&proto, &runs, tmp.path())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Wait (bounded, sleeping) until the first block's file is complete and the second one is
    // being recorded.
    let partial = dir.join(format!("{second}.run.partial"));
    let t0 = Instant::now();
    let mut killed_in_second = false;
    while t0.elapsed() < Duration::from_secs(120) {
        if child.try_wait().unwrap().is_some() {
            break;
        }
        if dir.join(format!("{first}.run")).exists() && partial.exists() {
            killed_in_second = true;
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(
        killed_in_second,
        "the session ended or did not reach its second block within the bound"
    );
    let index = SessionIndex::load(&dir).unwrap();
    assert_eq!(index.block[0].state, "complete", "{index:?}");
    assert_eq!(index.block[1].state, "running", "{index:?}");
    assert!(partial.exists(), "the killed block leaves its .partial");
    // Started again: the first block kept, the second redone under its name, the third run.
    let out = session(&proto, &runs, tmp.path()).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains(&format!("({first}): done (3000 steps), kept")),
        "{text}"
    );
    assert!(!text.contains(&format!("({second}): done")), "{text}");
    let index = assert_every_block_once(&dir, steps);
    let attempts: Vec<u32> = index.block.iter().map(|b| b.attempts).collect();
    assert_eq!(attempts, [1, 2, 1], "{index:?}");
}

#[test]
fn a_session_stopped_by_ctrl_c_keeps_the_cut_block_aside_and_redoes_it() {
    let tmp = tempfile::tempdir().unwrap();
    let runs = tmp.path().join("runs");
    std::fs::create_dir(&runs).unwrap();
    let steps = [4000, 4000, 4000];
    let n = name("sigint");
    let proto = protocol(tmp.path(), &n, steps);
    let dir = runs.join(&n);
    let first = format!("b{}", latin::order_of(3, 2)[0] + 1);
    let child = session(&proto, &runs, tmp.path())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // SIGINT once the first block is being recorded.
    let partial = dir.join(format!("{first}.run.partial"));
    let t0 = Instant::now();
    while !partial.exists() && t0.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(10));
    }
    std::thread::sleep(Duration::from_millis(300));
    // SAFETY: kill(2) on the pid of this test's own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("session interrupted in block") && err.contains("again to resume"),
        "{err}"
    );
    let index = SessionIndex::load(&dir).unwrap();
    assert_eq!(index.block[0].state, "interrupted", "{index:?}");
    assert!(index.block[0].steps_run < 4000, "{index:?}");
    let out = session(&proto, &runs, tmp.path()).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // The cut recording is kept beside the block, which was run again in full.
    let aside = dir.join(format!("{first}.attempt-1.run"));
    assert_eq!(steps_of(&aside).1.name(), "interrupted");
    std::fs::remove_file(&aside).unwrap();
    let index = assert_every_block_once(&dir, steps);
    assert_eq!(index.block[0].set_aside, [format!("{first}.attempt-1.run")]);
}
