//! The agent every user gets: the default configuration trained with the seed `copilot run` and
//! `copilot reproduce` derive from master seeds 1-5 must stop at the bar in its first attempt
//! (the restart budget is a safety net the shipped configuration must not need) and meet the
//! quality bar on the evaluation worlds. (With the state in [0, 1] the visible agent of master
//! seed 1 needed 6 attempts; with four attempts it once returned an agent at 0.07 of the
//! oracle; with a 10-world stop check, one that validated at 0.99 and scored 0.88.)

use copilot_env::EnvVariant;
use copilot_td3::{compare_with_oracle, train_td3, training_seed, Td3Config, Td3Policy};

fn first_attempts_reach_the_bar(variant: EnvVariant) {
    let cfg = Td3Config::default();
    for master in 1..=5 {
        let (w, s) = train_td3(&cfg, variant, training_seed(master, variant)).unwrap();
        assert!(
            s.stopped_early && s.attempts == 1,
            "{variant:?}, master seed {master}: {} attempts, stopped at the bar: {}",
            s.attempts,
            s.stopped_early
        );
        let mut p = Td3Policy::new(w);
        // The study's evaluation (5 worlds) and the standard one (20 worlds).
        for runs in [5, 20] {
            let c = compare_with_oracle(&mut p, variant, runs, 1000);
            assert!(
                c.meets_bar,
                "{variant:?}, master seed {master}, {runs} x 1000 steps: ratio {:.3}, {} fails",
                c.ratio, c.agent.fails
            );
        }
    }
}

#[test]
fn default_visible_agents_learn_in_one_attempt() {
    first_attempts_reach_the_bar(EnvVariant::Visible);
}

#[test]
fn default_invisible_agents_learn_in_one_attempt() {
    first_attempts_reach_the_bar(EnvVariant::Invisible);
}
