//! The weight-loading implementations (`copilot-td3 --policy weights|dqn`, `copilot-blocker
//! --model weights`) pass the conformance suite too. Tiny networks are trained here, in
//! seconds: the suite tests the protocol, not the policy's quality.

use crate::common::faults as fault_util;

use copilot_conformance::{self as conformance, Options};
use copilot_env::EnvVariant;
use copilot_protocol::frames::Role;

fn passes(test: &str, role: Role, argv: Vec<String>) {
    let mut o = Options::new(role, argv, fault_util::run_name(test));
    o.steps = 10;
    let r = conformance::run(&o);
    let failed: Vec<_> = r.checks.iter().filter(|c| !c.passed).collect();
    assert!(r.passed(), "{}: {failed:?}", r.command.join(" "));
}

#[test]
fn td3_and_dqn_weights() {
    let dir = tempfile::tempdir().unwrap();
    let td3_cfg = copilot_td3::Td3Config {
        total_steps: 500,
        warmup_steps: 300,
        batch_size: 16,
        eval_every: 200,
        eval_steps: 50,
        eval_seeds: 1,
        max_attempts: 1,
        ..copilot_td3::Td3Config::default()
    };
    let (w, _) = copilot_td3::train_td3(&td3_cfg, EnvVariant::Visible, 3).unwrap();
    let td3 = dir.path().join("td3.bin");
    w.save(&td3).unwrap();
    let dqn_cfg = copilot_td3::DqnConfig {
        total_steps: 700,
        warmup_steps: 300,
        batch_size: 32,
        eval_every: 200,
        eval_steps: 50,
        eval_seeds: 1,
        ..copilot_td3::DqnConfig::default()
    };
    let (w, _) = copilot_td3::train_dqn(&dqn_cfg, EnvVariant::Visible, 3).unwrap();
    let dqn = dir.path().join("dqn.bin");
    w.save(&dqn).unwrap();
    for (policy, file) in [("weights", &td3), ("dqn", &dqn)] {
        passes(
            "conf-td3w",
            Role::Td3,
            vec![
                fault_util::bin("copilot-td3"),
                "--policy".into(),
                policy.into(),
                "--weights".into(),
                file.display().to_string(),
            ],
        );
    }
}

#[test]
fn blocker_weights() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = copilot_blocker::BlockerConfig {
        updates: 200,
        replay_steps: 2_000,
        labelled_pairs: 2_000,
        batch_size: 32,
        verify_targets: 2,
        ..copilot_blocker::BlockerConfig::default()
    };
    let (w, _) = copilot_blocker::train_blocker(&cfg, EnvVariant::Visible, 3).unwrap();
    let file = dir.path().join("blocker.bin");
    w.save(&file).unwrap();
    passes(
        "conf-blockerw",
        Role::Blocker,
        vec![
            fault_util::bin("copilot-blocker"),
            "--model".into(),
            "weights".into(),
            "--weights".into(),
            file.display().to_string(),
        ],
    );
}
