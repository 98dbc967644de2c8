//! The decoder's tests that need trials to decode: the synthetic generator (copilot-human)
//! makes them, so they live here rather than in copilot-decoder, which knows no generator.

use copilot_decoder::calibration::{calibrate, Calibration, Provenance};
use copilot_decoder::cv::{self, accuracy, decode, fuse, DecoderConfig};
use copilot_decoder::diagnostics::{diagnose, permutation_test, posteriors_csv, CSV_HEADER};
use copilot_decoder::features::{bp_features, fc_bp_features, fc_features};
use copilot_decoder::{Threads, Trials, N_CLASSES};
use copilot_human::synthetic::{generate, Preset};

// From copilot-decoder's calibration.rs.

fn small() -> Calibration {
    let mut t = generate(Preset::Kaya, 4, 3);
    // 40 trials per class keeps the test fast.
    let keep: Vec<usize> = (0..t.n_trials())
        .filter(|&i| {
            let c = t.labels[i];
            t.labels[..i].iter().filter(|&&l| l == c).count() < 40
        })
        .collect();
    let per = t.n_channels() * t.n_samples;
    t.data = keep
        .iter()
        .flat_map(|&i| t.data[i * per..(i + 1) * per].to_vec())
        .collect();
    t.labels = keep.iter().map(|&i| t.labels[i]).collect();
    let prov = Provenance {
        dataset: "synthetic-kaya".into(),
        subject: 4,
        files: vec![],
        class_names: Preset::Kaya
            .info()
            .class_names
            .iter()
            .map(|s| s.to_string())
            .collect(),
        recipe: None,
    };
    calibrate(&t, &DecoderConfig::default(), 7, prov, Threads::ONE).unwrap()
}

#[test]
fn round_trip_and_corruption_is_named() {
    let c = small();
    assert_eq!(c.trials.len(), 160);
    assert_eq!(c.summary.per_class, [40; 4]);
    assert!(c.validate().is_ok());
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("s4.calb");
    c.save(&p).unwrap();
    assert_eq!(Calibration::load(&p).unwrap(), c);
    assert!(c.describe().contains("subject 4"));
    let mut bytes = std::fs::read(&p).unwrap();
    let n = bytes.len();
    bytes[n - 3] ^= 1;
    std::fs::write(&p, &bytes).unwrap();
    let e = Calibration::load(&p).unwrap_err().to_string();
    assert!(e.contains("checksum") && e.contains("s4.calb"), "{e}");
    std::fs::write(&p, &bytes[..20]).unwrap();
    assert!(Calibration::load(&p)
        .unwrap_err()
        .to_string()
        .contains("truncated"));
}

#[test]
fn accuracies_match_the_stored_labels() {
    let c = small();
    let n = c.trials.len() as f64;
    let fc = c.trials.iter().filter(|t| t.a_fc == t.label).count() as f64 / n;
    let pp = c.trials.iter().filter(|t| t.a_pp == t.label).count() as f64 / n;
    assert_eq!(fc, c.summary.fc);
    assert_eq!(pp, c.summary.fused);
}

// From copilot-decoder's cv.rs.

#[test]
fn every_thread_count_gives_the_same_bits() {
    // Both CV paths (fold Grams for BP, direct fits for the wider-than-tall FC of a
    // trimmed set) and both feature sets, on 1, 2 and 3 threads.
    let mut t = generate(Preset::Bci2a, 2, 5);
    let keep = 120;
    t.data.truncate(keep * t.n_channels() * t.n_samples);
    t.labels.truncate(keep);
    let cfg = DecoderConfig::default();
    let one = decode(&t, &cfg, 3, Threads::ONE).unwrap();
    for n in [2, 3] {
        let r = decode(&t, &cfg, 3, Threads::new(n).unwrap()).unwrap();
        let bits = |p: &[[f64; N_CLASSES]]| -> Vec<u64> {
            p.iter().flatten().map(|v| v.to_bits()).collect()
        };
        assert_eq!(bits(&r.p_fc), bits(&one.p_fc), "FC, {n} threads");
        assert_eq!(bits(&r.p_bp), bits(&one.p_bp), "BP, {n} threads");
    }
    for n in [2, 5] {
        let th = Threads::new(n).unwrap();
        assert_eq!(fc_features(&t, th), fc_features(&t, Threads::ONE));
        assert_eq!(bp_features(&t, th), bp_features(&t, Threads::ONE));
    }
    // The one-pass pair is the two separate passes.
    let (f, b) = fc_bp_features(&t, Threads::new(2).unwrap());
    assert_eq!(f, fc_features(&t, Threads::ONE));
    assert_eq!(b, bp_features(&t, Threads::ONE));
}

// From copilot-decoder's diagnostics.rs.
fn small_trials() -> Trials {
    let mut t = generate(Preset::Kaya, 3, 2);
    let keep = 160;
    t.data.truncate(keep * t.n_channels() * t.n_samples);
    t.labels.truncate(keep);
    t
}

#[test]
fn diagnostics_and_csv_agree_with_the_calibration() {
    let t = small_trials();
    let cfg = DecoderConfig::default();
    let r = cv::decode(&t, &cfg, 5, Threads::ONE).unwrap();
    let d = diagnose(&t.labels, &r).unwrap();
    let n = t.n_trials();
    assert_eq!(d.fold_sizes.iter().sum::<usize>(), n);
    assert_eq!(d.confusion_fused.iter().flatten().sum::<usize>(), n);
    let fused = fuse(&r.p_fc, &r.p_bp);
    let pooled = accuracy(&fused, &t.labels);
    let diag: usize = (0..4).map(|c| d.confusion_fused[c][c]).sum();
    assert_eq!(diag as f64 / n as f64, pooled);
    // The size-weighted mean of the fold accuracies is the pooled accuracy.
    let w: f64 = d
        .fused
        .per_fold
        .iter()
        .zip(&d.fold_sizes)
        .map(|(a, &s)| a * s as f64)
        .sum::<f64>()
        / n as f64;
    assert!((w - pooled).abs() < 1e-12);
    let k = d.kappa_fused.unwrap();
    assert!((-1.0..=1.0).contains(&k));
    let csv = posteriors_csv(3, &t.labels, &r).unwrap();
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(rows.len(), n);
    assert_eq!(rows[0].split(',').count(), CSV_HEADER.split(',').count());
    let f: Vec<&str> = rows[7].split(',').collect();
    assert_eq!(f[0], "3");
    assert_eq!(f[1], "7");
    assert_eq!(f[2], r.fold[7].to_string());
    assert_eq!(f[3], t.labels[7].to_string());
    let p: f64 = f[15].parse().unwrap();
    assert_eq!(p, fused[7][0]);
}

#[test]
fn permutation_test_is_seeded_thread_independent_and_finds_the_signal() {
    let t = small_trials();
    let cfg = DecoderConfig::default();
    let r = cv::decode(&t, &cfg, 5, Threads::ONE).unwrap();
    let fused = fuse(&r.p_fc, &r.p_bp);
    let obs = (
        accuracy(&r.p_fc, &t.labels),
        accuracy(&r.p_bp, &t.labels),
        accuracy(&fused, &t.labels),
    );
    let a = permutation_test(&t, &cfg, 5, obs, 9, Threads::ONE).unwrap();
    let b = permutation_test(&t, &cfg, 5, obs, 9, Threads::new(3).unwrap()).unwrap();
    assert_eq!(a, b);
    assert_eq!(a.null_fused.len(), 9);
    // The synthetic subject carries a class signal (0.44 fused on these 160 trials, chance
    // 0.25): no permutation reaches it.
    assert!(obs.2 > 0.35, "{obs:?}");
    assert!(
        a.null_fused.iter().all(|&s| s < obs.2),
        "{:?}",
        a.null_fused
    );
    assert_eq!(a.p_fused, 0.1);
    let at_least = a.null_bp.iter().filter(|&&s| s >= obs.1).count();
    assert_eq!(a.p_bp, (1 + at_least) as f64 / 10.0);
    let c = permutation_test(&t, &cfg, 6, obs, 9, Threads::ONE).unwrap();
    assert_ne!(c.null_fused, a.null_fused);
    let none = permutation_test(&t, &cfg, 5, obs, 0, Threads::ONE).unwrap();
    assert_eq!(none.p_fused, 1.0);
}
