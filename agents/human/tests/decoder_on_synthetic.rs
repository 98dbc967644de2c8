//! The decoder's tests that need trials to decode: the synthetic generator (copilot-human)
//! makes them, so they live here rather than in copilot-decoder, which knows no generator.

use copilot_decoder::calibration::{calibrate, Calibration, Provenance};
use copilot_decoder::cv::{self, accuracy, decode, fuse, DecoderConfig};
use copilot_decoder::diagnostics::{
    csv_header, diagnose, permutation_test, posteriors_csv, CsvTrials,
};
use copilot_decoder::features::{bp_features, fc_bp_features, fc_features};
use copilot_decoder::TrialOrigin;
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
    assert_eq!(c.summary.trials_per_class, [40; 4]);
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
    let d = diagnose(&t.labels, &r, 1.0).unwrap();
    let n = t.n_trials();
    // Balanced accuracy is the mean of the per-class accuracies, each from the matrix's row.
    let per = d.scores_fused.accuracy_per_class;
    for (c, (acc, row)) in per.iter().zip(&d.confusion_fused).enumerate() {
        let n: usize = row.iter().sum();
        assert_eq!(*acc, Some(row[c] as f64 / n as f64));
    }
    let mean = per.iter().flatten().sum::<f64>() / 4.0;
    assert!((d.scores_fused.balanced_accuracy - mean).abs() < 1e-15);
    // ITR of 1 s trials: bits per minute = 60 x bits per trial.
    let itr = d.scores_fused.itr.unwrap();
    assert!((itr.bits_per_min - 60.0 * itr.bits_per_trial).abs() < 1e-12);
    assert!(itr.bits_per_trial > 0.0 && itr.bits_per_trial < 2.0);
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
    let names: Vec<String> = ["left hand", "right hand", "left leg", "right leg"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let origins: Vec<TrialOrigin> = (0..n)
        .map(|i| TrialOrigin {
            run: 1 + (i % 3) as u32,
            onset_sample: 200 * i as i64,
            onset_s: i as f64,
        })
        .collect();
    let mut rows_of = CsvTrials {
        subject: 3,
        labels: &t.labels,
        class_names: &names,
        origins: Some(&origins),
    };
    let csv = posteriors_csv(&rows_of, &r).unwrap();
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(rows.len(), n);
    let header = csv_header(&names);
    let cols: Vec<&str> = header.split(',').collect();
    assert_eq!(rows[0].split(',').count(), cols.len());
    let f: Vec<&str> = rows[7].split(',').collect();
    let at = |c: &str| f[cols.iter().position(|&h| h == c).unwrap()];
    assert_eq!(at("subject"), "3");
    assert_eq!(at("trial"), "7");
    assert_eq!(at("run"), "2");
    assert_eq!(at("onset_sample"), "1400");
    assert_eq!(at("onset_s"), "7.0");
    assert_eq!(at("fold"), r.fold[7].to_string());
    assert_eq!(at("true_class"), names[t.labels[7] as usize]);
    let decoded = copilot_decoder::cv::argmax(&fused[7]) as usize;
    assert_eq!(at("decoded_fused"), names[decoded]);
    let p: f64 = at("p_fused_left_hand").parse().unwrap();
    assert_eq!(p, fused[7][0]);
    let p: f64 = at("p_bp_right_leg").parse().unwrap();
    assert_eq!(p, r.p_bp[7][3]);
    // No recording (the generator): run and onset cells are empty.
    rows_of.origins = None;
    let csv = posteriors_csv(&rows_of, &r).unwrap();
    let f: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    assert_eq!((f[2], f[3], f[4]), ("", "", ""));
    // Origins that do not line up with the trials are refused.
    rows_of.origins = Some(&origins[1..]);
    let e = posteriors_csv(&rows_of, &r).unwrap_err().to_string();
    assert!(e.contains("trial origins"), "{e}");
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
    let a = permutation_test(&t, &cfg, 5, obs, 9, None, Threads::ONE).unwrap();
    let b = permutation_test(&t, &cfg, 5, obs, 9, None, Threads::new(3).unwrap()).unwrap();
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
    assert_eq!(a.p_floor, 0.1);
    assert!(a.p_fused_is_floor);
    let at_least = a.null_bp.iter().filter(|&&s| s >= obs.1).count();
    assert_eq!(a.p_bp, (1 + at_least) as f64 / 10.0);
    assert_eq!(a.p_bp_is_floor, at_least == 0);
    let c = permutation_test(&t, &cfg, 6, obs, 9, None, Threads::ONE).unwrap();
    assert_ne!(c.null_fused, a.null_fused);
    let none = permutation_test(&t, &cfg, 5, obs, 0, None, Threads::ONE).unwrap();
    assert_eq!(none.p_fused, 1.0);
}

#[test]
fn grouped_permutation_test_is_seeded_thread_independent_and_keeps_the_runs() {
    let t = small_trials();
    let cfg = DecoderConfig::default();
    // Four runs of interleaved trials, so every run holds every class.
    let runs: Vec<u32> = (0..t.n_trials()).map(|i| 1 + (i % 4) as u32).collect();
    let fold = cv::grouped_folds(&t.labels, &runs).unwrap();
    let r = cv::decode_with_folds(&t, &cfg, fold, Threads::ONE).unwrap();
    let fused = fuse(&r.p_fc, &r.p_bp);
    let obs = (
        accuracy(&r.p_fc, &t.labels),
        accuracy(&r.p_bp, &t.labels),
        accuracy(&fused, &t.labels),
    );
    let a = permutation_test(&t, &cfg, 5, obs, 6, Some(&runs), Threads::ONE).unwrap();
    let b = permutation_test(&t, &cfg, 5, obs, 6, Some(&runs), Threads::new(2).unwrap()).unwrap();
    assert_eq!(a, b);
    let strat = permutation_test(&t, &cfg, 5, obs, 6, None, Threads::ONE).unwrap();
    assert_ne!(a.null_fused, strat.null_fused);
    assert!(a.null_fused.iter().all(|&s| s < obs.2), "{a:?}");
    assert!(a.p_fused_is_floor);
    // One run only: refused, as the calibration's folds are.
    let one = vec![1; t.n_trials()];
    let e = permutation_test(&t, &cfg, 5, obs, 2, Some(&one), Threads::ONE).unwrap_err();
    assert!(e.to_string().contains("at least 2 recording runs"), "{e}");
}
