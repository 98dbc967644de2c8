use crate::config::{ActionMapping, ActorGradient, CriticAction, StateEncoding};
use crate::*;
use copilot_env::EnvVariant;
use copilot_protocol::agent::MachineAgent;
use copilot_protocol::geometry::{Move, Observation, Pos};

fn tiny_td3() -> Td3Config {
    Td3Config {
        total_steps: 500,
        warmup_steps: 300,
        batch_size: 16,
        eval_every: 200,
        eval_steps: 50,
        eval_seeds: 1,
        max_attempts: 1,
        ..Td3Config::default()
    }
}

fn tiny_dqn() -> DqnConfig {
    DqnConfig {
        total_steps: 700,
        warmup_steps: 300,
        batch_size: 32,
        eval_every: 200,
        eval_steps: 50,
        eval_seeds: 1,
        ..DqnConfig::default()
    }
}

#[test]
fn same_seed_same_weights_bit_for_bit() {
    for (k, cfg) in [
        tiny_td3(),
        Td3Config {
            critic_action: CriticAction::Proto,
            random_action_prob: 0.0,
            ..tiny_td3()
        },
        Td3Config {
            mapping: ActionMapping::Dir2,
            critic_action: CriticAction::Proto,
            episode_limit: 50,
            ..tiny_td3()
        },
        Td3Config {
            state: StateEncoding::Unit,
            actor_gradient: ActorGradient::StraightThrough,
            ..tiny_td3()
        },
        Td3Config {
            state: StateEncoding::Centered,
            ..tiny_td3()
        },
    ]
    .into_iter()
    .enumerate()
    {
        let (a, sa) = train_td3(&cfg, EnvVariant::Invisible, 5).unwrap();
        let (b, sb) = train_td3(&cfg, EnvVariant::Invisible, 5).unwrap();
        assert_eq!(a.actor, b.actor);
        assert_eq!(a.critic1, b.critic1);
        assert_eq!(a.critic2, b.critic2);
        assert_eq!(sa.updates, 200);
        assert_eq!(
            (sa.curve.len(), sa.chosen_point),
            (sb.curve.len(), sb.chosen_point)
        );
        if k == 0 {
            let (c, _) = train_td3(&cfg, EnvVariant::Invisible, 6).unwrap();
            assert_ne!(a.actor, c.actor);
        }
    }
    let (a, _) = train_dqn(&tiny_dqn(), EnvVariant::Visible, 5).unwrap();
    let (b, _) = train_dqn(&tiny_dqn(), EnvVariant::Visible, 5).unwrap();
    assert_eq!(a.q, b.q);
}

#[test]
fn training_changes_the_networks_and_reports_a_curve() {
    let cfg = Td3Config {
        keep_best: false,
        ..tiny_td3()
    };
    let init = td3::Td3Learner::new(&cfg, 9).unwrap();
    let (w, s) = train_td3(&cfg, EnvVariant::Visible, 9).unwrap();
    assert_ne!(w.actor, init.actor);
    assert_ne!(w.critic1, init.critic1);
    assert_eq!(s.agent, "td3");
    assert_eq!(s.curve.len(), 1);
    assert_eq!(s.env_steps, 500);
    assert!(s.curve.iter().all(|p| p.oracle_per_1000 > 50.0));
    assert_eq!(w.summary, s);
    assert_eq!(s.attempts, 1);
    // An attempt that never validates at the bar is followed by a fresh one.
    let (_, s2) = train_td3(
        &Td3Config {
            max_attempts: 2,
            ..cfg
        },
        EnvVariant::Visible,
        9,
    )
    .unwrap();
    assert_eq!((s2.attempts, s2.updates, s2.curve.len()), (2, 400, 2));
    assert!(s2.curve[1].updates > s2.curve[0].updates);
}

#[test]
fn weights_round_trip_and_bad_files_are_named_errors() {
    let dir = tempfile::tempdir().unwrap();
    let (w, _) = train_td3(
        &Td3Config {
            eval_every: 0,
            ..tiny_td3()
        },
        EnvVariant::Visible,
        1,
    )
    .unwrap();
    let p = dir.path().join("agent.td3w");
    w.save(&p).unwrap();
    let back = Td3Weights::load(&p).unwrap();
    assert_eq!(back, w);
    // Same decisions from the loaded weights.
    let mut p1 = Td3Policy::new(w.clone());
    let mut p2 = Td3Policy::new(back);
    let obs = Observation {
        player: Pos::new(3, 4),
        target: Pos::new(10, 2),
        size: 16,
    };
    assert_eq!(p1.act(&obs), p2.act(&obs));
    assert_eq!(p1.name(), "td3");

    let (d, _) = train_dqn(&Td3ConfigLike::dqn(), EnvVariant::Visible, 1).unwrap();
    let q = dir.path().join("agent.dqnw");
    d.save(&q).unwrap();
    assert_eq!(DqnWeights::load(&q).unwrap(), d);
    assert_eq!(DqnPolicy::new(d).name(), "dqn");
    // A DQN file is not TD3 weights, and the error says which is which.
    let e = Td3Weights::load(&q).unwrap_err().to_string();
    assert!(
        e.contains("DQNW") && e.contains("TD3W") && e.contains("agent.dqnw"),
        "{e}"
    );
    // Corruption is caught by the checksum.
    let mut bytes = std::fs::read(&p).unwrap();
    let k = bytes.len() / 2;
    bytes[k] ^= 0x10;
    std::fs::write(&p, &bytes).unwrap();
    let e = Td3Weights::load(&p).unwrap_err().to_string();
    assert!(e.contains("checksum"), "{e}");
    // A well-formed artifact whose actor does not fit the mapping.
    let mut bad = w;
    bad.config.mapping = ActionMapping::Dir2;
    bad.save(&p).unwrap();
    let e = Td3Weights::load(&p).unwrap_err().to_string();
    assert!(e.contains("actor") && e.contains("expected 4 -> 2"), "{e}");
    assert!(Td3Weights::load(&dir.path().join("missing")).is_err());
}

struct Td3ConfigLike;
impl Td3ConfigLike {
    fn dqn() -> DqnConfig {
        DqnConfig {
            eval_every: 0,
            ..tiny_dqn()
        }
    }
}

#[test]
fn invalid_configs_name_the_field() {
    let cases: Vec<(Td3Config, &str)> = vec![
        (
            Td3Config {
                discount: 1.5,
                ..Td3Config::default()
            },
            "td3.discount",
        ),
        (
            Td3Config {
                batch_size: 0,
                ..Td3Config::default()
            },
            "td3.batch_size",
        ),
        (
            Td3Config {
                policy_delay: 0,
                ..Td3Config::default()
            },
            "td3.policy_delay",
        ),
        (
            Td3Config {
                hidden: vec![],
                ..Td3Config::default()
            },
            "td3.hidden",
        ),
        (
            Td3Config {
                actor_lr: -1.0,
                ..Td3Config::default()
            },
            "td3.actor_lr",
        ),
        (
            Td3Config {
                warmup_steps: 200_000,
                ..Td3Config::default()
            },
            "td3.total_steps",
        ),
        (
            Td3Config {
                mapping: ActionMapping::Dir2,
                critic_action: CriticAction::Softmax,
                ..Td3Config::default()
            },
            "td3.critic_action",
        ),
    ];
    for (cfg, field) in cases {
        let e = train_td3(&cfg, EnvVariant::Visible, 1)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains(field), "{e}");
    }
    let e = train_dqn(
        &DqnConfig {
            eps_end: 2.0,
            ..DqnConfig::default()
        },
        EnvVariant::Visible,
        1,
    )
    .err()
    .unwrap()
    .to_string();
    assert!(e.contains("dqn.eps_end"), "{e}");
}

#[test]
fn mappings_pick_the_intended_move() {
    let m = ActionMapping::Argmax4;
    assert_eq!(m.to_move(&[0.1, -0.2, 0.9, 0.3]), Move::Up);
    let d = ActionMapping::Dir2;
    assert_eq!(d.to_move(&[0.5, 0.2]), Move::Right);
    assert_eq!(d.to_move(&[-0.5, 0.2]), Move::Left);
    assert_eq!(d.to_move(&[0.1, 0.2]), Move::Down);
    assert_eq!(d.to_move(&[0.1, -0.7]), Move::Up);
    assert_eq!((m.dim(), d.dim()), (4, 2));
}

#[test]
fn a_short_myopic_dqn_learns_to_chase_targets() {
    // gamma = 0 makes the task a contextual bandit that a few thousand updates solve: a cheap
    // end-to-end check of replay, targets, loss, back-propagation and Adam together.
    let cfg = DqnConfig {
        total_steps: 4_000,
        warmup_steps: 500,
        batch_size: 32,
        discount: 0.0,
        lr: 3e-3,
        eps_decay_steps: 1_000,
        eval_every: 500,
        eval_steps: 300,
        eval_seeds: 2,
        ..DqnConfig::default()
    };
    let (w, _) = train_dqn(&cfg, EnvVariant::Visible, 2).unwrap();
    let c = compare_with_oracle(&mut DqnPolicy::new(w), EnvVariant::Visible, 3, 300);
    assert!(c.ratio > 0.5 && c.agent.fails <= 1, "{c:?}");
}

#[test]
fn state_encodings_scale_the_four_coordinates() {
    let obs = Observation {
        player: Pos::new(0, 15),
        target: Pos::new(8, 7),
        size: 16,
    };
    assert_eq!(StateEncoding::Unit.encode(&obs), obs.features());
    assert_eq!(
        StateEncoding::Centered.encode(&obs),
        [-1.0, 1.0, 0.5 / 7.5, -0.5 / 7.5]
    );
    assert_eq!(StateEncoding::Cells.encode(&obs), [-7.5, 7.5, 0.5, -0.5]);
    // One cell apart: 1/15, 2/15 and 1 apart.
    let next = Observation {
        player: Pos::new(1, 15),
        ..obs
    };
    for (e, step) in [
        (StateEncoding::Unit, 1.0 / 15.0),
        (StateEncoding::Centered, 2.0 / 15.0),
        (StateEncoding::Cells, 1.0),
    ] {
        let d = e.encode(&next)[0] - e.encode(&obs)[0];
        assert!((d - step).abs() < 1e-6, "{e:?}: {d}");
    }
}

/// The policy reads its state encoding from the weights file: a cells-trained actor run on
/// unit features would act on a different state.
#[test]
fn the_policy_uses_the_trained_state_encoding() {
    let (w, _) = train_td3(&tiny_td3(), EnvVariant::Visible, 3).unwrap();
    assert_eq!(w.config.state, StateEncoding::Cells);
    let obs = Observation {
        player: Pos::new(3, 4),
        target: Pos::new(12, 9),
        size: 16,
    };
    let mut ws = copilot_nn::Workspace::new(&w.actor, 1);
    ws.input_mut()
        .as_mut_slice()
        .copy_from_slice(&StateEncoding::Cells.encode(&obs));
    w.actor.forward(&mut ws);
    let direct = ws.output().as_slice().to_vec();
    let mut p = Td3Policy::new(w);
    assert_eq!(p.proto(&obs), direct);
    assert_eq!(p.act(&obs).proto.to_vec(), direct);
}
