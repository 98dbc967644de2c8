//! Gradient updates per second of our TD3 (batch 256, twin critics, policy delay 2, soft target
//! updates) on one thread, measured as `scripts/peers/td3_torch.py --mode bench` does; prints
//! one JSON line. Used by scripts/bench_td3.sh.
//!
//! cargo run --release -p copilot-td3 --example bench -- [UPDATES] [key=value ...]

use copilot_td3::{bench_updates, Td3Config};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let updates: u64 = match args.first() {
        Some(a) => a
            .parse()
            .map_err(|_| format!("'{a}' is not a number of updates"))?,
        None => 20_000,
    };
    let cfg: Td3Config =
        toml::from_str(&args.iter().skip(1).cloned().collect::<Vec<_>>().join("\n"))?;
    let ups = bench_updates(&cfg, updates, 1)?;
    println!(
        "{}",
        serde_json::json!({
            "impl": "copilot-td3 (Rust, nalgebra)", "updates": updates, "batch": cfg.batch_size,
            "hidden": cfg.hidden, "policy_delay": cfg.policy_delay,
            "critic_action": cfg.critic_action, "updates_per_s": (ups * 10.0).round() / 10.0,
        })
    );
    Ok(())
}
