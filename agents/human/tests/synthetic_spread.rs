//! The synthetic presets reproduce the accuracy ranges they are designed for (see
//! `copilot_human::synthetic`): Kaya-like subjects spread from near chance to above 85-90%
//! fused 10-fold accuracy, BCI-IV-2a-like subjects stay around 30-35%, and functional
//! connectivity carries information of its own.

use copilot_decoder::cv::{accuracy, decode, fuse, DecoderConfig};
use copilot_decoder::Threads;
use copilot_human::synthetic::{generate, Preset};

/// (fc, bp, fused) per subject.
fn accuracies(preset: Preset, seed: u64) -> Vec<(f64, f64, f64)> {
    (1..=preset.info().n_subjects as u32)
        .map(|s| {
            let t = generate(preset, s, seed);
            let r = decode(&t, &DecoderConfig::default(), seed, Threads::ONE).unwrap();
            let fu = fuse(&r.p_fc, &r.p_bp);
            (
                accuracy(&r.p_fc, &t.labels),
                accuracy(&r.p_bp, &t.labels),
                accuracy(&fu, &t.labels),
            )
        })
        .collect()
}

#[test]
fn kaya_preset_spreads_from_chance_to_above_85_percent() {
    for seed in [1, 2] {
        let acc = accuracies(Preset::Kaya, seed);
        let fused: Vec<f64> = acc.iter().map(|a| a.2).collect();
        let best = fused.iter().copied().fold(0.0, f64::max);
        let worst = fused.iter().copied().fold(1.0, f64::min);
        eprintln!("seed {seed}: fused {fused:.3?}");
        assert!(best > 0.85, "seed {seed}: best subject {best}");
        assert!(worst < 0.45, "seed {seed}: worst subject {worst}");
        // FC is informative on its own (class-dependent coupling), not only through power.
        let best_fc = acc.iter().map(|a| a.0).fold(0.0, f64::max);
        assert!(best_fc > 0.6, "seed {seed}: best FC {best_fc}");
        // Fusion helps the good subjects: their fused accuracy beats BP alone.
        let i = fused.iter().position(|&f| f == best).unwrap();
        assert!(acc[i].2 > acc[i].1, "{:?}", acc[i]);
    }
}

#[test]
fn bci2a_preset_stays_near_a_third() {
    let acc = accuracies(Preset::Bci2a, 1);
    let mean = acc.iter().map(|a| a.2).sum::<f64>() / acc.len() as f64;
    eprintln!("bci2a fused mean {mean:.3}: {acc:.3?}");
    assert!((0.25..0.45).contains(&mean), "mean fused {mean}");
}
