//! The in-process evaluator with the reference agents: the figures the rules imply.

use copilot_core::{EvalConfig, Evaluation, Evaluator, Scheme, TreeConfig};
use copilot_env::{EnvConfig, EnvVariant, OraclePolicy, RandomPolicy, WallBlocker};
use copilot_human::ScriptedHuman;
use copilot_protocol::seed;

fn run(
    scheme: Scheme,
    variant: EnvVariant,
    acc: (f64, f64),
    seed_: u64,
    random_td3: bool,
) -> Evaluation {
    let mut human = ScriptedHuman::new(acc.0, acc.1, seed::derive(seed_, "human"));
    let mut oracle = OraclePolicy;
    let mut random = RandomPolicy::new(seed::derive(seed_, "td3"));
    let td3: &mut dyn copilot_protocol::agent::MachineAgent =
        if random_td3 { &mut random } else { &mut oracle };
    let mut blocker = WallBlocker;
    let cfg = EvalConfig {
        scheme,
        env: EnvConfig::new(variant),
        steps: 1000,
        env_seed: seed::derive(seed_, "env"),
        tree: TreeConfig::default(),
    };
    Evaluator::new(cfg, &mut human, td3, &mut blocker)
        .run()
        .unwrap()
}

#[test]
fn td3_only_has_no_human_share_and_eeg_nb_all_of_it() {
    use copilot_core::metrics::{HumanActionRule, WorkloadRule};
    let t = run(Scheme::Td3, EnvVariant::Invisible, (0.7, 0.6), 1, false).metrics;
    assert_eq!(t.human_action_pct(), 0.0);
    assert_eq!(t.human_action_pct_by(HumanActionRule::Authority), 0.0);
    assert_eq!(t.workload_pct_by(WorkloadRule::Steps), 0.0);
    assert_eq!(t.fails, 0);
    let e = run(Scheme::EegNb, EnvVariant::Invisible, (0.7, 0.6), 1, false).metrics;
    assert_eq!(e.human_action_pct(), 100.0);
    assert_eq!(e.human_action_pct_by(HumanActionRule::Authority), 100.0);
    assert_eq!(e.workload_pct_by(WorkloadRule::Steps), 100.0);
    // The workload used in the scores is the share of invisible targets among those reached.
    for m in [t, e] {
        let want = 100.0 * m.invisible as f64 / (m.visible + m.invisible).max(1) as f64;
        assert_eq!(m.workload_pct(), want);
    }
}

#[test]
fn full_blocking_drives_fails_to_zero() {
    for s in 0..5 {
        let nb = run(Scheme::EegNb, EnvVariant::Visible, (0.5, 0.4), s, false).metrics;
        let fb = run(Scheme::EegFb, EnvVariant::Visible, (0.5, 0.4), s, false).metrics;
        let cofb = run(Scheme::CoFb, EnvVariant::Visible, (0.5, 0.4), s, false).metrics;
        assert!(nb.fails > 0, "a 50% decoder walks into walls");
        assert_eq!(fb.fails, 0);
        assert_eq!(cofb.fails, 0);
        assert!(fb.blocks > 0);
    }
}

#[test]
fn a_perfect_human_with_the_oracle_copilot_reaches_every_invisible_target_td3_cannot_see() {
    let mut inv_td3 = 0;
    let mut inv_sp = 0;
    for s in 0..10 {
        inv_td3 += run(Scheme::Td3, EnvVariant::Invisible, (1.0, 1.0), s, false)
            .metrics
            .invisible;
        let sp = run(Scheme::CoFbSp, EnvVariant::Invisible, (1.0, 1.0), s, false).metrics;
        inv_sp += sp.invisible;
        assert_eq!(sp.fails, 0);
    }
    assert!(inv_sp > inv_td3 + 10, "SP {inv_sp} vs TD3 {inv_td3}");
}

#[test]
fn random_td3_fails_often_and_the_copilot_rescues_it() {
    let r = run(Scheme::Td3, EnvVariant::Visible, (0.9, 0.9), 3, true).metrics;
    assert!(r.fails > 5);
    let c = run(Scheme::CoFb, EnvVariant::Visible, (0.9, 0.9), 3, true).metrics;
    assert!(c.visible > r.visible);
}

#[test]
fn same_seed_same_records_and_schemes_see_the_same_human_stream() {
    let a = run(Scheme::CoFb, EnvVariant::Invisible, (0.7, 0.6), 9, false);
    let b = run(Scheme::CoFb, EnvVariant::Invisible, (0.7, 0.6), 9, false);
    assert_eq!(a, b);
    let c = run(Scheme::CoNb, EnvVariant::Invisible, (0.7, 0.6), 9, false);
    assert_eq!(a.records[0].inputs.human, c.records[0].inputs.human);
    assert_ne!(
        a,
        run(Scheme::CoFb, EnvVariant::Invisible, (0.7, 0.6), 10, false)
    );
}
