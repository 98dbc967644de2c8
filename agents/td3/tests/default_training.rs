//! The agent every user gets: the default configuration trained with the seed `copilot run` and
//! `copilot reproduce` derive from master seed 1 must meet the quality bar on the evaluation
//! worlds. (With four attempts it returned an agent at 0.07 of the oracle; with 32 but a
//! 10-world stop check, one that validated at 0.99 and scored 0.88 on the study's 5 worlds.)

use copilot_env::EnvVariant;
use copilot_td3::{compare_with_oracle, train_td3, training_seed, Td3Config, Td3Policy};

fn trains_to_the_bar(variant: EnvVariant) {
    let cfg = Td3Config::default();
    let (w, s) = train_td3(&cfg, variant, training_seed(1, variant)).unwrap();
    assert!(
        s.stopped_early,
        "{variant:?}: no attempt validated at the bar in {} attempts",
        s.attempts
    );
    let mut p = Td3Policy::new(w);
    // The study's evaluation (5 worlds) and the standard one (20 worlds).
    for runs in [5, 20] {
        let c = compare_with_oracle(&mut p, variant, runs, 1000);
        assert!(
            c.meets_bar,
            "{variant:?}, {runs} x 1000 steps: ratio {:.3}, {} fails after {} attempts",
            c.ratio, c.agent.fails, s.attempts
        );
    }
}

#[test]
#[ignore = "trains the full default agent (about a minute in release): cargo test -p copilot-td3 --release -- --ignored"]
fn default_visible_agent_meets_the_bar() {
    trains_to_the_bar(EnvVariant::Visible);
}

#[test]
#[ignore = "trains the full default agent (about 20 s in release): cargo test -p copilot-td3 --release -- --ignored"]
fn default_invisible_agent_meets_the_bar() {
    trains_to_the_bar(EnvVariant::Invisible);
}
