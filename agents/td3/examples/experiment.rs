//! Research driver for docs/TD3.md: train TD3 or the DQN control with `key=value` overrides of
//! the default configuration and print the validation curve and the 20 x 1000-step evaluation.
//!
//! cargo run --release -p copilot-td3 --example experiment -- td3 visible 1 discount=0.9

use copilot_env::EnvVariant;
use copilot_td3::{
    compare_with_oracle, train_dqn, train_td3, DqnConfig, DqnPolicy, Td3Config, Td3Policy,
};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 3 {
        return Err("usage: experiment td3|dqn visible|invisible SEED [key=value ...]".into());
    }
    let variant: EnvVariant = args[1].parse()?;
    let seed: u64 = args[2].parse()?;
    let overrides = args[3..].join("\n");
    let (name, cmp, summary) = match args[0].as_str() {
        "td3" => {
            let cfg: Td3Config = toml::from_str(&overrides)?;
            let (w, s) = train_td3(&cfg, variant, seed)?;
            diagnose(&w);
            let mut p = Td3Policy::new(w);
            ("td3", compare_with_oracle(&mut p, variant, 20, 1000), s)
        }
        "dqn" => {
            let cfg: DqnConfig = toml::from_str(&overrides)?;
            let (w, s) = train_dqn(&cfg, variant, seed)?;
            let mut p = DqnPolicy::new(w);
            ("dqn", compare_with_oracle(&mut p, variant, 20, 1000), s)
        }
        other => return Err(format!("unknown agent {other}").into()),
    };
    for p in &summary.curve {
        println!(
            "curve updates={:>7} steps={:>7} t={:>6.2}s targets/1000={:>6.1} oracle={:>6.1} fails={} closer/1000={:.0}",
            p.updates, p.env_steps, p.train_seconds, p.visible_per_1000, p.oracle_per_1000, p.fails, p.closer_per_1000
        );
    }
    println!(
        "RESULT agent={name} variant={} seed={seed} [{}] train_s={:.2} updates={} chosen={:?} time_to_bar={:?} | eval20x1000: targets={} oracle={} ratio={:.3} fails={} closer={} bar={}",
        variant.name(),
        args[3..].join(" "),
        summary.train_seconds,
        summary.updates,
        summary.chosen_point,
        summary.time_to_bar_s,
        cmp.agent.visible,
        cmp.oracle.visible,
        cmp.ratio,
        cmp.agent.fails,
        cmp.agent.closer,
        cmp.meets_bar
    );
    Ok(())
}

/// Over every player cell and 16 targets: how often the critic's preferred canonical action
/// and the actor's move are closer moves, and how often they pick a wall.
fn diagnose(w: &copilot_td3::Td3Weights) {
    use copilot_nn::Workspace;
    use copilot_protocol::geometry::{closer_moves, Move, Observation, Pos};
    let mut pol = Td3Policy::new(w.clone());
    let critic = &w.critic1;
    let mut ws = Workspace::new(critic, 4);
    let (mut n, mut critic_ok, mut actor_ok, mut gap) = (0u32, 0u32, 0u32, 0.0f64);
    let mut wrong_by_d = [0u32; 6];
    let mut wrong_axis = 0u32;
    for px in 0..16 {
        for py in 0..16 {
            for k in 0..16 {
                let t = Pos::new((k * 5 + 3) % 16, (k * 7 + 1) % 16);
                let p = Pos::new(px, py);
                if t == p {
                    continue;
                }
                let obs = Observation {
                    player: p,
                    target: t,
                    size: 16,
                };
                let f = obs.features();
                let ad = w.config.mapping.dim();
                for a in 0..4 {
                    for (i, &v) in f.iter().enumerate() {
                        ws.input_mut()[(a, i)] = v;
                    }
                    let mut canon = vec![-1.0f32; ad];
                    if ad == 4 {
                        canon[a] = 1.0;
                        if w.config.critic_action == copilot_td3::config::CriticAction::Softmax {
                            canon = vec![0.0; 4];
                            canon[a] = 1.0;
                        }
                    } else {
                        canon = match a {
                            0 => vec![-1.0, 0.0],
                            1 => vec![1.0, 0.0],
                            2 => vec![0.0, -1.0],
                            _ => vec![0.0, 1.0],
                        };
                    }
                    for (i, &v) in canon.iter().enumerate() {
                        ws.input_mut()[(a, 4 + i)] = v;
                    }
                }
                critic.forward(&mut ws);
                let q = [
                    ws.output()[(0, 0)],
                    ws.output()[(1, 0)],
                    ws.output()[(2, 0)],
                    ws.output()[(3, 0)],
                ];
                let good = closer_moves(p, t);
                let cm = Move::argmax(&q);
                critic_ok += u32::from(good.contains(&cm));
                let am = copilot_protocol::agent::MachineAgent::act(&mut pol, &obs).action;
                actor_ok += u32::from(good.contains(&am));
                if !good.contains(&am) {
                    let d = (p.manhattan(t) as usize).min(5);
                    wrong_by_d[d] += 1;
                    if t.x == p.x || t.y == p.y {
                        wrong_axis += 1;
                    }
                }
                let best_good = good.iter().map(|m| q[m.index()]).fold(f32::MIN, f32::max);
                let best_bad = Move::ALL
                    .iter()
                    .filter(|m| !good.contains(m))
                    .map(|m| q[m.index()])
                    .fold(f32::MIN, f32::max);
                gap += f64::from(best_good - best_bad);
                n += 1;
            }
        }
    }
    println!(
        "DIAG actor wrong by distance 1..5+: {:?}, on a shared row/column: {wrong_axis}",
        &wrong_by_d[1..]
    );
    println!(
        "DIAG critic_right={:.3} actor_right={:.3} mean_gap={:.3}",
        critic_ok as f64 / n as f64,
        actor_ok as f64 / n as f64,
        gap / n as f64
    );
}
