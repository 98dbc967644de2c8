//! Chaos: every role killed (and stopped, and terminated) at random steps across a run; the
//! figures the chaos report promises are checked.

use crate::common::faults as fault_util;

use copilot_core::scheme::Scheme;
use copilot_protocol::frames::Role;
use copilot_protocol::seed;
use copilot_runtime::chaos;
use copilot_runtime::supervised::{self, Fault, FaultKind};
use copilot_runtime::supervisor::RestartPolicy;
use rand::Rng;

fn kinds(r: &supervised::RunReport, kind: &str) -> usize {
    r.events.iter().filter(|e| e.kind.name() == kind).count()
}

#[test]
fn each_role_killed_at_a_random_step_loses_and_duplicates_nothing() {
    let steps = 800;
    let mut s = fault_util::spec("chaos-kill", Scheme::CoFb, steps);
    let mut rng = seed::stream(11, "fault-test");
    let mut used = std::collections::BTreeSet::new();
    for role in [Role::Env, Role::Human, Role::Td3, Role::Blocker] {
        let mut step = rng.random_range(100..700u64);
        while !used.insert(step / 40) {
            step = rng.random_range(100..700u64);
        }
        s.schedule.push(Fault {
            role,
            step,
            kind: FaultKind::Kill,
        });
    }
    s.schedule.sort_by_key(|f| f.step);
    let r = supervised::run(s).expect("the orchestrator survives");
    assert!(r.orchestrator_survived);
    assert_eq!(r.steps_done, steps);
    assert_eq!(r.recovery.lost_steps, 0, "{:?}", r.events);
    assert_eq!(r.recovery.duplicated_steps, 0);
    assert_eq!(r.recovery.env_resume_mismatches, 0);
    assert!(chaos::verdict(&r).is_empty(), "{:?}", chaos::verdict(&r));
    assert_eq!(r.faults.len(), 4);
    for f in &r.faults {
        assert!(f.injected, "{f:?}");
        assert!(f.detection_us.is_some(), "{f:?} not detected");
        assert_eq!(f.how_detected, "pidfd");
        assert!(f.back_in_loop_us.is_some(), "{f:?} never back");
    }
    for role in ["env", "human", "td3", "blocker"] {
        assert_eq!(
            r.recovery.restarts.get(role),
            Some(&1),
            "{role}: {:?}\n{:#?}",
            r.recovery.restarts,
            r.events
                .iter()
                .filter(|e| e.role.is_some_and(|x| x.name() == role))
                .collect::<Vec<_>>()
        );
    }
    // The restarted environment resumes from its predecessor's last snapshot: at most the steps
    // decided after that snapshot are re-executed, the one decided while it was down and, when
    // it died between a state and that state's snapshot, the one before.
    assert_eq!(r.recovery.env_snapshot_resumes, 1);
    assert!(r.recovery.env_forwarded_steps <= 2, "{:?}", r.recovery);
    for kind in [
        "fault-injected",
        "died",
        "restart-scheduled",
        "spawned",
        "back-in-loop",
    ] {
        assert!(kinds(&r, kind) >= 4, "{kind}: {}", kinds(&r, kind));
    }
    assert_eq!(kinds(&r, "env-resumed"), 1);
    // restart-and-wait (config/faults/chaos.toml): every step waited for its roles.
    assert_eq!(r.inputs.degraded_steps, 0, "{:?}", r.inputs.degraded_by);
    assert!(fault_util::zombie_children().is_empty());
}

#[test]
fn random_schedule_of_kills_stops_and_terms() {
    let steps = 1200;
    let mut s = fault_util::spec("chaos-random", Scheme::CoFbSp, steps);
    // The fallbacks: a restarted role is not waited for.
    s.faults = s.faults.with_restart(RestartPolicy::Always);
    s.schedule = chaos::random_schedule(10, steps, 5, true);
    let planned = s.schedule.clone();
    let r = supervised::run(s).expect("the orchestrator survives");
    assert_eq!(r.steps_done, steps);
    assert_eq!((r.recovery.lost_steps, r.recovery.duplicated_steps), (0, 0));
    assert!(chaos::verdict(&r).is_empty(), "{:?}", chaos::verdict(&r));
    assert_eq!(r.faults.len(), planned.len());
    let stops = planned
        .iter()
        .filter(|f| matches!(f.kind, FaultKind::Stop { .. }))
        .count();
    if stops > 0 {
        assert!(
            r.inputs.degraded_by.keys().any(|k| k.ends_with(":stopped")),
            "{:?}",
            r.inputs.degraded_by
        );
    }
    // Every degraded step has a cause per missing role.
    let causes: u64 = r.inputs.degraded_by.values().sum();
    assert!(causes >= r.inputs.degraded_steps);
}

#[test]
fn a_stopped_blocker_halts_the_guarded_scheme_then_returns() {
    let mut s = fault_util::spec("chaos-stop", Scheme::CoFb, 300);
    s.faults = s.faults.with_restart(RestartPolicy::Always);
    s.schedule.push(Fault {
        role: Role::Blocker,
        step: 100,
        kind: FaultKind::Stop { steps: 15 },
    });
    let r = supervised::run(s).expect("run");
    let f = &r.faults[0];
    assert_eq!(f.how_detected, "deadline (process stopped)");
    assert!(f.back_in_loop_us.is_some());
    let stopped = r
        .inputs
        .degraded_by
        .get("blocker:stopped")
        .copied()
        .unwrap_or(0);
    assert!((1..=15).contains(&stopped), "{:?}", r.inputs.degraded_by);
    // Blocker missing -> halt (the default): never an unguarded move.
    assert!(r.inputs.halted_steps >= stopped);
    assert_eq!(r.inputs.unguarded_steps, 0);
    assert_eq!(
        r.recovery.restarts.values().sum::<u32>(),
        0,
        "a stop is not a death"
    );
}

#[test]
fn blocker_gone_for_good_runs_unguarded_and_counts_it() {
    let mut s = fault_util::spec("chaos-unguarded", Scheme::CoFb, 300);
    s.faults = s.faults.with_restart(RestartPolicy::Never);
    s.tree.blocker_missing = copilot_core::decision_tree::BlockerMissing::Unguarded;
    s.schedule.push(Fault {
        role: Role::Blocker,
        step: 50,
        kind: FaultKind::Kill,
    });
    let r = supervised::run(s).expect("run");
    assert_eq!(r.steps_done, 300);
    assert_eq!(r.recovery.gave_up.len(), 1, "{:?}", r.recovery.gave_up);
    let dead = r
        .inputs
        .degraded_by
        .get("blocker:dead")
        .copied()
        .unwrap_or(0);
    assert!(dead >= 240, "{:?}", r.inputs.degraded_by);
    assert!(
        r.inputs.unguarded_steps >= dead,
        "{} < {dead}",
        r.inputs.unguarded_steps
    );
    assert_eq!(kinds(&r, "gave-up"), 1);
}

#[test]
fn td3_missing_falls_back_to_eeg_with_the_full_blocker() {
    let mut s = fault_util::spec("chaos-td3", Scheme::CoNb, 200);
    s.faults = s.faults.with_restart(RestartPolicy::Never);
    s.schedule.push(Fault {
        role: Role::Td3,
        step: 20,
        kind: FaultKind::Term,
    });
    let r = supervised::run(s).expect("run");
    assert!(r.faults[0].detection_us.is_some());
    let fb = r
        .events
        .iter()
        .find(|e| e.kind.name() == "fallback" && e.step >= 20 && e.detail.contains("td3:dead"))
        .expect("a fallback event");
    assert!(fb.detail.contains("authority human"), "{}", fb.detail);
    assert!(r
        .events
        .iter()
        .any(|e| e.kind.name() == "gave-up" && e.role == Some(Role::Td3)));
}

#[test]
fn a_stopped_environment_is_detected_and_restarted() {
    let mut s = fault_util::spec("chaos-env-stop", Scheme::CoFb, 300);
    s.schedule.push(Fault {
        role: Role::Env,
        step: 100,
        kind: FaultKind::Stop { steps: 30 },
    });
    let r = supervised::run(s).expect("the run ends");
    assert_eq!(r.steps_done, 300);
    let f = &r.faults[0];
    assert_eq!(f.how_detected, "deadline (process stopped)", "{f:?}");
    assert!(f.back_in_loop_us.is_some(), "{f:?}");
    assert_eq!(r.recovery.restarts.get("env"), Some(&1));
    assert_eq!(r.inputs.degraded_steps, 0);
    assert_eq!((r.recovery.lost_steps, r.recovery.duplicated_steps), (0, 0));
    assert!(chaos::verdict(&r).is_empty(), "{:?}", chaos::verdict(&r));
}

#[test]
fn a_stopped_environment_left_alone_is_continued_by_wall_time() {
    // Without a restart, the stop's SIGCONT (due at step 130, which cannot come while the
    // environment is stopped) is sent by wall time: 30 steps of 1 ms.
    let mut s = fault_util::spec("chaos-env-cont", Scheme::CoFb, 300);
    s.faults = s.faults.with_restart(RestartPolicy::OnFailure);
    s.schedule.push(Fault {
        role: Role::Env,
        step: 100,
        kind: FaultKind::Stop { steps: 30 },
    });
    let r = supervised::run(s).expect("the run ends");
    assert_eq!(r.steps_done, 300);
    let f = &r.faults[0];
    assert_eq!(f.how_detected, "deadline (process stopped)", "{f:?}");
    assert!(f.detection_us.is_some_and(|us| us < 1e6), "{f:?}");
    assert_eq!(r.recovery.restarts.values().sum::<u32>(), 0);
    assert!(r
        .events
        .iter()
        .any(|e| e.kind.name() == "fault-cleared" && e.role == Some(Role::Env)));
    assert_eq!((r.recovery.lost_steps, r.recovery.duplicated_steps), (0, 0));
}
