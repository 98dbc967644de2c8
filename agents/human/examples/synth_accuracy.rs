//! Per-subject 10-fold accuracies of the synthetic presets (for tuning the generator).
//! `cargo run --release -p copilot-human --example synth_accuracy -- kaya 1`
use copilot_decoder::cv::{accuracy, decode, fuse, DecoderConfig};
use copilot_decoder::lda::Solver;
use copilot_decoder::Threads;
use copilot_human::synthetic::{generate, subject_params, Preset};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let preset = args
        .get(1)
        .and_then(|s| Preset::from_name(s))
        .unwrap_or(Preset::Kaya);
    let seed: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1);
    let solver = if args.get(3).map(String::as_str) == Some("lsqr") {
        Solver::LsqrLedoitWolf
    } else {
        Solver::Svd
    };
    let cfg = DecoderConfig {
        solver,
        ..DecoderConfig::default()
    };
    let mut fused_all = Vec::new();
    for s in 1..=preset.info().n_subjects as u32 {
        let t = generate(preset, s, seed);
        let q = subject_params(preset, s, seed).quality;
        match decode(&t, &cfg, seed, Threads::available()) {
            Ok(r) => {
                let fu = fuse(&r.p_fc, &r.p_bp);
                let (a, b, c) = (
                    accuracy(&r.p_fc, &t.labels),
                    accuracy(&r.p_bp, &t.labels),
                    accuracy(&fu, &t.labels),
                );
                fused_all.push(c);
                println!(
                    "subject {s:2} q {q:.2}  fc {a:.3}  bp {b:.3}  fused {c:.3}  ({:.3} s)",
                    r.timing.total()
                );
            }
            Err(e) => println!("subject {s}: {e}"),
        }
    }
    let mean = fused_all.iter().sum::<f64>() / fused_all.len().max(1) as f64;
    println!("mean fused {mean:.3}");
}
