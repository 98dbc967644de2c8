//! The loop's waiting has a bound (issue 29, items 1-3): the schedules that once hung it end,
//! equal to the fault-free run wherever restart-and-wait can keep that promise. Each run has a
//! generous watchdog of its own, so that a regression fails instead of hanging the suite.

use crate::common::faults as fault_util;

use copilot_core::evaluator::StepRecord;
use copilot_core::scheme::Scheme;
use copilot_protocol::frames::Role;
use copilot_runtime::chaos;
use copilot_runtime::pacing::Paced;
use copilot_runtime::supervised::{
    self, default_commands, Fault, FaultKind, RunSpec, RESTARTS_PER_STEP,
};

fn spec(test: &str, steps: u64) -> RunSpec {
    let mut s = fault_util::spec(test, Scheme::CoFb, steps);
    s.commands =
        default_commands(&fault_util::bin_dir(), "invisible").expect("the built-in launch file");
    s.seed = 77;
    s.timing.max_wall_ms = Some(180_000);
    s
}

fn records(s: RunSpec) -> (Vec<StepRecord>, supervised::RunReport) {
    let out = supervised::run_full(s, None, true).expect("the run ends within its bound");
    (out.records, out.report)
}

fn same(clean: &[StepRecord], got: &[StepRecord]) -> Result<(), String> {
    if clean.len() != got.len() {
        return Err(format!("{} steps vs {}", clean.len(), got.len()));
    }
    match clean.iter().zip(got).find(|(a, b)| a != b) {
        Some((a, b)) => Err(format!("step {}:\n  clean {a:?}\n  fault {b:?}", a.step)),
        None => Ok(()),
    }
}

fn stop(role: Role, step: u64, steps: u64) -> Fault {
    Fault {
        role,
        step,
        kind: FaultKind::Stop { steps },
    }
}

/// `--stop td3@300+5 --stop env@301+5` hung 4 runs in 8: the restarted agent got its input
/// only from the stopped environment's history, and the environment was looked at only while
/// the loop awaited its state.
#[test]
fn an_agent_and_the_environment_stopped_a_step_apart_never_livelock() {
    let (clean, _) = records(spec("bnd-clean", 400));
    for agent in [Role::Td3, Role::Blocker, Role::Human] {
        for i in 0..2 {
            let mut s = spec(&format!("bnd-{agent}-{i}"), 400);
            s.schedule = vec![stop(agent, 300, 5), stop(Role::Env, 301, 5)];
            let (got, r) = records(s);
            same(&clean, &got).unwrap_or_else(|d| panic!("{agent} try {i}: {d}"));
            assert!(chaos::verdict(&r).is_empty(), "{:?}", chaos::verdict(&r));
        }
    }
}

/// The state after the last action is awaited like any other: a stop, a kill or a SIGTERM at
/// the last step is handled, and no record is lost.
#[test]
fn faults_at_the_last_step_are_handled_and_lose_nothing() {
    let n = 200;
    let (clean, _) = records(spec("bnd-last-clean", n));
    let f = |role, step, kind| Fault { role, step, kind };
    let schedules = [
        ("stop", vec![stop(Role::Env, n - 1, 1)]),
        ("stop-long", vec![stop(Role::Env, n - 1, 50)]),
        (
            "kills",
            vec![
                f(Role::Env, 100, FaultKind::Kill),
                f(Role::Env, 150, FaultKind::Kill),
                f(Role::Env, n - 1, FaultKind::Kill),
            ],
        ),
        ("term", vec![f(Role::Human, n - 1, FaultKind::Term)]),
        ("kill-td3", vec![f(Role::Td3, n - 1, FaultKind::Kill)]),
    ];
    for (name, schedule) in schedules {
        let mut s = spec(&format!("bnd-last-{name}"), n);
        s.schedule = schedule;
        let (got, r) = records(s);
        same(&clean, &got).unwrap_or_else(|d| panic!("{name}: {d}"));
        assert_eq!(r.steps_done, n, "{name}");
        assert_eq!(r.recovery.lost_steps, 0, "{name}");
        assert!(
            chaos::verdict(&r).is_empty(),
            "{name}: {:?}",
            chaos::verdict(&r)
        );
    }
}

/// Paced, the environment stopped while the loop awaits the state after the last action (its
/// SIGCONT would come at a step that never comes): restarted, the run ends.
#[test]
fn a_paced_run_whose_environment_stops_after_the_last_action_ends() {
    let n = 40;
    let mut s = spec("bnd-paced-last", n);
    s.timing.paced = Some(Paced::at_rate(50.0));
    s.schedule = vec![stop(Role::Env, n - 1, 20)];
    let r = supervised::run(s).expect("the run ends");
    assert_eq!(r.steps_done, n);
    assert_eq!(r.recovery.lost_steps, 0);
}

/// An agent whose every process answers the state with the previous step's number: each is
/// killed as hung once it has sent that frame (not after the start-up time), and after
/// `RESTARTS_PER_STEP` restarts at the step its fallback decides; the run goes on.
#[test]
fn an_agent_answering_with_the_wrong_step_holds_one_step_for_a_bounded_time() {
    let mut s = spec("bnd-stale", 150);
    s.commands.insert(
        Role::Td3,
        fault_util::td3_with(&["--stale-answer-at", "60"]),
    );
    let r = supervised::run(s).expect("the run ends");
    assert_eq!(r.steps_done, 150);
    assert_eq!(r.inputs.degraded_steps, 1, "{:?}", r.inputs.degraded_by);
    assert_eq!(r.recovery.restarts.get("td3"), Some(&RESTARTS_PER_STEP));
    let gave_up = r
        .events
        .iter()
        .filter(|e| e.kind.name() == "gave-up" && e.step == 60)
        .count();
    assert_eq!(gave_up, 1, "{:#?}", r.events);
    // Four silences of the 2 s hang time, not the 30 s start-up time of a fresh process.
    assert!(r.elapsed_s < 60.0, "{} s", r.elapsed_s);
}

/// `copilot run` has a wall-clock bound too, and says how to raise it.
#[test]
fn copilot_run_ends_at_its_time_bound_with_a_clear_error() {
    let cache = tempfile::tempdir().expect("tempdir");
    let out = crate::common::copilot()
        .args(["run", "--agents", "stand-in", "--steps", "100000000"])
        .args(["--time-bound-s", "2", "--run"])
        .arg(crate::common::run_name("bnd-run"))
        .arg("--cache")
        .arg(cache.path())
        .output()
        .expect("copilot runs");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("did not end within its bound of 2000 ms") && err.contains("--time-bound-s"),
        "{err}"
    );
    let out = crate::common::copilot()
        .args(["run", "--agents", "stand-in", "--time-bound-s", "0"])
        .arg("--cache")
        .arg(cache.path())
        .output()
        .expect("copilot runs");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--time-bound-s 0"), "{err}");
}
