//! The multi-process lockstep run records exactly the in-process evaluator's steps, for every
//! scheme; `copilot replay` confirms every decision; `copilot report` reads the file.

use crate::common;

use copilot_core::{EvalConfig, Evaluator, Scheme, TreeConfig};
use copilot_env::{EnvConfig, EnvVariant, OraclePolicy, WallBlocker};
use copilot_human::ScriptedHuman;
use copilot_protocol::seed;
use copilot_runfile::recorder::read_all;

const STEPS: u64 = 400;
const SEED: u64 = 11;

fn in_process(scheme: Scheme) -> Vec<copilot_core::StepRecord> {
    let mut human = ScriptedHuman::new(0.7, 0.6, seed::derive(SEED, "human"));
    let mut td3 = OraclePolicy;
    let mut blocker = WallBlocker;
    let cfg = EvalConfig {
        scheme,
        env: EnvConfig::new(EnvVariant::Invisible),
        steps: STEPS,
        env_seed: seed::derive(SEED, "env"),
        tree: TreeConfig::default(),
    };
    Evaluator::new(cfg, &mut human, &mut td3, &mut blocker)
        .run()
        .unwrap()
        .records
}

#[test]
fn lockstep_runs_match_the_evaluator_for_every_scheme() {
    let dir = tempfile::tempdir().unwrap();
    for scheme in Scheme::ALL {
        let run = common::run_name("equiv");
        let path = dir.path().join(format!("{}.run", scheme.name()));
        let out = common::copilot()
            .args([
                "run",
                "--agents",
                "stand-in",
                "--scheme",
                scheme.name(),
                "--env",
                "invisible",
            ])
            .args(["--steps", &STEPS.to_string(), "--seed", &SEED.to_string()])
            .args(["--run", &run, "--record"])
            .arg(&path)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{scheme}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let f = read_all(&path).unwrap();
        assert_eq!(f.damaged, None);
        let s = f.summary.expect("summary");
        assert_eq!(s.steps_run, STEPS);
        assert_eq!(s.misses, [0; 3], "{scheme}: lockstep never misses");
        let want = in_process(scheme);
        assert_eq!(f.steps.len(), want.len());
        for (got, want) in f.steps.iter().zip(&want) {
            assert_eq!(got.record, *want, "{scheme}: step {} differs", want.step);
            // Timestamps are causal.
            let t = &got.times;
            assert!(t.state_sent <= t.action_sent && t.action_sent <= t.env_recv);
            assert!(t.env_recv <= t.next_state_sent);
        }

        let replay = common::copilot().arg("replay").arg(&path).output().unwrap();
        assert!(replay.status.success());
        let text = String::from_utf8_lossy(&replay.stdout);
        assert!(
            text.contains(&format!("{STEPS} decisions match, 0 differ")),
            "{text}"
        );
    }
}

#[test]
fn report_prints_metrics_and_latency_and_writes_json() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("r.run");
    let run = common::run_name("report");
    let st = common::copilot()
        .args([
            "run", "--agents", "stand-in", "--steps", "200", "--run", &run, "--record",
        ])
        .arg(&path)
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let json = dir.path().join("r.json");
    let out = common::copilot()
        .arg("report")
        .arg(&path)
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("end-to-end") && text.contains("approach_score"),
        "{text}"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["metrics"]["steps"], 200.0);
    assert_eq!(v["latency"]["stages"]["end-to-end"]["n"], 199);
    assert_eq!(v["complete"], true);
}
