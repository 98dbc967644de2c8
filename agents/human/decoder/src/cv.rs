//! Stratified k-fold or leave-one-run-out cross-validation and the out-of-fold posteriors of
//! the two decoders.
//!
//! # Fold assignment
//!
//! [`CvScheme::Stratified`], [`stratified_folds`]: for each class in ascending label order,
//! that class's trial indices (ascending) are shuffled with a Fisher-Yates pass driven by the
//! ChaCha8 stream `seed::derive(seed, "cv-folds")` (one stream shared by all classes, consumed
//! in class order), then dealt round-robin into folds `0, 1, ..., k-1, 0, ...`; the dealing
//! position carries over from one class to the next. Every fold so holds `floor(n_c/k)` or `ceil(n_c/k)` trials of
//! each class `c`, and fold sizes differ by at most one. A class with fewer trials than folds
//! is an error ([`DecoderError::TooFewTrials`]).
//!
//! [`CvScheme::LeaveOneRunOut`], [`grouped_folds`]: one fold per recording run (each trial's
//! [`crate::TrialOrigin::run`]); fold `k` holds every trial of the `k`-th run in ascending run
//! number. No trial of a run is ever trained on when that run is tested, so what the decoder
//! learns of a run's own drift (electrode impedance, fatigue, the run's class set) cannot
//! inflate its accuracy. No randomness: the same runs give the same folds, whatever the seed.
//! Fewer than 2 runs ([`DecoderError::TooFewRuns`]), or a class recorded in one run only (its
//! fold would train without it), is an error.
//!
//! # Pipeline
//!
//! [`decode`]: FC and BP features ([`crate::features`]), each globally standardised (LDA is
//! affine-equivariant, so this changes nothing but the rounding), then for every fold an LDA
//! fitted on the other folds gives the posteriors of the held-out trials. Fused posterior =
//! mean of the two; `a_fc`, `a_bp`, `a_pp` are the argmaxes.

use crate::error::DecoderError;
use crate::features::{fc_bp_features, Features};
use crate::lda::{self, ClassMeans, LdaError, LinearModel, Solver};
use crate::model::{DecoderModels, FeatureModels, StoredLda};
use crate::parallel::{self, Threads};
use crate::scale::Standardiser;
use crate::{Trials, N_CLASSES};
use copilot_protocol::seed;
use nalgebra::{DMatrix, DVector};
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// How the human agent's decoders are trained and evaluated.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DecoderConfig {
    /// LDA solver (default [`Solver::Svd`], see [`crate::lda`] for why).
    pub solver: Solver,
    /// Number of cross-validation folds (the paper: 10).
    pub folds: usize,
}

impl Default for DecoderConfig {
    fn default() -> Self {
        DecoderConfig {
            solver: Solver::Svd,
            folds: 10,
        }
    }
}

/// How the trials are split into cross-validation folds (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum CvScheme {
    /// `DecoderConfig::folds` folds stratified by class, seeded.
    Stratified,
    /// One fold per recording run.
    LeaveOneRunOut,
}

impl CvScheme {
    /// The name `copilot calibrate --cv` takes and its JSON writes.
    pub fn name(self) -> &'static str {
        match self {
            CvScheme::Stratified => "stratified",
            CvScheme::LeaveOneRunOut => "grouped",
        }
    }
}

/// Leave-one-run-out fold index per trial, `runs[i]` the run of trial `i` (see the module doc).
pub fn grouped_folds(labels: &[u8], runs: &[u32]) -> Result<Vec<usize>, DecoderError> {
    if runs.len() != labels.len() {
        return Err(DecoderError::BadTrials {
            what: "leave-one-run-out folds".into(),
            detail: format!("{} labels but {} runs", labels.len(), runs.len()),
        });
    }
    let mut distinct: Vec<u32> = runs.to_vec();
    distinct.sort_unstable();
    distinct.dedup();
    if distinct.len() < 2 {
        return Err(DecoderError::TooFewRuns {
            detail: match distinct.first() {
                Some(r) => format!("all {} trials come from run {r}", labels.len()),
                None => "there is no trial".into(),
            },
        });
    }
    let mut classes: Vec<u8> = labels.to_vec();
    classes.sort_unstable();
    classes.dedup();
    for c in classes {
        let mut of_class: Vec<u32> = (0..labels.len())
            .filter(|&i| labels[i] == c)
            .map(|i| runs[i])
            .collect();
        of_class.sort_unstable();
        of_class.dedup();
        if let [only] = of_class[..] {
            return Err(DecoderError::BadTrials {
                what: "leave-one-run-out folds".into(),
                detail: format!(
                    "class {c} is recorded in run {only} only: the fold that tests run {only} \
                     would train without it; use stratified folds"
                ),
            });
        }
    }
    // `distinct` is sorted and holds every run: the search always finds it.
    Ok(runs
        .iter()
        .map(|r| distinct.binary_search(r).unwrap_or(0))
        .collect())
}

/// Fold index per trial (see the module doc).
pub fn stratified_folds(labels: &[u8], k: usize, seed_: u64) -> Result<Vec<usize>, DecoderError> {
    if k < 2 {
        return Err(DecoderError::Config(format!(
            "{k} folds: cross-validation needs at least 2"
        )));
    }
    let mut classes: Vec<u8> = labels.to_vec();
    classes.sort_unstable();
    classes.dedup();
    let mut rng = seed::stream(seed_, "cv-folds");
    let mut fold = vec![0usize; labels.len()];
    let mut pos = 0usize;
    for &c in &classes {
        let mut idx: Vec<usize> = (0..labels.len()).filter(|&i| labels[i] == c).collect();
        if idx.len() < k {
            return Err(DecoderError::TooFewTrials {
                what: "cross-validation".into(),
                class: c,
                count: idx.len(),
                folds: k,
            });
        }
        for i in (1..idx.len()).rev() {
            let j = rng.random_range(0..=i);
            idx.swap(i, j);
        }
        for i in idx {
            fold[i] = pos % k;
            pos += 1;
        }
    }
    Ok(fold)
}

/// Out-of-fold posteriors, `n_trials x N_CLASSES` row-major, columns indexed by class label
/// (classes absent from the data get probability 0).
pub fn oof_posteriors(
    f: &Features,
    labels: &[u8],
    fold: &[usize],
    solver: Solver,
    threads: Threads,
) -> Result<Vec<[f64; N_CLASSES]>, DecoderError> {
    Ok(oof_fit(f, labels, fold, solver, threads)?.posteriors)
}

/// What one feature set's cross-validation produces: the out-of-fold posteriors and the
/// models that made them (the z-score and one LDA per fold), which the online decoder reuses.
#[derive(Debug, Clone)]
pub struct OofFit {
    pub posteriors: Vec<[f64; N_CLASSES]>,
    pub scale: Standardiser,
    /// Per fold, the LDA fitted on the other folds (`None` for a fold with no trial).
    pub folds: Vec<Option<LinearModel>>,
}

/// [`oof_posteriors`] with the models kept.
pub fn oof_fit(
    f: &Features,
    labels: &[u8],
    fold: &[usize],
    solver: Solver,
    threads: Threads,
) -> Result<OofFit, DecoderError> {
    if f.n_rows != labels.len() || fold.len() != labels.len() {
        return Err(DecoderError::BadTrials {
            what: "cross-validation".into(),
            detail: format!(
                "{} feature rows, {} labels, {} fold indices",
                f.n_rows,
                labels.len(),
                fold.len()
            ),
        });
    }
    if let Some(&l) = labels.iter().find(|&&l| l as usize >= N_CLASSES) {
        return Err(DecoderError::BadTrials {
            what: "cross-validation".into(),
            detail: format!("class label {l} outside 0..{N_CLASSES}"),
        });
    }
    let (z, scale) = standardise(f);
    let k_folds = fold.iter().copied().max().map_or(0, |m| m + 1);
    let mut out = vec![[0.0; N_CLASSES]; labels.len()];
    let min_train = (0..k_folds)
        .map(|k| fold.iter().filter(|&&g| g != k).count())
        .min()
        .unwrap_or(0);
    let gram_path = solver == Solver::Svd && f.n_cols < min_train;
    let grams = if gram_path {
        Some(FoldGrams::new(&z, labels, fold, k_folds, threads))
    } else {
        None
    };
    // One LDA per fold, each on its own thread; the held-out posteriors are written in fold
    // order afterwards, so the result does not depend on which thread ran which fold.
    type Held = Result<Option<(LinearModel, Vec<(usize, [f64; N_CLASSES])>)>, DecoderError>;
    let per_fold = parallel::map_indexed(k_folds, threads, |k| -> Held {
        let test: Vec<usize> = (0..labels.len()).filter(|&i| fold[i] == k).collect();
        if test.is_empty() {
            return Ok(None);
        }
        let model = match &grams {
            Some(g) => g.svd_model(k),
            None => {
                let train: Vec<usize> = (0..labels.len()).filter(|&i| fold[i] != k).collect();
                let x = z.select_rows(&train);
                let y: Vec<u8> = train.iter().map(|&i| labels[i]).collect();
                lda::fit(&x, &y, solver)
            }
        }
        .map_err(|e| DecoderError::Lda(format!("fold {k}: {e}")))?;
        let mut row = vec![0.0; z.ncols()];
        let held = test
            .into_iter()
            .map(|i| {
                for (dst, &v) in row.iter_mut().zip(z.row(i).iter()) {
                    *dst = v;
                }
                let mut p = [0.0; N_CLASSES];
                write_posterior(&model, &row, &mut p);
                (i, p)
            })
            .collect::<Vec<_>>();
        Ok(Some((model, held)))
    });
    let mut folds = Vec::with_capacity(k_folds);
    for r in per_fold {
        match r? {
            Some((model, rows)) => {
                for (i, p) in rows {
                    out[i] = p;
                }
                folds.push(Some(model));
            }
            None => folds.push(None),
        }
    }
    Ok(OofFit {
        posteriors: out,
        scale,
        folds,
    })
}

/// The posterior of one standardised feature row under `model`, columns indexed by class
/// label: the arithmetic of [`oof_fit`]'s held-out rows, so an online decode of a calibration
/// trial gives its out-of-fold posterior bit for bit.
pub fn posterior(model: &LinearModel, row: &[f64]) -> [f64; N_CLASSES] {
    let mut p = [0.0; N_CLASSES];
    write_posterior(model, row, &mut p);
    p
}

fn write_posterior(model: &LinearModel, row: &[f64], out: &mut [f64; N_CLASSES]) {
    let p = model.predict_proba(row);
    for (c, &lab) in model.classes.iter().enumerate() {
        out[lab as usize] = p[c];
    }
}

/// Column-wise z-score with the mean and population std of all rows (constant columns are
/// only centred), and the statistics used.
fn standardise(f: &Features) -> (DMatrix<f64>, Standardiser) {
    let (n, d) = (f.n_rows, f.n_cols);
    let mut z = DMatrix::from_row_slice(n, d, &f.data);
    let mut scale = Standardiser {
        mean: vec![0.0; d],
        sd: vec![0.0; d],
    };
    for j in 0..d {
        let mut col = z.column_mut(j);
        let mean = col.sum() / n as f64;
        col.add_scalar_mut(-mean);
        let sd = (col.norm_squared() / n as f64).sqrt();
        scale.mean[j] = mean;
        if sd > 0.0 && sd.is_finite() {
            col /= sd;
            scale.sd[j] = sd;
        }
    }
    (z, scale)
}

/// Per-fold sufficient statistics: the uncentred Gram matrix and the class sums of each fold,
/// so the within-class scatter of a training set is the total minus one fold's share.
struct FoldGrams {
    total_gram: DMatrix<f64>,
    gram: Vec<DMatrix<f64>>,
    /// `[fold][class] -> (count, sum)`.
    sums: Vec<Vec<(usize, DVector<f64>)>>,
    classes: Vec<u8>,
}

impl FoldGrams {
    fn new(
        z: &DMatrix<f64>,
        labels: &[u8],
        fold: &[usize],
        k_folds: usize,
        threads: Threads,
    ) -> FoldGrams {
        let d = z.ncols();
        let mut classes: Vec<u8> = labels.to_vec();
        classes.sort_unstable();
        classes.dedup();
        let per_fold = parallel::map_indexed(k_folds, threads, |k| {
            let rows: Vec<usize> = (0..labels.len()).filter(|&i| fold[i] == k).collect();
            let zf = z.select_rows(&rows);
            let g = zf.transpose() * &zf;
            let per_class: Vec<(usize, DVector<f64>)> = classes
                .iter()
                .map(|&c| {
                    let mut s = DVector::zeros(d);
                    let mut cnt = 0;
                    for (r, &i) in rows.iter().enumerate() {
                        if labels[i] == c {
                            s += zf.row(r).transpose();
                            cnt += 1;
                        }
                    }
                    (cnt, s)
                })
                .collect();
            (g, per_class)
        });
        let mut gram = Vec::with_capacity(k_folds);
        let mut sums = Vec::with_capacity(k_folds);
        // Summed in fold order whatever the thread count: the same bits.
        let mut total_gram = DMatrix::zeros(d, d);
        for (g, per_class) in per_fold {
            total_gram += &g;
            gram.push(g);
            sums.push(per_class);
        }
        FoldGrams {
            total_gram,
            gram,
            sums,
            classes,
        }
    }

    fn svd_model(&self, k: usize) -> Result<LinearModel, LdaError> {
        let d = self.total_gram.nrows();
        let n_cls = self.classes.len();
        let mut counts = vec![0usize; n_cls];
        let mut means = DMatrix::zeros(n_cls, d);
        let mut scatter = &self.total_gram - &self.gram[k];
        // Within-class scatter = Gram - sum_c s_c s_c^T / n_c, as one rank-K GEMM update
        // (W^T W with rows s_c / sqrt(n_c)) instead of K allocated outer products.
        let mut w = DMatrix::<f64>::zeros(n_cls, d);
        for c in 0..n_cls {
            let mut s = DVector::<f64>::zeros(d);
            let mut cnt = 0;
            for (f, per) in self.sums.iter().enumerate() {
                if f != k {
                    s += &per[c].1;
                    cnt += per[c].0;
                }
            }
            if cnt < 2 {
                return Err(LdaError::TooFewTrials {
                    class: self.classes[c],
                    trials: cnt,
                });
            }
            counts[c] = cnt;
            let m = &s / cnt as f64;
            means.set_row(c, &m.transpose());
            let r = 1.0 / (cnt as f64).sqrt();
            for j in 0..d {
                w[(c, j)] = s[j] * r;
            }
        }
        let wt = w.transpose();
        scatter.gemm(-1.0, &wt, &w, 1.0);
        // Exactly symmetric, in place.
        for j in 1..d {
            for i in 0..j {
                let v = 0.5 * (scatter[(i, j)] + scatter[(j, i)]);
                scatter[(i, j)] = v;
                scatter[(j, i)] = v;
            }
        }
        let cm = ClassMeans {
            classes: self.classes.clone(),
            counts,
            means,
        };
        lda::svd_from_scatter(&cm, &scatter)
    }
}

/// Everything the calibration keeps from one decoding run.
#[derive(Debug, Clone, PartialEq)]
pub struct DecodeResult {
    pub fold: Vec<usize>,
    pub p_fc: Vec<[f64; N_CLASSES]>,
    pub p_bp: Vec<[f64; N_CLASSES]>,
    /// The models behind the posteriors (and the all-trials ones), for the online decoder.
    pub models: DecoderModels,
    pub timing: Timing,
}

/// Wall-clock seconds per stage (for benchmarks; never asserted).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Timing {
    /// FC and BP features together (one pass over the samples).
    pub features: f64,
    pub cv_fc: f64,
    pub cv_bp: f64,
}

impl Timing {
    pub fn total(&self) -> f64 {
        self.features + self.cv_fc + self.cv_bp
    }
}

/// Check the trials, build the folds from `seed`, and run both decoders.
pub fn decode(
    trials: &Trials,
    cfg: &DecoderConfig,
    seed_: u64,
    threads: Threads,
) -> Result<DecodeResult, DecoderError> {
    check_trials(trials)?;
    let fold = stratified_folds(&trials.labels, cfg.folds, seed_)?;
    decode_with_folds(trials, cfg, fold, threads)
}

/// Run both decoders on given folds.
pub fn decode_with_folds(
    trials: &Trials,
    cfg: &DecoderConfig,
    fold: Vec<usize>,
    threads: Threads,
) -> Result<DecodeResult, DecoderError> {
    check_trials(trials)?;
    let t0 = Instant::now();
    let (ffc, fbp) = fc_bp_features(trials, threads);
    let t2 = Instant::now();
    for (name, f) in [("FC features", &ffc), ("BP features", &fbp)] {
        if !f.all_finite() {
            return Err(DecoderError::NonFinite { what: name.into() });
        }
    }
    let (p_fc, fc) = fit_models(&ffc, &trials.labels, &fold, cfg.solver, threads)?;
    let t3 = Instant::now();
    let (p_bp, bp) = fit_models(&fbp, &trials.labels, &fold, cfg.solver, threads)?;
    let t4 = Instant::now();
    Ok(DecodeResult {
        fold,
        p_fc,
        p_bp,
        models: DecoderModels { fc, bp },
        timing: Timing {
            features: (t2 - t0).as_secs_f64(),
            cv_fc: (t3 - t2).as_secs_f64(),
            cv_bp: (t4 - t3).as_secs_f64(),
        },
    })
}

/// One feature set's out-of-fold posteriors and its stored models (the fold models of
/// [`oof_fit`] and an LDA of all trials).
fn fit_models(
    f: &Features,
    labels: &[u8],
    fold: &[usize],
    solver: Solver,
    threads: Threads,
) -> Result<(Vec<[f64; N_CLASSES]>, FeatureModels), DecoderError> {
    let r = oof_fit(f, labels, fold, solver, threads)?;
    let (z, _) = standardise(f);
    let all =
        lda::fit(&z, labels, solver).map_err(|e| DecoderError::Lda(format!("all trials: {e}")))?;
    Ok((
        r.posteriors,
        FeatureModels {
            scale: r.scale,
            folds: r
                .folds
                .iter()
                .map(|m| m.as_ref().map(StoredLda::from))
                .collect(),
            all: StoredLda::from(&all),
        },
    ))
}

/// Shape and value checks every decoder input must pass.
pub fn check_trials(t: &Trials) -> Result<(), DecoderError> {
    let bad = |detail: String| DecoderError::BadTrials {
        what: "trials".into(),
        detail,
    };
    if t.n_channels() < 2 {
        return Err(bad(format!(
            "{} channel(s): FC needs at least 2",
            t.n_channels()
        )));
    }
    if t.n_samples < 2 {
        return Err(bad(format!("{} sample(s) per trial", t.n_samples)));
    }
    if !(t.fs.is_finite() && t.fs > 0.0) {
        return Err(bad(format!("sampling rate {} Hz", t.fs)));
    }
    let expect = t.n_trials() * t.n_channels() * t.n_samples;
    if t.data.len() != expect {
        return Err(bad(format!(
            "{} samples stored, {} trials x {} channels x {} samples = {expect} expected",
            t.data.len(),
            t.n_trials(),
            t.n_channels(),
            t.n_samples
        )));
    }
    if let Some(&l) = t.labels.iter().find(|&&l| l as usize >= N_CLASSES) {
        return Err(bad(format!("class label {l} outside 0..{N_CLASSES}")));
    }
    if let Some(i) = t.data.iter().position(|v| !v.is_finite()) {
        let per = t.n_channels() * t.n_samples;
        return Err(bad(format!(
            "non-finite sample in trial {}, channel {}",
            i / per,
            t.channels[(i % per) / t.n_samples]
        )));
    }
    Ok(())
}

/// Argmax of a posterior (first on ties).
pub fn argmax(p: &[f64; N_CLASSES]) -> u8 {
    let mut best = 0;
    for k in 1..N_CLASSES {
        if p[k] > p[best] {
            best = k;
        }
    }
    best as u8
}

/// Fraction of trials whose argmax equals the label.
pub fn accuracy(p: &[[f64; N_CLASSES]], labels: &[u8]) -> f64 {
    if labels.is_empty() {
        return 0.0;
    }
    let ok = p
        .iter()
        .zip(labels)
        .filter(|(p, &l)| argmax(p) == l)
        .count();
    ok as f64 / labels.len() as f64
}

/// The fused posterior: mean of FC and BP.
pub fn fuse(a: &[[f64; N_CLASSES]], b: &[[f64; N_CLASSES]]) -> Vec<[f64; N_CLASSES]> {
    a.iter()
        .zip(b)
        .map(|(x, y)| {
            let mut p = [0.0; N_CLASSES];
            for k in 0..N_CLASSES {
                p[k] = 0.5 * (x[k] + y[k]);
            }
            p
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn folds_are_stratified_balanced_and_seeded() {
        let labels: Vec<u8> = (0..103).map(|i| (i % 4) as u8).collect();
        let f = stratified_folds(&labels, 10, 5).unwrap();
        assert_eq!(f, stratified_folds(&labels, 10, 5).unwrap());
        assert_ne!(f, stratified_folds(&labels, 10, 6).unwrap());
        let sizes: Vec<usize> = (0..10)
            .map(|k| f.iter().filter(|&&g| g == k).count())
            .collect();
        assert!(sizes.iter().max().unwrap() - sizes.iter().min().unwrap() <= 1);
        for c in 0..4u8 {
            let n_c = labels.iter().filter(|&&l| l == c).count();
            for k in 0..10 {
                let m = (0..labels.len())
                    .filter(|&i| labels[i] == c && f[i] == k)
                    .count();
                assert!(m == n_c / 10 || m == n_c.div_ceil(10), "{c} {k} {m}");
            }
        }
    }

    #[test]
    fn grouped_folds_leave_one_run_out() {
        // EEGMMIDB's layout: runs 4/8/12 hold classes 0/1, runs 6/10/14 classes 2/3, trials of
        // a run together but the runs given out of order.
        let order = [8u32, 4, 14, 6, 12, 10];
        let mut runs = Vec::new();
        let mut labels = Vec::new();
        for (k, &run) in order.iter().enumerate() {
            for t in 0..(10 + k) {
                runs.push(run);
                labels.push(if run % 4 == 0 { 0 } else { 2 } + (t % 2) as u8);
            }
        }
        let f = grouped_folds(&labels, &runs).unwrap();
        assert_eq!(f.len(), labels.len());
        assert_eq!(f, grouped_folds(&labels, &runs).unwrap());
        // One fold per run, in ascending run order; every trial tested exactly once (it has
        // one fold), and no run is in both the training and the test set of any fold.
        for (k, run) in [4u32, 6, 8, 10, 12, 14].iter().enumerate() {
            let test: Vec<usize> = (0..f.len()).filter(|&i| f[i] == k).collect();
            assert!(!test.is_empty());
            assert!(test.iter().all(|&i| runs[i] == *run), "fold {k}");
            let train_runs: Vec<u32> = (0..f.len())
                .filter(|&i| f[i] != k)
                .map(|i| runs[i])
                .collect();
            assert!(!train_runs.contains(run), "fold {k}");
        }
        assert_eq!(f.iter().max(), Some(&5));
    }

    #[test]
    fn grouped_folds_refuse_one_run_a_lone_class_and_a_length_mismatch() {
        let labels = [0u8, 1, 0, 1];
        let e = grouped_folds(&labels, &[1, 1, 1, 1]).unwrap_err();
        assert!(matches!(e, DecoderError::TooFewRuns { .. }), "{e}");
        assert!(
            e.to_string().contains("at least 2 recording runs")
                && e.to_string().contains("all 4 trials come from run 1"),
            "{e}"
        );
        let e = grouped_folds(&[0, 1, 0, 2], &[1, 1, 2, 2]).unwrap_err();
        assert!(
            e.to_string().contains("class 1 is recorded in run 1 only"),
            "{e}"
        );
        assert!(grouped_folds(&labels, &[1, 2]).is_err());
    }

    #[test]
    fn too_few_trials_of_a_class_is_a_clear_error() {
        let mut labels: Vec<u8> = (0..80).map(|i| (i % 3) as u8).collect();
        labels.extend([3; 9]);
        let e = stratified_folds(&labels, 10, 0).unwrap_err();
        assert!(matches!(
            e,
            DecoderError::TooFewTrials {
                class: 3,
                count: 9,
                folds: 10,
                ..
            }
        ));
        assert!(e.to_string().contains("class 3 has 9 trial(s)"));
    }

    #[test]
    fn gram_path_matches_direct_fits() {
        // Same posteriors whether the training scatter comes from fold Grams or a direct fit.
        let mut r = copilot_protocol::seed::rng(9);
        let (n, d) = (120, 7);
        let labels: Vec<u8> = (0..n).map(|i| (i % 4) as u8).collect();
        let data: Vec<f64> = (0..n * d)
            .map(|i| {
                r.random::<f64>()
                    + if i % d == labels[i / d] as usize {
                        0.7
                    } else {
                        0.0
                    }
            })
            .collect();
        let f = Features {
            n_rows: n,
            n_cols: d,
            data,
        };
        let fold = stratified_folds(&labels, 10, 1).unwrap();
        let a = oof_posteriors(&f, &labels, &fold, Solver::Svd, Threads::ONE).unwrap();
        let (z, _) = standardise(&f);
        for k in 0..10 {
            let train: Vec<usize> = (0..n).filter(|&i| fold[i] != k).collect();
            let y: Vec<u8> = train.iter().map(|&i| labels[i]).collect();
            let m = lda::fit(&z.select_rows(&train), &y, Solver::Svd).unwrap();
            for i in (0..n).filter(|&i| fold[i] == k) {
                let row: Vec<f64> = z.row(i).iter().copied().collect();
                let mut p = [0.0; 4];
                write_posterior(&m, &row, &mut p);
                for c in 0..4 {
                    assert!((p[c] - a[i][c]).abs() < 1e-10);
                }
            }
        }
        assert!(accuracy(&a, &labels) > 0.4);
    }

    #[test]
    fn bad_trials_are_rejected() {
        let mut t = Trials {
            fs: 100.0,
            channels: vec!["a".into(), "b".into()],
            n_samples: 4,
            data: vec![0.0; 16],
            labels: vec![0, 1],
        };
        t.data[13] = f32::NAN;
        let e = check_trials(&t).unwrap_err().to_string();
        assert!(e.contains("trial 1, channel b"), "{e}");
        t.data.pop();
        assert!(check_trials(&t).is_err());
    }
}
