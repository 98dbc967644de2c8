//! Recovery that changes nothing: in lockstep under `restart-and-wait`, kills, SIGTERMs and
//! stops of every role (the environment included) leave every step record equal to the
//! fault-free run of the same seed.

use crate::common::faults as fault_util;

use copilot_core::evaluator::StepRecord;
use copilot_core::scheme::Scheme;
use copilot_protocol::frames::Role;
use copilot_runtime::supervised::{self, default_commands, Fault, FaultKind, RunSpec};
use copilot_runtime::supervisor::RestartPolicy;

const STEPS: u64 = 900;

fn spec(test: &str) -> RunSpec {
    let mut s = fault_util::spec(test, Scheme::CoFbSp, STEPS);
    // The invisible grid: the human's hidden target and its random appearances matter.
    s.commands =
        default_commands(&fault_util::bin_dir(), "invisible").expect("the built-in launch file");
    s.seed = 5;
    assert!(
        s.faults.roles.values().all(|c| c.restart.waits()),
        "config/faults/chaos.toml restarts and waits"
    );
    s
}

fn records(s: RunSpec) -> (Vec<StepRecord>, supervised::RunReport) {
    let out = supervised::run_full(s, None, true).expect("the orchestrator survives");
    (out.records, out.report)
}

fn first_difference(a: &[StepRecord], b: &[StepRecord]) -> Option<String> {
    if a.len() != b.len() {
        return Some(format!("{} steps vs {}", a.len(), b.len()));
    }
    a.iter()
        .zip(b)
        .find(|(x, y)| x != y)
        .map(|(x, y)| format!("step {}:\n  clean {x:?}\n  fault {y:?}", x.step))
}

#[test]
fn kills_terms_and_stops_of_every_role_leave_the_run_unchanged() {
    let (clean, clean_report) = records(spec("det-clean"));
    assert_eq!(clean.len() as u64, STEPS);
    assert_eq!(clean_report.inputs.degraded_steps, 0);

    let mut s = spec("det-faults");
    let f = |role, step, kind| Fault { role, step, kind };
    s.schedule = vec![
        f(Role::Human, 60, FaultKind::Kill),
        f(Role::Env, 110, FaultKind::Kill),
        f(Role::Td3, 170, FaultKind::Stop { steps: 5 }),
        f(Role::Blocker, 230, FaultKind::Term),
        f(Role::Env, 300, FaultKind::Stop { steps: 10 }),
        f(Role::Td3, 360, FaultKind::Kill),
        f(Role::Human, 420, FaultKind::Stop { steps: 3 }),
        f(Role::Env, 480, FaultKind::Term),
        f(Role::Blocker, 540, FaultKind::Kill),
        f(Role::Human, 600, FaultKind::Term),
        f(Role::Td3, 660, FaultKind::Term),
        f(Role::Blocker, 720, FaultKind::Stop { steps: 7 }),
        f(Role::Env, 800, FaultKind::Kill),
    ];
    let n = s.schedule.len();
    let (faulty, r) = records(s);
    assert!(r.orchestrator_survived);
    assert_eq!(r.faults.len(), n);
    for fr in &r.faults {
        assert!(fr.injected, "{fr:?}");
        assert!(fr.detection_us.is_some(), "{fr:?} not detected");
    }
    assert_eq!(
        r.inputs.degraded_steps, 0,
        "restart-and-wait decides no step without a role: {:?}",
        r.inputs.degraded_by
    );
    assert_eq!((r.recovery.lost_steps, r.recovery.duplicated_steps), (0, 0));
    assert_eq!(r.recovery.env_resume_mismatches, 0);
    assert!(
        r.recovery.restarts.values().sum::<u32>() >= 10,
        "{:?}",
        r.recovery
    );
    if let Some(d) = first_difference(&clean, &faulty) {
        panic!("the run with faults differs from the clean run at {d}");
    }
    assert_eq!(clean_report.metrics, r.metrics);
}

#[test]
fn with_the_fallback_policy_the_same_faults_change_the_run() {
    // The property above is not vacuous: deciding without the roles changes what happens.
    let (clean, _) = records(spec("det-fallback-clean"));
    let mut s = spec("det-fallback");
    s.faults = s.faults.with_restart(RestartPolicy::Always);
    s.schedule = vec![
        Fault {
            role: Role::Td3,
            step: 100,
            kind: FaultKind::Stop { steps: 40 },
        },
        Fault {
            role: Role::Blocker,
            step: 300,
            kind: FaultKind::Stop { steps: 40 },
        },
    ];
    let (faulty, r) = records(s);
    assert!(r.inputs.degraded_steps > 0);
    assert!(first_difference(&clean, &faulty).is_some());
}

#[test]
fn chaos_verify_resimulates_the_grid_and_compares_with_the_fault_free_run() {
    let dir = std::env::temp_dir().join(format!("det-verify-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let json = dir.join("chaos.json");
    let run = fault_util::run_name("det-verify");
    let out = std::process::Command::new(fault_util::bin_dir().join("copilot"))
        .args([
            "chaos",
            "--steps",
            "500",
            "--env",
            "invisible",
            "--seed",
            "3",
        ])
        .args([
            "--kill",
            "env@100",
            "--stop",
            "td3@200+5",
            "--term",
            "human@300",
        ])
        .args(["--stop", "env@350+8", "--kill", "blocker@420", "--verify"])
        .arg("--run")
        .arg(run.as_str())
        .arg("--record")
        .arg(dir.join("chaos.run"))
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("it ends within"), "{text}");
    assert!(text.contains("re-simulated grid"), "{text}");
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let ver = &v["verification"];
    assert_eq!(ver["resimulation"]["steps"], 500, "{ver}");
    assert_eq!(ver["resimulation"]["differing_steps"], 0, "{ver}");
    assert_eq!(ver["against_fault_free"]["steps"], 500, "{ver}");
    assert_eq!(ver["against_fault_free"]["differing_steps"], 0, "{ver}");
    assert_eq!(ver["must_equal"], true);
    assert_eq!(v["faults"].as_array().map(|f| f.len()), Some(5));
    assert!(v["time_bound_ms"].as_u64().is_some());
    std::fs::remove_dir_all(&dir).unwrap();
}
