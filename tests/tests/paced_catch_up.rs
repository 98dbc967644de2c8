//! Paced catch-up after a stall (issue 29, item 6): a 200 Hz run whose orchestrator is
//! SIGSTOPped for 0.5 s mid-run. Under `--late anchor` and `--late skip` no two releases after
//! it are closer than the rule allows (half a period) and the correction is a run event; under
//! `--late burst` the schedule stays on step 0's grid and asks for every missed period at once
//! (the behaviour before the policy). Everything is judged from the recorded times against
//! the rule, not against how fast the machine is: the stall makes the schedule at least ~99
//! periods late whatever the load.

use crate::common;

use copilot_runfile::recorder::EventKind;
use copilot_runfile::recorder::{read_all, RunFile};
use std::io::BufRead;
use std::path::Path;
use std::time::{Duration, Instant};

const RATE_HZ: u64 = 200;
const PERIOD_NS: u64 = 1_000_000_000 / RATE_HZ;
/// The catch-up rule's tolerance and smallest gap (`copilot_runtime::pacing`).
const LATE_AFTER_NS: u64 = PERIOD_NS / 2;
const MIN_GAP_NS: u64 = PERIOD_NS - LATE_AFTER_NS;
const STEPS: u64 = 400;
const STALL: Duration = Duration::from_millis(500);
/// A release the stall delayed is at least this late: the orchestrator sent nothing for 0.5 s.
const STALL_LATE_NS: u64 = 100_000_000;

struct Stalled {
    file: RunFile,
    json: serde_json::Value,
}

/// A paced stand-in run under `--late late`, its orchestrator SIGSTOPped for [`STALL`] once
/// every role answered step 0 (and 0.3 s of steps ran: well inside the 2 s run, which a paced
/// run cannot finish early), then continued.
fn stalled_run(dir: &Path, late: &str) -> Stalled {
    let run = common::run_name(&format!("catchup-{late}"));
    let record = dir.join(format!("{run}.run"));
    let json = dir.join(format!("{run}.json"));
    let mut child = common::copilot()
        .args(["run", "--agents", "stand-in", "--quiet", "--run", &run])
        .args([
            "--steps",
            &STEPS.to_string(),
            "--rate",
            &RATE_HZ.to_string(),
        ])
        .args(["--late", late])
        .arg("--record")
        .arg(&record)
        .arg("--json")
        .arg(&json)
        // The run's events on stderr: "ready" says step 0 is decided.
        .env("RUST_LOG", "warn,copilot_runtime=info")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id() as i32;
    let drain = wait_ready(&mut child, &run);
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(unsafe { libc::kill(pid, libc::SIGSTOP) }, 0);
    std::thread::sleep(STALL);
    assert_eq!(unsafe { libc::kill(pid, libc::SIGCONT) }, 0);
    let status = child.wait().unwrap();
    let log = drain.join().unwrap().join("\n");
    assert!(
        status.success(),
        "run {run} under --late {late}: {status}\n{log}"
    );
    let file = read_all(&record).unwrap();
    assert_eq!(file.damaged, None);
    assert_eq!(file.steps.len() as u64, STEPS);
    let json = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    Stalled { file, json }
}

impl Stalled {
    /// Each row's state publication time: the release of the previous step's action.
    fn released(&self) -> Vec<u64> {
        self.file.steps.iter().map(|r| r.times.state_sent).collect()
    }

    fn scheduled(&self) -> Vec<u64> {
        self.file.steps.iter().map(|r| r.times.scheduled).collect()
    }

    /// The row whose state came after the stall: the widest gap between two releases.
    fn stall_row(&self) -> usize {
        let e = self.released();
        let (row, gap) = (1..e.len())
            .map(|r| (r, e[r] - e[r - 1]))
            .max_by_key(|&(_, g)| g)
            .unwrap();
        assert!(
            gap > STALL_LATE_NS,
            "no stall in the recorded releases: widest gap {gap} ns"
        );
        row
    }

    /// Rows from the first after step 0 whose schedule asked for a release less than the
    /// rule's gap after the previous release (the schedule itself bursting).
    fn burst_rows(&self) -> usize {
        let (e, g) = (self.released(), self.scheduled());
        (2..e.len())
            .filter(|&r| g[r] < e[r - 1] + MIN_GAP_NS)
            .count()
    }

    fn lateness(&self, key: &str) -> u64 {
        self.json["lateness"][key]
            .as_u64()
            .unwrap_or_else(|| panic!("lateness.{key} in {}", self.json["lateness"]))
    }

    /// The checks every policy shares: no state before its time (the rule's premise), the
    /// report's policy and counts against the file.
    fn common_checks(&self, policy: &str) {
        let (e, g) = (self.released(), self.scheduled());
        assert_eq!(g[0], 0, "step 0 anchors the schedule");
        for r in 1..e.len() {
            assert!(
                e[r] >= g[r],
                "row {r}: state published {} ns before its time",
                g[r] - e[r]
            );
        }
        assert_eq!(self.json["lateness"]["policy"], policy);
        assert_eq!(self.lateness("period_ns"), PERIOD_NS);
        assert_eq!(self.lateness("late_after_ns"), LATE_AFTER_NS);
        assert!(self.lateness("late_steps") >= 1);
        assert!(
            self.lateness("worst_late_ns") > STALL_LATE_NS,
            "{}",
            self.json["lateness"]
        );
    }
}

/// What anchor and skip share: after the stall (indeed over the whole run) two releases are
/// never closer than half a period, and the schedule never asks for one.
fn assert_paced_after_the_stall(s: &Stalled) {
    let e = s.released();
    let stall = s.stall_row();
    for r in 1..e.len() {
        assert!(
            e[r] - e[r - 1] >= MIN_GAP_NS,
            "rows {} and {r} released {} ns apart (stall at row {stall})",
            r - 1,
            e[r] - e[r - 1]
        );
    }
    assert_eq!(s.burst_rows(), 0);
}

#[test]
fn after_a_stall_anchor_restarts_the_schedule_from_the_late_release() {
    let dir = tempfile::tempdir().unwrap();
    let s = stalled_run(dir.path(), "anchor");
    s.common_checks("anchor");
    assert_paced_after_the_stall(&s);
    let stall = s.stall_row();
    // The stall's re-anchoring, in the events: a release at least 0.1 s late.
    let anchors: Vec<_> = s
        .file
        .events
        .iter()
        .filter_map(|ev| match ev.kind {
            EventKind::Reanchored { late_ns } => Some((ev.step, late_ns)),
            _ => None,
        })
        .collect();
    let &(step, _) = anchors
        .iter()
        .find(|(_, late)| *late > STALL_LATE_NS)
        .unwrap_or_else(|| panic!("no re-anchoring after the stall: {anchors:?}"));
    assert!(
        step as usize >= stall,
        "re-anchored at step {step}, stall at row {stall}"
    );
    // The row after it is scheduled one period after the late release, exactly.
    let (e, g) = (s.released(), s.scheduled());
    let r = step as usize + 1;
    assert_eq!(g[r], e[r - 1] + PERIOD_NS);
    assert_eq!(s.lateness("reanchors"), anchors.len() as u64);
    assert_eq!(s.lateness("periods_skipped"), 0);
    assert!(s
        .file
        .events
        .iter()
        .all(|ev| !matches!(ev.kind, EventKind::Skipped { .. })));
}

#[test]
fn after_a_stall_skip_keeps_the_grid_and_drops_the_missed_slots() {
    let dir = tempfile::tempdir().unwrap();
    let s = stalled_run(dir.path(), "skip");
    s.common_checks("skip");
    assert_paced_after_the_stall(&s);
    // Every release time is a slot of step 0's grid, each taken once.
    let g = s.scheduled();
    for r in 2..g.len() {
        assert_eq!((g[r] - g[1]) % PERIOD_NS, 0, "row {r} off the grid");
        assert!(g[r] > g[r - 1], "row {r}: a slot taken twice");
    }
    let skipped: Vec<u64> = s
        .file
        .events
        .iter()
        .filter_map(|ev| match ev.kind {
            EventKind::Skipped { periods, .. } => Some(periods),
            _ => None,
        })
        .collect();
    // The stall dropped about 100 slots (0.5 s at 200 Hz), at least 50 whatever the load.
    assert!(skipped.iter().any(|&p| p >= 50), "{skipped:?}");
    assert_eq!(s.lateness("periods_skipped"), skipped.iter().sum::<u64>());
    // Slots run + slots dropped = the grid's span (a skip decided at the last step moves no
    // recorded row).
    let in_rows: u64 = s
        .file
        .events
        .iter()
        .filter_map(|ev| match ev.kind {
            EventKind::Skipped { periods, .. } if ev.step + 1 < STEPS => Some(periods),
            _ => None,
        })
        .sum();
    let span = (g[g.len() - 1] - g[1]) / PERIOD_NS;
    assert_eq!(span, (g.len() as u64 - 2) + in_rows);
    assert_eq!(s.lateness("reanchors"), 0);
}

#[test]
fn after_a_stall_burst_replays_every_missed_period() {
    let dir = tempfile::tempdir().unwrap();
    let s = stalled_run(dir.path(), "burst");
    s.common_checks("burst");
    // The schedule never moves: step 0's grid, every slot taken.
    let g = s.scheduled();
    for r in 1..g.len() {
        assert_eq!(g[r], g[1] + (r as u64 - 1) * PERIOD_NS, "row {r}");
    }
    assert!(s.file.events.iter().all(|ev| !matches!(
        ev.kind,
        EventKind::Reanchored { .. } | EventKind::Skipped { .. }
    )));
    assert_eq!(s.lateness("reanchors"), 0);
    assert_eq!(s.lateness("periods_skipped"), 0);
    // At least 0.1 s late after the stall, the lateness falls by at most a period a step: at
    // least ~20 steps are released late, and the schedule asks for each of them less than half
    // a period after the one before (at once, as fast as the loop goes).
    assert!(s.lateness("late_steps") >= 20, "{}", s.json["lateness"]);
    assert!(s.burst_rows() >= 20, "{} rows", s.burst_rows());
    // Exactly the late releases (the last step's decision has no row after it).
    let late = s.lateness("late_steps");
    assert!(
        [late, late - 1].contains(&(s.burst_rows() as u64)),
        "{} burst rows, {late} late steps",
        s.burst_rows()
    );
}

/// The rule's premise after an environment restart: the environment, SIGKILLed while it holds
/// the state of step 1 until its release time (half a period into a 2 s period), is restarted
/// and fast-forwarded well within the other half, and the state it owes is still published no
/// earlier than that time, so no state in the file precedes its schedule and the catch-up
/// rule's gap holds.
#[test]
fn a_restarted_environment_still_holds_the_state_until_its_release_time() {
    use copilot_protocol::frames::Role;
    let dir = tempfile::tempdir().unwrap();
    let run = common::run_name("catchup-envkill");
    let record = dir.path().join(format!("{run}.run"));
    let steps = 4u64;
    let period = 2_000_000_000u64;
    let mut child = common::copilot()
        .args(["run", "--agents", "stand-in", "--quiet", "--run", &run])
        .args(["--steps", &steps.to_string(), "--rate", "0.5"])
        .arg("--record")
        .arg(&record)
        .env("RUST_LOG", "warn,copilot_runtime=info")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let drain = wait_ready(&mut child, &run);
    let name = copilot_protocol::services::RunName::new(&run).unwrap();
    let pid = copilot_runtime::liveness::find_role_pid(&name, Role::Env)
        .unwrap()
        .expect("the env process of a ready run");
    // Half a period into step 0's hold (its release is a period after step 0's decision).
    std::thread::sleep(Duration::from_millis(1000));
    assert!(copilot_runtime::liveness::send_signal(pid, libc::SIGKILL));
    let status = child.wait().unwrap();
    let log = drain.join().unwrap().join("\n");
    assert!(status.success(), "{status}\n{log}");
    let f = read_all(&record).unwrap();
    assert_eq!(f.damaged, None);
    let s = f.summary.unwrap();
    assert_eq!(s.restarts[0], 1, "one environment restart: {:?}", f.events);
    assert_eq!((s.lost_steps, s.duplicated_steps), (0, 0));
    for r in 1..f.steps.len() {
        let t = &f.steps[r].times;
        assert!(
            t.state_sent >= t.scheduled,
            "row {r}: state published {} ns before its time",
            t.scheduled - t.state_sent
        );
        let gap = t.state_sent - f.steps[r - 1].times.state_sent;
        assert!(gap >= period / 2, "rows {} and {r}: {gap} ns apart", r - 1);
    }
}

/// Drain the run's stderr on a thread to the end (a full pipe would stall the orchestrator;
/// joined, the thread gives every line) and wait until it logs that every role answered step 0;
/// a run not ready within 120 s is killed and the test fails with its log.
fn wait_ready(child: &mut std::process::Child, run: &str) -> std::thread::JoinHandle<Vec<String>> {
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    let drain = std::thread::spawn(move || {
        let mut all = Vec::new();
        for line in std::io::BufReader::new(stderr)
            .lines()
            .map_while(Result::ok)
        {
            let _ = tx.send(line.contains("every role answered step 0"));
            all.push(line);
        }
        all
    });
    let until = Instant::now() + Duration::from_secs(120);
    loop {
        match rx.recv_timeout(until.saturating_duration_since(Instant::now())) {
            Ok(true) => return drain,
            Ok(false) => continue,
            Err(_) => {
                let _ = child.kill();
                let _ = child.wait();
                panic!(
                    "run {run} never became ready:\n{}",
                    drain.join().unwrap().join("\n")
                );
            }
        }
    }
}
