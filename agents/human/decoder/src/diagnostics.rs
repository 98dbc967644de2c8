//! What a researcher needs to judge a calibration (issues 18 and 28): per-fold accuracies and
//! their spread, the confusion matrix, the chance levels, Cohen's kappa, per-class and balanced
//! accuracy, the information transfer rate, a label-permutation test, and the out-of-fold
//! posteriors as CSV.
//!
//! # Per-class accuracy, balanced accuracy, ITR
//!
//! The accuracy of class `c` is its recall: the fraction of its trials decoded as `c` (none for
//! a class with no trial). Balanced accuracy is the mean of the per-class accuracies over the
//! classes that have trials (scikit-learn's `balanced_accuracy_score`, `adjusted=False`): a
//! decoder that always answers the majority class scores `1 / k` however unbalanced the
//! classes are. Both are pooled over every out-of-fold trial, like the accuracy.
//!
//! The information transfer rate is Wolpaw's (Wolpaw et al. 2002):
//! `B = log2 N + P log2 P + (1 - P) log2((1 - P) / (N - 1))` bits per trial, `N` the number of
//! classes with trials and `P` the pooled accuracy; `B = log2 N` at `P = 1`, and `B = 0` at and
//! below chance (`P <= 1 / N`: the formula rises again below chance, but a decoder that is
//! wrong more often than chance transfers nothing a user can use). Bits per minute are
//! `B * 60 / T` with `T` the trial duration the caller gives; `copilot calibrate` gives the
//! decoding window (`n_samples / fs`), which leaves out the cue and the rest between trials,
//! so its bits per minute are an upper bound on what a user reaches at that accuracy.
//! The formula assumes every class equally likely and every error equally likely.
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
//! `p = (1 + #{permuted >= observed}) / (1 + n)`. When no permuted score reaches the observed
//! one, `p` is at its floor `1 / (n + 1)` and says only `p <= 1 / (n + 1)`
//! ([`PermutationTest::p_fused_is_floor`], [`p_label`]).
//!
//! With leave-one-run-out folds the labels are shuffled within each run and the folds stay the
//! runs (scikit-learn's `permutation_test_score` with `groups`): the null keeps what a run
//! alone tells (EEGMMIDB's runs hold two of the four classes each), so the test asks whether
//! the decoder knows more than the run a trial came from.
//!
//! Permutations run on the [`Threads`] given,
//! one permutation per task, each with one thread inside: the scores are the same for any
//! thread count.

use crate::cv::{self, accuracy, argmax, fuse, DecodeResult, DecoderConfig};
use crate::error::DecoderError;
use crate::features::fc_bp_features;
use crate::parallel::{self, Threads};
use crate::{TrialOrigin, Trials, N_CLASSES};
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

/// Whether [`permutation_p_value`] sits at its floor `1 / (1 + null.len())`: no permuted score
/// reached the observed one, so the test only says `p <= 1 / (n + 1)`, a bound that more
/// permutations would lower.
pub fn p_is_floor(observed: f64, null: &[f64]) -> bool {
    null.iter().all(|&s| s < observed)
}

/// A p-value as a reader should see it: `p = 0.0495`, or at its floor
/// `p <= 0.0099 (floor, 100 permutations)`.
pub fn p_label(p: f64, is_floor: bool, n_permutations: usize) -> String {
    if is_floor {
        format!("p <= {p:.4} (floor, {n_permutations} permutations)")
    } else {
        format!("p = {p:.4}")
    }
}

/// The accuracy of each class (its recall, `m[c][c] / row c`), `None` for a class with no trial.
pub fn accuracy_per_class(m: &Confusion) -> [Option<f64>; N_CLASSES] {
    let mut out = [None; N_CLASSES];
    for (c, row) in m.iter().enumerate() {
        let n: usize = row.iter().sum();
        if n > 0 {
            out[c] = Some(row[c] as f64 / n as f64);
        }
    }
    out
}

/// The mean of [`accuracy_per_class`] over the classes with trials; `None` for no trial.
pub fn balanced_accuracy(m: &Confusion) -> Option<f64> {
    let present: Vec<f64> = accuracy_per_class(m).into_iter().flatten().collect();
    if present.is_empty() {
        return None;
    }
    Some(present.iter().sum::<f64>() / present.len() as f64)
}

/// Wolpaw's bits per trial at accuracy `p` with `n_classes` classes (see the module doc);
/// `None` for fewer than 2 classes or `p` outside `[0, 1]`.
pub fn wolpaw_bits(p: f64, n_classes: usize) -> Option<f64> {
    if n_classes < 2 || !(0.0..=1.0).contains(&p) {
        return None;
    }
    let n = n_classes as f64;
    if p <= 1.0 / n {
        return Some(0.0);
    }
    let mut b = n.log2() + p * p.log2();
    if p < 1.0 {
        b += (1.0 - p) * ((1.0 - p) / (n - 1.0)).log2();
    }
    Some(b)
}

/// Wolpaw's information transfer rate of one decoder.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Itr {
    pub bits_per_trial: f64,
    pub bits_per_min: f64,
}

/// [`wolpaw_bits`] and its rate for trials of `trial_s` seconds; `None` when the bits are
/// undefined or `trial_s` is not a positive duration.
pub fn itr(p: f64, n_classes: usize, trial_s: f64) -> Option<Itr> {
    let bits = wolpaw_bits(p, n_classes)?;
    if !(trial_s.is_finite() && trial_s > 0.0) {
        return None;
    }
    Some(Itr {
        bits_per_trial: bits,
        bits_per_min: bits * 60.0 / trial_s,
    })
}

/// The class-aware scores of one decoder, pooled over every out-of-fold trial.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ClassScores {
    /// Per class (label order) the fraction of its trials decoded right; `None`: no trial.
    pub accuracy_per_class: [Option<f64>; N_CLASSES],
    pub balanced_accuracy: f64,
    /// `None` with fewer than 2 classes.
    pub itr: Option<Itr>,
}

fn class_scores(
    labels: &[u8],
    decoded: &[u8],
    n_classes: usize,
    trial_s: f64,
) -> Result<ClassScores, DecoderError> {
    let m = confusion_matrix(labels, decoded)?;
    let n = labels.len().max(1) as f64;
    let hits = labels.iter().zip(decoded).filter(|(l, d)| l == d).count();
    Ok(ClassScores {
        accuracy_per_class: accuracy_per_class(&m),
        balanced_accuracy: balanced_accuracy(&m)
            .ok_or_else(|| bad("balanced accuracy", "no trials".into()))?,
        itr: itr(hits as f64 / n, n_classes, trial_s),
    })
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
    /// Per-class accuracy, balanced accuracy and ITR of each decoder.
    pub scores_fc: ClassScores,
    pub scores_bp: ClassScores,
    pub scores_fused: ClassScores,
    /// The trial duration the ITR's bits per minute use, seconds.
    pub trial_s: f64,
}

/// The diagnostics of a decoding run of trials labelled `labels`, each `trial_s` seconds long
/// for the ITR (see the module doc).
pub fn diagnose(
    labels: &[u8],
    r: &DecodeResult,
    trial_s: f64,
) -> Result<Diagnostics, DecoderError> {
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
    let chance = chance(labels)?.ok_or_else(|| bad("diagnostics", "no trials".into()))?;
    let scores = |a: &[u8]| class_scores(labels, a, chance.n_classes, trial_s);
    Ok(Diagnostics {
        fold_sizes,
        fc: folds(&a_fc)?,
        bp: folds(&a_bp)?,
        fused: folds(&a_pp)?,
        kappa_fused: cohen_kappa(&confusion_fused),
        confusion_fused,
        chance,
        scores_fc: scores(&a_fc)?,
        scores_bp: scores(&a_bp)?,
        scores_fused: scores(&a_pp)?,
        trial_s,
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
    /// The smallest p the test can give, `1 / (n + 1)`.
    pub p_floor: f64,
    /// [`p_is_floor`] of each decoder: its p is only the bound `p <= p_floor`.
    pub p_fc_is_floor: bool,
    pub p_bp_is_floor: bool,
    pub p_fused_is_floor: bool,
}

/// The label-permutation test of a calibration of `trials` (see the module doc); `observed`
/// are the calibration's pooled `(fc, bp, fused)` accuracies; `runs`: each trial's run when the
/// calibration's folds are leave-one-run-out, `None` for stratified folds.
pub fn permutation_test(
    trials: &Trials,
    cfg: &DecoderConfig,
    seed_: u64,
    observed: (f64, f64, f64),
    n: usize,
    runs: Option<&[u32]>,
    threads: Threads,
) -> Result<PermutationTest, DecoderError> {
    cv::check_trials(trials)?;
    // Leave-one-run-out: the folds are the runs, the same for every permutation; the trial
    // indices of each run are what a permutation shuffles among.
    let grouped = match runs {
        Some(r) => {
            let fold = cv::grouped_folds(&trials.labels, r)?;
            let k = fold.iter().copied().max().map_or(0, |m| m + 1);
            let members: Vec<Vec<usize>> = (0..k)
                .map(|g| (0..fold.len()).filter(|&i| fold[i] == g).collect())
                .collect();
            Some((fold, members))
        }
        None => None,
    };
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
        let wrap = |e: DecoderError| DecoderError::Lda(format!("permutation {i}: {e}"));
        let fold = match &grouped {
            None => {
                for j in (1..y.len()).rev() {
                    let k = rng.random_range(0..=j);
                    y.swap(j, k);
                }
                cv::stratified_folds(&y, cfg.folds, seed_)?
            }
            Some((fold, members)) => {
                // Fisher-Yates within each run, runs in ascending order, one stream.
                for m in members {
                    for j in (1..m.len()).rev() {
                        let k = rng.random_range(0..=j);
                        y.swap(m[j], m[k]);
                    }
                }
                fold.clone()
            }
        };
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
        p_floor: 1.0 / (n as f64 + 1.0),
        p_fc_is_floor: p_is_floor(o_fc, &null_fc),
        p_bp_is_floor: p_is_floor(o_bp, &null_bp),
        p_fused_is_floor: p_is_floor(o_fu, &null_fused),
        null_fc,
        null_bp,
        null_fused,
    })
}

/// One subject's trials as the posteriors CSV names them.
#[derive(Debug, Clone, Copy)]
pub struct CsvTrials<'a> {
    pub subject: u32,
    pub labels: &'a [u8],
    /// The `N_CLASSES` class names, in label order.
    pub class_names: &'a [String],
    /// Each trial's run and cue onset; `None` (the synthetic generator): those cells are empty.
    pub origins: Option<&'a [TrialOrigin]>,
}

/// A class name as part of a column name: lower case, every run of other characters than
/// ASCII letters and digits one `_` ("left fist" -> `left_fist`).
pub fn column_slug(name: &str) -> String {
    let mut out = String::new();
    for ch in name.chars() {
        if ch.is_ascii_alphanumeric() {
            out.push(ch.to_ascii_lowercase());
        } else if !out.ends_with('_') {
            out.push('_');
        }
    }
    out.trim_matches('_').to_string()
}

/// A CSV cell (RFC 4180): quoted, inner quotes doubled, when it holds a comma, a quote or a
/// line break.
fn cell(v: &str) -> String {
    if v.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", v.replace('"', "\"\""))
    } else {
        v.to_string()
    }
}

/// The header of [`posteriors_csv`] for these class names (the schema is in docs/DESIGN.md,
/// "The posteriors CSV").
pub fn csv_header(class_names: &[String]) -> String {
    let mut cols: Vec<String> = [
        "subject",
        "trial",
        "run",
        "onset_sample",
        "onset_s",
        "fold",
        "true_class",
        "decoded_fc",
        "decoded_bp",
        "decoded_fused",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    for d in ["fc", "bp", "fused"] {
        cols.extend(
            class_names
                .iter()
                .map(|n| cell(&format!("p_{d}_{}", column_slug(n)))),
        );
    }
    cols.join(",")
}

/// The out-of-fold posteriors of one subject as CSV rows (no header; see [`csv_header`]), one
/// per trial in trial order; the probabilities in full `f64` precision (Rust's shortest
/// round-trip form, with an exponent below 1e-5: `1.2e-16`).
pub fn posteriors_csv(t: &CsvTrials<'_>, r: &DecodeResult) -> Result<String, DecoderError> {
    let n = t.labels.len();
    if r.p_fc.len() != n || r.p_bp.len() != n || r.fold.len() != n {
        return Err(bad(
            "posteriors CSV",
            format!("{n} labels, {} posteriors", r.p_fc.len()),
        ));
    }
    if t.class_names.len() != N_CLASSES {
        return Err(bad(
            "posteriors CSV",
            format!(
                "{} class names for {N_CLASSES} classes",
                t.class_names.len()
            ),
        ));
    }
    if let Some(o) = t.origins.filter(|o| o.len() != n) {
        return Err(bad(
            "posteriors CSV",
            format!("{n} labels but {} trial origins", o.len()),
        ));
    }
    check_labels("posteriors CSV", t.labels)?;
    let name = |c: u8| cell(&t.class_names[c as usize]);
    let fused = fuse(&r.p_fc, &r.p_bp);
    let mut out = String::new();
    for i in 0..n {
        let (run, onset_sample, onset_s) = match t.origins {
            Some(o) => (
                o[i].run.to_string(),
                o[i].onset_sample.to_string(),
                format!("{:?}", o[i].onset_s),
            ),
            None => Default::default(),
        };
        let mut row = vec![
            t.subject.to_string(),
            i.to_string(),
            run,
            onset_sample,
            onset_s,
            r.fold[i].to_string(),
            name(t.labels[i]),
            name(argmax(&r.p_fc[i])),
            name(argmax(&r.p_bp[i])),
            name(argmax(&fused[i])),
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

    #[test]
    fn per_class_and_balanced_accuracy_of_a_hand_made_matrix() {
        // Unbalanced: class 0 has 8 trials (6 right), class 1 has 2 (1 right), class 2 none,
        // class 3 has 10 (5 right). Accuracy 12/20 = 0.6; per class 0.75, 0.5, -, 0.5;
        // balanced (0.75 + 0.5 + 0.5) / 3.
        let m = [[6, 1, 0, 1], [1, 1, 0, 0], [0; 4], [2, 0, 3, 5]];
        assert_eq!(
            accuracy_per_class(&m),
            [Some(0.75), Some(0.5), None, Some(0.5)]
        );
        assert!((balanced_accuracy(&m).unwrap() - 1.75 / 3.0).abs() < 1e-15);
        // Always the majority class: accuracy 0.8 but balanced 1/2.
        let majority = [[8, 0, 0, 0], [2, 0, 0, 0], [0; 4], [0; 4]];
        assert_eq!(balanced_accuracy(&majority), Some(0.5));
        assert_eq!(balanced_accuracy(&[[0; 4]; 4]), None);
    }

    #[test]
    fn wolpaw_itr_of_hand_computed_values() {
        // B = log2 N + P log2 P + (1 - P) log2((1 - P) / (N - 1)), by hand (Python's math.log2):
        // N 4, P 0.7: 2 - 0.360201 - 0.996578; N 2, P 0.9: 1 - 0.136803 - 0.332193.
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
        assert!(close(wolpaw_bits(0.7, 4).unwrap(), 0.6432203505529605));
        assert!(close(wolpaw_bits(0.9, 2).unwrap(), 0.5310044064107189));
        assert!(close(wolpaw_bits(0.5, 3).unwrap(), 0.08496250072115608));
        assert_eq!(wolpaw_bits(1.0, 4), Some(2.0));
        // At and below chance: nothing transferred.
        assert_eq!(wolpaw_bits(0.25, 4), Some(0.0));
        assert_eq!(wolpaw_bits(0.1, 4), Some(0.0));
        assert_eq!(wolpaw_bits(0.9, 1), None);
        assert_eq!(wolpaw_bits(1.2, 4), None);
        // Bits per minute: 60 / T trials a minute; 4 s trials are 15 a minute.
        let i = itr(0.7, 4, 4.0).unwrap();
        assert!(close(i.bits_per_min, 0.6432203505529605 * 15.0));
        assert_eq!(itr(0.7, 4, 0.0), None);
    }

    #[test]
    fn the_p_floor_is_labelled_as_a_bound() {
        let null = [0.3; 100];
        assert!(p_is_floor(0.5, &null));
        assert!(!p_is_floor(0.3, &null));
        let p = permutation_p_value(0.5, &null);
        assert_eq!(
            p_label(p, true, 100),
            "p <= 0.0099 (floor, 100 permutations)"
        );
        assert_eq!(p_label(0.0495, false, 100), "p = 0.0495");
    }

    #[test]
    fn csv_header_names_the_classes_and_quotes_what_needs_it() {
        let names: Vec<String> = ["left fist", "right fist", "both fists", "both feet"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let h = csv_header(&names);
        assert!(h.starts_with(
            "subject,trial,run,onset_sample,onset_s,fold,true_class,decoded_fc,decoded_bp,decoded_fused,p_fc_left_fist,"
        ), "{h}");
        assert!(h.ends_with("p_fused_both_fists,p_fused_both_feet"), "{h}");
        assert_eq!(h.split(',').count(), 10 + 3 * N_CLASSES);
        assert_eq!(column_slug("  Left-Hand (L) "), "left_hand_l");
        assert_eq!(cell("a,b"), "\"a,b\"");
        assert_eq!(cell("say \"x\""), "\"say \"\"x\"\"\"");
    }

    fn python() -> Option<std::path::PathBuf> {
        copilot_testkit::cross_check_python(
            "scikit-learn cross-check of kappa and balanced accuracy",
        )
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
        // Unbalanced, and a decoded class (3) no trial has: balanced accuracy skips it.
        cases.push((vec![0, 0, 0, 0, 0, 1, 1, 2], vec![0, 0, 0, 3, 1, 1, 0, 2]));
        let input = serde_json::to_string(&cases).unwrap();
        let script = r#"
import json, sys
from sklearn.metrics import balanced_accuracy_score, confusion_matrix, cohen_kappa_score
out = []
for y, d in json.load(sys.stdin):
    out.append({"m": confusion_matrix(y, d, labels=[0, 1, 2, 3]).tolist(),
                "k": float(cohen_kappa_score(y, d, labels=[0, 1, 2, 3])),
                "b": float(balanced_accuracy_score(y, d))})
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
            let b = balanced_accuracy(&m).unwrap();
            let tb = t["b"].as_f64().unwrap();
            assert!(
                (b - tb).abs() < 1e-12,
                "{y:?} {d:?}: balanced ours {b}, scikit-learn {tb}"
            );
        }
    }
}
