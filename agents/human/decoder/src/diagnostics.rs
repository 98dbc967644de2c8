//! What a researcher needs to judge a calibration (issue 18): per-fold accuracies and their
//! spread, the confusion matrix, the chance levels, Cohen's kappa, a label-permutation test,
//! and the out-of-fold posteriors as CSV.
//!
//! Everything here is a pure function of the labels, the folds and the out-of-fold posteriors
//! of [`cv::decode`], except [`permutation_test`], which re-runs the cross-validation.
//!
//! # Permutation test
//!
//! The null distribution of scikit-learn's `permutation_test_score`: permutation `i` (of `n`)
//! shuffles the labels with a Fisher-Yates pass driven by the ChaCha8 stream
//! `seed::derive_index(seed, "permutation", i)`, rebuilds the stratified folds from the
//! shuffled labels with the calibration's folds seed (as scikit-learn splits the shuffled `y`
//! with the same splitter), and runs the same features, standardisation and LDA as the
//! calibration. The statistic is the pooled out-of-fold accuracy (the calibration's
//! `fused`, not scikit-learn's mean of fold scores), and
//! `p = (1 + #{permuted >= observed}) / (1 + n)`. Permutations run on the [`Threads`] given,
//! one permutation per task, each with one thread inside: the scores are the same for any
//! thread count.

use crate::cv::{self, accuracy, argmax, fuse, DecodeResult, DecoderConfig};
use crate::error::DecoderError;
use crate::features::fc_bp_features;
use crate::parallel::{self, Threads};
use crate::{Trials, N_CLASSES};
use copilot_protocol::seed;
use rand::Rng;
use serde::{Deserialize, Serialize};

fn bad(what: &str, detail: String) -> DecoderError {
    DecoderError::BadTrials {
        what: what.into(),
        detail,
    }
}

fn check_labels(what: &str, labels: &[u8]) -> Result<(), DecoderError> {
    match labels.iter().find(|&&l| l as usize >= N_CLASSES) {
        Some(l) => Err(bad(what, format!("class {l} outside 0..{N_CLASSES}"))),
        None => Ok(()),
    }
}

/// Mean, sample SD (`n - 1`; 0 for one value), minimum and maximum.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    pub mean: f64,
    pub sd: f64,
    pub min: f64,
    pub max: f64,
}

/// The spread of `v`; None when `v` is empty.
pub fn spread(v: &[f64]) -> Option<Spread> {
    let n = v.len();
    if n == 0 {
        return None;
    }
    let mean = v.iter().sum::<f64>() / n as f64;
    let sd = if n > 1 {
        (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
    } else {
        0.0
    };
    Some(Spread {
        mean,
        sd,
        min: v.iter().copied().fold(f64::INFINITY, f64::min),
        max: v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    })
}

/// Accuracy of `decoded` within each fold `0..k` (`k` = largest fold index + 1). A fold with
/// no trial is an error.
pub fn per_fold_accuracy(
    labels: &[u8],
    decoded: &[u8],
    fold: &[usize],
) -> Result<Vec<f64>, DecoderError> {
    if labels.len() != decoded.len() || labels.len() != fold.len() {
        return Err(bad(
            "per-fold accuracy",
            format!(
                "{} labels, {} decoded, {} fold indices",
                labels.len(),
                decoded.len(),
                fold.len()
            ),
        ));
    }
    let k = fold.iter().copied().max().map_or(0, |m| m + 1);
    let mut hits = vec![0usize; k];
    let mut count = vec![0usize; k];
    for ((&l, &d), &f) in labels.iter().zip(decoded).zip(fold) {
        count[f] += 1;
        hits[f] += usize::from(l == d);
    }
    hits.iter()
        .zip(&count)
        .enumerate()
        .map(|(f, (&h, &c))| {
            if c == 0 {
                Err(bad("per-fold accuracy", format!("fold {f} holds no trial")))
            } else {
                Ok(h as f64 / c as f64)
            }
        })
        .collect()
}

/// Counts `m[true][decoded]`.
pub type Confusion = [[usize; N_CLASSES]; N_CLASSES];

/// The confusion matrix of `decoded` against `labels` (rows true class, columns decoded).
pub fn confusion_matrix(labels: &[u8], decoded: &[u8]) -> Result<Confusion, DecoderError> {
    if labels.len() != decoded.len() {
        return Err(bad(
            "confusion matrix",
            format!("{} labels, {} decoded", labels.len(), decoded.len()),
        ));
    }
    check_labels("confusion matrix", labels)?;
    check_labels("confusion matrix", decoded)?;
    let mut m = [[0usize; N_CLASSES]; N_CLASSES];
    for (&l, &d) in labels.iter().zip(decoded) {
        m[l as usize][d as usize] += 1;
    }
    Ok(m)
}

/// Cohen's kappa of a confusion matrix, `(p_o - p_e) / (1 - p_e)` with `p_o` the diagonal
/// fraction and `p_e = sum_c row_c col_c / n^2` (scikit-learn's `cohen_kappa_score`,
/// unweighted). None when undefined: no trial, or `p_e = 1` (both raters use one class).
pub fn cohen_kappa(m: &Confusion) -> Option<f64> {
    let n: usize = m.iter().flatten().sum();
    if n == 0 {
        return None;
    }
    let n = n as f64;
    let diag: usize = (0..N_CLASSES).map(|c| m[c][c]).sum();
    let po = diag as f64 / n;
    let pe: f64 = (0..N_CLASSES)
        .map(|c| {
            let row: usize = m[c].iter().sum();
            let col: usize = m.iter().map(|r| r[c]).sum();
            row as f64 * col as f64
        })
        .sum::<f64>()
        / (n * n);
    if (1.0 - pe).abs() < 1e-15 {
        return None;
    }
    Some((po - pe) / (1.0 - pe))
}

/// The two chance levels of a labelling.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Chance {
    /// Fraction of the most frequent class (what always answering it scores).
    pub majority: f64,
    /// `1 / k`, `k` the number of classes present.
    pub uniform: f64,
    pub n_classes: usize,
}

/// Chance levels of `labels`; None for no labels.
pub fn chance(labels: &[u8]) -> Result<Option<Chance>, DecoderError> {
    check_labels("chance level", labels)?;
    if labels.is_empty() {
        return Ok(None);
    }
    let mut per = [0usize; N_CLASSES];
    for &l in labels {
        per[l as usize] += 1;
    }
    let k = per.iter().filter(|&&c| c > 0).count();
    let top = per.iter().copied().max().unwrap_or(0);
    Ok(Some(Chance {
        majority: top as f64 / labels.len() as f64,
        uniform: 1.0 / k as f64,
        n_classes: k,
    }))
}

/// `(1 + #{s in null : s >= observed}) / (1 + null.len())`.
pub fn permutation_p_value(observed: f64, null: &[f64]) -> f64 {
    let at_least = null.iter().filter(|&&s| s >= observed).count();
    (1 + at_least) as f64 / (1 + null.len()) as f64
}

/// Per-fold accuracies of one decoder and their spread.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FoldAccuracies {
    pub per_fold: Vec<f64>,
    pub spread: Spread,
}

/// Every label-free diagnostic of one calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Diagnostics {
    /// Held-out trials per fold.
    pub fold_sizes: Vec<usize>,
    pub fc: FoldAccuracies,
    pub bp: FoldAccuracies,
    pub fused: FoldAccuracies,
    /// Confusion matrix of the fused decoder, rows true class, columns decoded class.
    pub confusion_fused: Confusion,
    /// Cohen's kappa of the fused decoder (None when undefined).
    pub kappa_fused: Option<f64>,
    pub chance: Chance,
}

/// The diagnostics of a decoding run of trials labelled `labels`.
pub fn diagnose(labels: &[u8], r: &DecodeResult) -> Result<Diagnostics, DecoderError> {
    let n = labels.len();
    if r.p_fc.len() != n || r.p_bp.len() != n || r.fold.len() != n {
        return Err(bad(
            "diagnostics",
            format!(
                "{n} labels, {} FC and {} BP posteriors, {} fold indices",
                r.p_fc.len(),
                r.p_bp.len(),
                r.fold.len()
            ),
        ));
    }
    let fused = fuse(&r.p_fc, &r.p_bp);
    let dec = |p: &[[f64; N_CLASSES]]| p.iter().map(argmax).collect::<Vec<u8>>();
    let (a_fc, a_bp, a_pp) = (dec(&r.p_fc), dec(&r.p_bp), dec(&fused));
    let folds = |a: &[u8]| -> Result<FoldAccuracies, DecoderError> {
        let per_fold = per_fold_accuracy(labels, a, &r.fold)?;
        let spread = spread(&per_fold).ok_or_else(|| bad("diagnostics", "no folds".into()))?;
        Ok(FoldAccuracies { per_fold, spread })
    };
    let confusion_fused = confusion_matrix(labels, &a_pp)?;
    let k = r.fold.iter().copied().max().map_or(0, |m| m + 1);
    let mut fold_sizes = vec![0; k];
    for &f in &r.fold {
        fold_sizes[f] += 1;
    }
    Ok(Diagnostics {
        fold_sizes,
        fc: folds(&a_fc)?,
        bp: folds(&a_bp)?,
        fused: folds(&a_pp)?,
        kappa_fused: cohen_kappa(&confusion_fused),
        confusion_fused,
        chance: chance(labels)?.ok_or_else(|| bad("diagnostics", "no trials".into()))?,
    })
}

/// The result of [`permutation_test`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PermutationTest {
    pub n_permutations: usize,
    /// The calibration seed the permutation streams derive from.
    pub seed: u64,
    /// Observed pooled out-of-fold accuracies.
    pub observed_fc: f64,
    pub observed_bp: f64,
    pub observed_fused: f64,
    /// Accuracies under the permuted labels, permutation order.
    pub null_fc: Vec<f64>,
    pub null_bp: Vec<f64>,
    pub null_fused: Vec<f64>,
    /// [`permutation_p_value`] of each decoder; `p_fused` is the headline.
    pub p_fc: f64,
    pub p_bp: f64,
    pub p_fused: f64,
}

/// The label-permutation test of a calibration of `trials` (see the module doc); `observed`
/// are the calibration's pooled `(fc, bp, fused)` accuracies.
pub fn permutation_test(
    trials: &Trials,
    cfg: &DecoderConfig,
    seed_: u64,
    observed: (f64, f64, f64),
    n: usize,
    threads: Threads,
) -> Result<PermutationTest, DecoderError> {
    cv::check_trials(trials)?;
    let (ffc, fbp) = fc_bp_features(trials, threads);
    for (name, f) in [("FC features", &ffc), ("BP features", &fbp)] {
        if !f.all_finite() {
            return Err(DecoderError::NonFinite { what: name.into() });
        }
    }
    type Scores = Result<(f64, f64, f64), DecoderError>;
    let scores = parallel::map_indexed(n, threads, |i| -> Scores {
        let mut rng = seed::rng(seed::derive_index(seed_, "permutation", i as u64));
        let mut y = trials.labels.clone();
        for j in (1..y.len()).rev() {
            let k = rng.random_range(0..=j);
            y.swap(j, k);
        }
        let wrap = |e: DecoderError| DecoderError::Lda(format!("permutation {i}: {e}"));
        let fold = cv::stratified_folds(&y, cfg.folds, seed_)?;
        let p_fc = cv::oof_posteriors(&ffc, &y, &fold, cfg.solver, Threads::ONE).map_err(wrap)?;
        let p_bp = cv::oof_posteriors(&fbp, &y, &fold, cfg.solver, Threads::ONE).map_err(wrap)?;
        let fused = fuse(&p_fc, &p_bp);
        Ok((
            accuracy(&p_fc, &y),
            accuracy(&p_bp, &y),
            accuracy(&fused, &y),
        ))
    });
    let (mut null_fc, mut null_bp, mut null_fused) = (
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
    );
    for s in scores {
        let (a, b, c) = s?;
        null_fc.push(a);
        null_bp.push(b);
        null_fused.push(c);
    }
    let (o_fc, o_bp, o_fu) = observed;
    Ok(PermutationTest {
        n_permutations: n,
        seed: seed_,
        observed_fc: o_fc,
        observed_bp: o_bp,
        observed_fused: o_fu,
        p_fc: permutation_p_value(o_fc, &null_fc),
        p_bp: permutation_p_value(o_bp, &null_bp),
        p_fused: permutation_p_value(o_fu, &null_fused),
        null_fc,
        null_bp,
        null_fused,
    })
}

/// Header of [`posteriors_csv`].
pub const CSV_HEADER: &str = "subject,trial,fold,label,a_fc,a_bp,a_pp,\
p_fc_0,p_fc_1,p_fc_2,p_fc_3,p_bp_0,p_bp_1,p_bp_2,p_bp_3,\
p_fused_0,p_fused_1,p_fused_2,p_fused_3";

/// The out-of-fold posteriors of one subject as CSV rows (no header; see [`CSV_HEADER`]), one
/// per trial in trial order; the probabilities in full `f64` precision (Rust's shortest
/// round-trip form, with an exponent below 1e-5: `1.2e-16`).
pub fn posteriors_csv(
    subject: u32,
    labels: &[u8],
    r: &DecodeResult,
) -> Result<String, DecoderError> {
    let n = labels.len();
    if r.p_fc.len() != n || r.p_bp.len() != n || r.fold.len() != n {
        return Err(bad(
            "posteriors CSV",
            format!("{n} labels, {} posteriors", r.p_fc.len()),
        ));
    }
    let fused = fuse(&r.p_fc, &r.p_bp);
    let mut out = String::new();
    for i in 0..n {
        let mut row = vec![
            subject.to_string(),
            i.to_string(),
            r.fold[i].to_string(),
            labels[i].to_string(),
            argmax(&r.p_fc[i]).to_string(),
            argmax(&r.p_bp[i]).to_string(),
            argmax(&fused[i]).to_string(),
        ];
        for p in [&r.p_fc[i], &r.p_bp[i], &fused[i]] {
            row.extend(p.iter().map(|v| format!("{v:?}")));
        }
        out.push_str(&row.join(","));
        out.push('\n');
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_of_hand_made_values() {
        let s = spread(&[0.5, 0.7, 0.6, 0.8]).unwrap();
        assert!((s.mean - 0.65).abs() < 1e-15);
        // Sample SD: sqrt(((-.15)^2 + .05^2 + (-.05)^2 + .15^2) / 3) = sqrt(0.05 / 3).
        assert!((s.sd - (0.05f64 / 3.0).sqrt()).abs() < 1e-15);
        assert_eq!((s.min, s.max), (0.5, 0.8));
        assert_eq!(spread(&[0.3]).unwrap().sd, 0.0);
        assert!(spread(&[]).is_none());
    }

    #[test]
    fn per_fold_accuracy_of_hand_made_folds() {
        let labels = [0, 1, 2, 3, 0, 1];
        let decoded = [0, 1, 0, 3, 1, 1];
        let fold = [0, 0, 1, 1, 2, 2];
        assert_eq!(
            per_fold_accuracy(&labels, &decoded, &fold).unwrap(),
            [1.0, 0.5, 0.5]
        );
        let e = per_fold_accuracy(&labels, &decoded, &[0, 0, 2, 2, 2, 2]).unwrap_err();
        assert!(e.to_string().contains("fold 1 holds no trial"), "{e}");
        assert!(per_fold_accuracy(&labels, &decoded[..5], &fold).is_err());
    }

    #[test]
    fn confusion_matrix_counts_true_by_decoded() {
        let m = confusion_matrix(&[0, 0, 1, 2, 3, 3, 3], &[0, 1, 1, 3, 3, 3, 2]).unwrap();
        assert_eq!(m, [[1, 1, 0, 0], [0, 1, 0, 0], [0, 0, 0, 1], [0, 0, 1, 2]]);
        assert_eq!(m.iter().flatten().sum::<usize>(), 7);
        assert!(confusion_matrix(&[0, 4], &[0, 1]).is_err());
        assert!(confusion_matrix(&[0, 1], &[0]).is_err());
    }

    #[test]
    fn kappa_of_hand_made_matrices() {
        // Perfect agreement: 1. Worked example: po = 0.7, pe = (0.5 * 0.6 + 0.5 * 0.4) = 0.5.
        let perfect = [[5, 0, 0, 0], [0, 5, 0, 0], [0; 4], [0; 4]];
        assert_eq!(cohen_kappa(&perfect), Some(1.0));
        let m = [[4, 1, 0, 0], [2, 3, 0, 0], [0; 4], [0; 4]];
        // rows 5, 5; cols 6, 4: pe = (30 + 20) / 100 = 0.5; po = 0.7; kappa = 0.4.
        assert!((cohen_kappa(&m).unwrap() - 0.4).abs() < 1e-15);
        // Systematic disagreement: negative.
        let anti = [[0, 5, 0, 0], [5, 0, 0, 0], [0; 4], [0; 4]];
        assert_eq!(cohen_kappa(&anti), Some(-1.0));
        // One class everywhere: undefined, and so is no trial.
        assert_eq!(cohen_kappa(&[[7, 0, 0, 0], [0; 4], [0; 4], [0; 4]]), None);
        assert_eq!(cohen_kappa(&[[0; 4]; 4]), None);
    }

    #[test]
    fn chance_levels() {
        let c = chance(&[0, 0, 0, 1, 2, 3]).unwrap().unwrap();
        assert_eq!((c.majority, c.uniform, c.n_classes), (0.5, 0.25, 4));
        let c = chance(&[1, 3, 3]).unwrap().unwrap();
        assert_eq!((c.uniform, c.n_classes), (0.5, 2));
        assert!((c.majority - 2.0 / 3.0).abs() < 1e-15);
        assert_eq!(chance(&[]).unwrap(), None);
        assert!(chance(&[9]).is_err());
    }

    #[test]
    fn p_value_formula() {
        assert_eq!(permutation_p_value(0.6, &[0.2, 0.3, 0.6, 0.7]), 3.0 / 5.0);
        assert_eq!(permutation_p_value(0.9, &[0.2; 99]), 0.01);
        assert_eq!(permutation_p_value(0.1, &[0.2; 9]), 1.0);
        assert_eq!(permutation_p_value(0.5, &[]), 1.0);
    }

    fn python() -> Option<std::path::PathBuf> {
        copilot_testkit::cross_check_python("scikit-learn cross-check of kappa")
    }

    #[test]
    fn confusion_and_kappa_match_scikit_learn() {
        let Some(py) = python() else { return };
        let mut r = seed::rng(11);
        let mut cases: Vec<(Vec<u8>, Vec<u8>)> = Vec::new();
        for n in [5usize, 40, 333] {
            let y: Vec<u8> = (0..n).map(|_| r.random_range(0..4u8)).collect();
            // Agreement of about 60 %, the rest uniform.
            let d: Vec<u8> = y
                .iter()
                .map(|&l| {
                    if r.random::<f64>() < 0.6 {
                        l
                    } else {
                        r.random_range(0..4u8)
                    }
                })
                .collect();
            cases.push((y, d));
        }
        // Two classes only, and a decoder that never uses one of the true classes.
        cases.push((vec![0, 0, 1, 1, 1, 0], vec![0, 1, 1, 1, 0, 0]));
        cases.push((vec![0, 1, 2, 3, 0, 1, 2, 3], vec![0, 0, 2, 2, 0, 0, 2, 3]));
        let input = serde_json::to_string(&cases).unwrap();
        let script = r#"
import json, sys
from sklearn.metrics import confusion_matrix, cohen_kappa_score
out = []
for y, d in json.load(sys.stdin):
    out.append({"m": confusion_matrix(y, d, labels=[0, 1, 2, 3]).tolist(),
                "k": float(cohen_kappa_score(y, d, labels=[0, 1, 2, 3]))})
print(json.dumps(out))
"#;
        let stdout = copilot_testkit::run_script(&py, script, &input);
        let theirs: Vec<serde_json::Value> = serde_json::from_slice(&stdout).unwrap();
        assert_eq!(theirs.len(), cases.len());
        for ((y, d), t) in cases.iter().zip(&theirs) {
            let m = confusion_matrix(y, d).unwrap();
            let tm: Vec<Vec<usize>> = serde_json::from_value(t["m"].clone()).unwrap();
            for c in 0..4 {
                assert_eq!(m[c].to_vec(), tm[c], "{y:?} {d:?}");
            }
            let k = cohen_kappa(&m).unwrap();
            let tk = t["k"].as_f64().unwrap();
            assert!(
                (k - tk).abs() < 1e-12,
                "{y:?} {d:?}: ours {k}, scikit-learn {tk}"
            );
        }
    }
}
