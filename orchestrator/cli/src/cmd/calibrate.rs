//! `copilot calibrate`: decode one or more subjects with 10-fold stratified or leave-one-run-out
//! (`--cv grouped`) CV and write one calibration artifact per subject (what the EEG-driven
//! human agent replays); `--inspect FILE` summarises an artifact. For EEGMMIDB it adds the
//! run-kind control (`copilot_human::run_kind`): is the run a trial came from decodable from
//! the rest periods, and the two within-run accuracies.
//!
//! Per subject it also prints and writes what a researcher needs to judge the decoder
//! (`copilot_decoder::diagnostics`): per-fold accuracies and their spread, the fused confusion
//! matrix, the chance levels, Cohen's kappa, per-class and balanced accuracy, Wolpaw's ITR, a
//! label-permutation test (`--permutations`, its p marked as a bound at its floor), and
//! optionally every out-of-fold posterior (`--posteriors-csv`, schema in docs/DESIGN.md).
//! `--channels`, `--window` and `--bandpass` choose the data the features see
//! (`copilot_decoder::preprocess`).
//!
//! The calibration is `copilot_human::calibrate`'s; here are the options, the progress bar, the
//! tables and the JSON.

use super::dataset_arg::DatasetArg;
use anyhow::{bail, Result};
use clap::{Args, ValueEnum};
use copilot_decoder::calibration::Calibration;
use copilot_decoder::cv::{CvScheme, DecoderConfig};
use copilot_decoder::diagnostics;
use copilot_decoder::lda::Solver;
use copilot_decoder::preprocess::{self, BandPass};
use copilot_decoder::Threads;
use copilot_eeg_files::bci2a;
use copilot_human::calibrate::{
    calibrate_subjects, CalibrationOutcome, CalibrationProgress, CalibrationRequest,
    SubjectCalibration,
};
use copilot_human::synthetic::Preset;
use copilot_runfile::json::write_json;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PresetArg {
    Kaya,
    Bci2a,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SolverArg {
    /// scikit-learn's svd solver (default; the paper's).
    Svd,
    /// lsqr with Ledoit-Wolf shrinkage.
    LsqrLw,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum CvArg {
    /// --folds folds stratified by class, seeded (default).
    Stratified,
    /// Leave-one-run-out: one fold per recording run (EEGMMIDB's 6 imagery runs, the runs of a
    /// BCI IV 2a session); needs at least 2 runs.
    Grouped,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SessionArg {
    Training,
    Evaluation,
}

#[derive(Debug, Args)]
pub struct CalibrateArgs {
    /// Dataset to calibrate from.
    #[arg(long, value_enum, required_unless_present = "inspect")]
    pub dataset: Option<DatasetArg>,
    /// Synthetic preset (only with --dataset synthetic).
    #[arg(long, value_enum, default_value_t = PresetArg::Kaya)]
    pub preset: PresetArg,
    /// Recording location: kaya: a .mat file or a folder of them (subject n = n-th file by
    /// name); bci2a: a folder with A0nT.gdf / A0nE.gdf (+ A0nE.mat) or one .gdf file;
    /// eegmmidb: a subject folder (S001) or a folder of subject folders.
    #[arg(long)]
    pub path: Option<PathBuf>,
    /// BCI IV 2a session.
    #[arg(long, value_enum, default_value_t = SessionArg::Training)]
    pub session: SessionArg,
    /// Comma-separated subject numbers (1-based); default: all.
    #[arg(long, value_delimiter = ',')]
    pub subjects: Option<Vec<u32>>,
    /// Seed of the fold assignment (and of the synthetic data).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// LDA solver.
    #[arg(long, value_enum, default_value_t = SolverArg::Svd)]
    pub solver: SolverArg,
    /// How the trials are split into cross-validation folds.
    #[arg(long, value_enum, default_value_t = CvArg::Stratified)]
    pub cv: CvArg,
    /// Stratified cross-validation folds [default: 10]. Not with --cv grouped (one fold per
    /// run).
    #[arg(long, value_parser = clap::value_parser!(u32).range(2..=1000))]
    pub folds: Option<u32>,
    /// Threads for the features and the folds (default: every core). The artifacts are
    /// bit-identical for any count.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=1024))]
    pub threads: Option<u32>,
    /// Folder for the artifacts (one `<dataset>-sNN.calb` per subject).
    #[arg(long, required_unless_present = "inspect")]
    pub out: Option<PathBuf>,
    /// Also write the accuracy table (or the inspected summary) as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Print a summary of an existing artifact instead of calibrating.
    #[arg(long, conflicts_with_all = ["dataset", "out"])]
    pub inspect: Option<PathBuf>,
    /// Label permutations of the permutation test of the fused accuracy (0: no test). Each
    /// re-runs the whole cross-validation; seeds derive from --seed.
    #[arg(long, default_value_t = DEFAULT_PERMUTATIONS, value_parser = clap::value_parser!(u32).range(0..=100_000))]
    pub permutations: u32,
    /// Also write every trial's run, onset, fold, class names and out-of-fold posteriors (FC,
    /// BP, fused) as CSV (columns: docs/DESIGN.md, "The posteriors CSV").
    #[arg(long)]
    pub posteriors_csv: Option<PathBuf>,
    /// Channels the features use, comma-separated names (case-insensitive; default: all the
    /// reader keeps), e.g. C3,Cz,C4.
    #[arg(long, value_delimiter = ',')]
    pub channels: Option<Vec<String>>,
    /// Trial window START:END in seconds after the cue, inside the trial (eegmmidb 0:4.1,
    /// bci2a 0:4, kaya 0:1, synthetic 0:1 or 0:3). Default: the reader's (eegmmidb 0:4,
    /// bci2a 1:4, kaya and synthetic the whole trial).
    #[arg(long, value_parser = seconds_range, allow_hyphen_values = true)]
    pub window: Option<(f64, f64)>,
    /// Zero-phase Butterworth band-pass LO:HI in Hz, applied to each trial's window before
    /// the features (0 < LO < HI < Nyquist). Default: no filter.
    #[arg(long, value_parser = hz_range, allow_hyphen_values = true)]
    pub bandpass: Option<(f64, f64)>,
    /// Order of the band-pass per edge (the filter's order is twice this, and it runs twice).
    #[arg(long, default_value_t = preprocess::DEFAULT_ORDER as u32, value_parser = clap::value_parser!(u32).range(1..=preprocess::MAX_ORDER as i64), requires = "bandpass")]
    pub bandpass_order: u32,
}

/// Default of `--permutations`.
pub const DEFAULT_PERMUTATIONS: u32 = 100;

/// Default of `--folds`.
pub const DEFAULT_FOLDS: u32 = 10;

fn pair(s: &str, unit: &str, example: &str) -> Result<(f64, f64), String> {
    let bad = || format!("'{s}': give {unit} as A:B, e.g. {example}");
    let (a, b) = s.split_once(':').ok_or_else(bad)?;
    let a: f64 = a.trim().parse().map_err(|_| bad())?;
    let b: f64 = b.trim().parse().map_err(|_| bad())?;
    if !(a.is_finite() && b.is_finite()) {
        return Err(bad());
    }
    if a >= b {
        return Err(format!("'{s}': the start {a} must be below the end {b}"));
    }
    Ok((a, b))
}

/// `--window START:END` (seconds).
fn seconds_range(s: &str) -> Result<(f64, f64), String> {
    pair(s, "a window in seconds after the cue", "0.5:3.5")
}

/// `--bandpass LO:HI` (Hz).
fn hz_range(s: &str) -> Result<(f64, f64), String> {
    let (lo, hi) = pair(s, "band edges in Hz", "8:30")?;
    if lo <= 0.0 {
        return Err(format!(
            "'{s}': the low edge must be above 0 Hz (a band-pass, not a low-pass)"
        ));
    }
    Ok((lo, hi))
}

fn print_diagnostics(r: &SubjectCalibration, names: &[String]) {
    let d = &r.diag;
    outln!(
        "subject {}: {} trials, {} channels, {} samples/trial",
        r.subject,
        r.cal.summary.n_trials,
        r.cal.channels.len(),
        r.cal.n_samples
    );
    outln!(
        "  accuracy over {} folds      mean     SD    min    max",
        d.fold_sizes.len()
    );
    for (name, f) in [("FC", &d.fc), ("BP", &d.bp), ("fused", &d.fused)] {
        let s = &f.spread;
        outln!(
            "    {name:<22}  {:.3}  {:.3}  {:.3}  {:.3}",
            s.mean,
            s.sd,
            s.min,
            s.max
        );
    }
    let kappa = d
        .kappa_fused
        .map_or("undefined".to_string(), |k| format!("{k:.3}"));
    outln!(
        "  chance: majority class {:.3}, 1/k {:.3} (k = {}); Cohen's kappa (fused) {kappa}",
        d.chance.majority,
        d.chance.uniform,
        d.chance.n_classes
    );
    print_class_scores(d, names);
    match &r.perm {
        Some(p) => {
            let null = diagnostics::spread(&p.null_fused);
            let n = p.n_permutations;
            outln!(
                "  permutation test, {n} label shuffles{}: fused {} (observed {:.3}; null mean {:.3}, max {:.3}); FC {}, BP {}; {:.1} s",
                if r.fold_runs.is_some() { " within runs" } else { "" },
                diagnostics::p_label(p.p_fused, p.p_fused_is_floor, n),
                p.observed_fused,
                null.map_or(f64::NAN, |s| s.mean),
                null.map_or(f64::NAN, |s| s.max),
                diagnostics::p_label(p.p_fc, p.p_fc_is_floor, n),
                diagnostics::p_label(p.p_bp, p.p_bp_is_floor, n),
                r.perm_secs
            );
        }
        None => outln!("  permutation test: not run (--permutations 0)"),
    }
    outln!("  confusion matrix of the fused decoder (rows: true class, columns: decoded):");
    let w = names.iter().map(|n| n.len()).max().unwrap_or(0).max(6);
    let mut head = format!("    {:<w$}", "");
    for n in names {
        head.push_str(&format!("  {n:>w$}"));
    }
    outln!("{head}");
    for (c, row) in d.confusion_fused.iter().enumerate() {
        let name = names.get(c).map_or("?", |s| s.as_str());
        let mut line = format!("    {name:<w$}");
        for v in row {
            line.push_str(&format!("  {v:>w$}"));
        }
        outln!("{line}");
    }
}

/// Balanced accuracy, ITR and the accuracy of each class, per decoder.
fn print_class_scores(d: &diagnostics::Diagnostics, names: &[String]) {
    let three = [
        ("FC", &d.scores_fc),
        ("BP", &d.scores_bp),
        ("fused", &d.scores_fused),
    ];
    let itr = |s: &diagnostics::ClassScores| {
        s.itr.map_or("undefined".to_string(), |i| {
            format!(
                "{:.3} bits/trial, {:.2} bits/min",
                i.bits_per_trial, i.bits_per_min
            )
        })
    };
    outln!(
        "  balanced accuracy and Wolpaw ITR ({:.2} s per trial: the decoding window):",
        d.trial_s
    );
    for (name, s) in three {
        outln!(
            "    {name:<6} balanced {:.3}; ITR {}",
            s.balanced_accuracy,
            itr(s)
        );
    }
    let w = names.iter().map(|n| n.len()).max().unwrap_or(0).max(6);
    outln!("  accuracy per class (the fraction of its trials decoded as it):");
    outln!("    {:<w$}  {:>6}  {:>6}  {:>6}", "", "FC", "BP", "fused");
    let cell = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3}"));
    for (c, name) in names.iter().enumerate() {
        outln!(
            "    {name:<w$}  {:>6}  {:>6}  {:>6}",
            cell(d.scores_fc.accuracy_per_class[c]),
            cell(d.scores_bp.accuracy_per_class[c]),
            cell(d.scores_fused.accuracy_per_class[c])
        );
    }
}

fn diagnostics_json(r: &SubjectCalibration, names: &[String]) -> serde_json::Value {
    let d = &r.diag;
    serde_json::json!({
        "per_fold": {
            "n_trials": d.fold_sizes,
            "fc": d.fc.per_fold, "bp": d.bp.per_fold, "fused": d.fused.per_fold,
        },
        "fold_spread": {"fc": d.fc.spread, "bp": d.bp.spread, "fused": d.fused.spread},
        "confusion_fused": {
            "classes": names, "rows": "true class", "columns": "decoded class",
            "counts": d.confusion_fused,
        },
        "chance": d.chance,
        "kappa_fused": d.kappa_fused,
        "cv": {
            "scheme": if r.fold_runs.is_some() { CvScheme::LeaveOneRunOut } else { CvScheme::Stratified }.name(),
            "folds": d.fold_sizes.len(),
            "fold_runs": r.fold_runs,
        },
        "balanced_accuracy": {
            "fc": d.scores_fc.balanced_accuracy, "bp": d.scores_bp.balanced_accuracy,
            "fused": d.scores_fused.balanced_accuracy,
        },
        "accuracy_per_class": {
            "classes": names,
            "fc": d.scores_fc.accuracy_per_class, "bp": d.scores_bp.accuracy_per_class,
            "fused": d.scores_fused.accuracy_per_class,
        },
        "itr": {
            "formula": "Wolpaw: log2 N + P log2 P + (1 - P) log2((1 - P) / (N - 1)); 0 at or below chance",
            "n_classes": d.chance.n_classes,
            "trial_s": d.trial_s,
            "trial_s_is": "the decoding window (n_samples / fs): no cue, no rest between trials, so bits_per_min is an upper bound",
            "bits_per_trial": {
                "fc": d.scores_fc.itr.map(|i| i.bits_per_trial),
                "bp": d.scores_bp.itr.map(|i| i.bits_per_trial),
                "fused": d.scores_fused.itr.map(|i| i.bits_per_trial),
            },
            "bits_per_min": {
                "fc": d.scores_fc.itr.map(|i| i.bits_per_min),
                "bp": d.scores_bp.itr.map(|i| i.bits_per_min),
                "fused": d.scores_fused.itr.map(|i| i.bits_per_min),
            },
        },
        "permutation": r.perm.as_ref().map(|p| serde_json::json!({
            "n_permutations": p.n_permutations, "seed": p.seed,
            "shuffled": if r.fold_runs.is_some() { "within each run" } else { "across all trials" },
            "p_fused": p.p_fused, "p_fc": p.p_fc, "p_bp": p.p_bp,
            "p_floor": p.p_floor,
            "p_is_floor": {"fused": p.p_fused_is_floor, "fc": p.p_fc_is_floor, "bp": p.p_bp_is_floor},
            "observed": {"fc": p.observed_fc, "bp": p.observed_bp, "fused": p.observed_fused},
            "null_fused": p.null_fused, "null_fc": p.null_fc, "null_bp": p.null_bp,
            "seconds": r.perm_secs,
        })),
    })
}

pub fn run(a: CalibrateArgs) -> Result<()> {
    if let Some(f) = &a.inspect {
        return inspect(f, a.json.as_deref());
    }
    let (Some(dataset), Some(out)) = (a.dataset, a.out.clone()) else {
        bail!("give --dataset and --out, or --inspect FILE");
    };
    if let (CvArg::Grouped, Some(k)) = (a.cv, a.folds) {
        bail!(
            "--folds {k} does not apply to --cv grouped: leave-one-run-out has one fold per \
             recording run; drop --folds, or use --cv stratified"
        );
    }
    let req = request(&a, dataset, out);
    let mut bar = None;
    let got = calibrate_subjects(&req, &mut |p| show(&mut bar, p))?;
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    print_table(&req, &got);
    for r in &got.subjects {
        print_diagnostics(r, &got.class_names);
    }
    for r in &got.subjects {
        if let Some(c) = &r.control {
            out!("subject {} {}", r.subject, c.describe());
        }
    }
    if let Some(p) = &a.posteriors_csv {
        got.write_posteriors(p)?;
        outln!("posteriors: {}", p.display());
    }
    if let Some(p) = &a.json {
        write_json(p, &outcome_json(&a, &req, &got))?;
    }
    Ok(())
}

/// `--inspect FILE`: an artifact's summary (and its JSON).
fn inspect(f: &Path, json: Option<&Path>) -> Result<()> {
    let c = Calibration::load(f)?;
    out!("{}", c.describe());
    if let Some(p) = json {
        write_json(
            p,
            &serde_json::json!({
                "file": f.display().to_string(),
                "provenance": c.provenance, "seed": c.seed, "channels": c.channels,
                "fs": c.fs, "n_samples": c.n_samples, "software_version": c.software_version,
                "solver": c.decoder.solver.name(), "folds": c.decoder.folds,
                "summary": c.summary,
            }),
        )?;
    }
    Ok(())
}

/// The library's request: the options as they are.
fn request(a: &CalibrateArgs, dataset: DatasetArg, out: PathBuf) -> CalibrationRequest {
    CalibrationRequest {
        dataset: dataset.real(),
        preset: match a.preset {
            PresetArg::Kaya => Preset::Kaya,
            PresetArg::Bci2a => Preset::Bci2a,
        },
        path: a.path.clone(),
        session: match a.session {
            SessionArg::Training => bci2a::Session::Training,
            SessionArg::Evaluation => bci2a::Session::Evaluation,
        },
        subjects: a.subjects.clone(),
        seed: a.seed,
        decoder: DecoderConfig {
            solver: match a.solver {
                SolverArg::Svd => Solver::Svd,
                SolverArg::LsqrLw => Solver::LsqrLedoitWolf,
            },
            folds: a.folds.unwrap_or(DEFAULT_FOLDS) as usize,
        },
        cv: match a.cv {
            CvArg::Stratified => CvScheme::Stratified,
            CvArg::Grouped => CvScheme::LeaveOneRunOut,
        },
        threads: a
            .threads
            .and_then(|n| Threads::new(n as usize))
            .unwrap_or_default(),
        out,
        permutations: a.permutations,
        posteriors: a.posteriors_csv.is_some(),
        window: a.window,
        channels: a.channels.clone(),
        bandpass: a.bandpass.map(|(lo_hz, hi_hz)| BandPass {
            lo_hz,
            hi_hz,
            order: a.bandpass_order as usize,
        }),
    }
}

/// The progress bar of the subjects, made when their number is known.
fn show(bar: &mut Option<ProgressBar>, p: CalibrationProgress) {
    match (p, bar.as_ref()) {
        (CalibrationProgress::Started { subjects }, _) => {
            let b = ProgressBar::new(subjects as u64);
            if let Ok(style) = ProgressStyle::with_template(
                "{bar:30} {pos}/{len} subjects, {elapsed} elapsed, ETA {eta} {msg}",
            ) {
                b.set_style(style);
            }
            *bar = Some(b);
        }
        (CalibrationProgress::Subject { subject }, Some(b)) => {
            b.set_message(format!("subject {subject}"))
        }
        (CalibrationProgress::Permutations { subject, n }, Some(b)) => {
            b.set_message(format!("subject {subject}, {n} permutations"))
        }
        (CalibrationProgress::SubjectDone, Some(b)) => b.inc(1),
        (_, None) => {}
    }
}

/// The mean FC, BP and fused accuracies over the subjects.
fn means(rows: &[SubjectCalibration]) -> (f64, f64, f64) {
    let n = rows.len().max(1) as f64;
    let (mut mfc, mut mbp, mut mfu) = (0.0, 0.0, 0.0);
    for r in rows {
        let sum = &r.cal.summary;
        mfc += sum.fc / n;
        mbp += sum.bp / n;
        mfu += sum.fused / n;
    }
    (mfc, mbp, mfu)
}

/// The accuracy table: one row per subject and the mean.
fn print_table(req: &CalibrationRequest, got: &CalibrationOutcome) {
    let cfg = &req.decoder;
    let folds = match req.cv {
        CvScheme::Stratified => format!("{} stratified folds", cfg.folds),
        CvScheme::LeaveOneRunOut => "leave-one-run-out folds".to_string(),
    };
    outln!(
        "{}: {} subject(s), LDA {}, {folds}, seed {}",
        got.dataset,
        got.subjects.len(),
        cfg.solver.name(),
        req.seed
    );
    outln!("  subject  trials     FC     BP  fused  seconds  artifact");
    for r in &got.subjects {
        let (s, secs, sum) = (r.subject, r.secs, &r.cal.summary);
        outln!(
            "  {s:>7}  {:>6}  {:.3}  {:.3}  {:.3}  {secs:>7.2}  {}",
            sum.n_trials,
            sum.fc,
            sum.bp,
            sum.fused,
            r.file.display()
        );
    }
    let (mfc, mbp, mfu) = means(&got.subjects);
    outln!("  {:>7}  {:>6}  {mfc:.3}  {mbp:.3}  {mfu:.3}", "mean", "");
}

/// `--json`: the settings, the preprocessing, and every subject's accuracies and diagnostics.
fn outcome_json(
    a: &CalibrateArgs,
    req: &CalibrationRequest,
    got: &CalibrationOutcome,
) -> serde_json::Value {
    let names = &got.class_names;
    let subjects: Vec<serde_json::Value> = got
        .subjects
        .iter()
        .map(|r| {
            let sum = &r.cal.summary;
            let mut v = serde_json::json!({
                "subject": r.subject, "artifact": r.file.display().to_string(),
                "n_trials": sum.n_trials, "trials_per_class": sum.trials_per_class,
                "channels": r.cal.channels, "n_samples": r.cal.n_samples, "fs": r.cal.fs,
                "fc": sum.fc, "bp": sum.bp, "fused": sum.fused, "seconds": r.secs,
                "run_kind_control": r.control,
            });
            if let (Some(obj), serde_json::Value::Object(extra)) =
                (v.as_object_mut(), diagnostics_json(r, names))
            {
                obj.extend(extra);
            }
            v
        })
        .collect();
    let (mfc, mbp, mfu) = means(&got.subjects);
    let cfg = &req.decoder;
    serde_json::json!({
        "dataset": got.dataset, "seed": a.seed, "solver": cfg.solver.name(),
        "cv": req.cv.name(),
        "folds": match req.cv { CvScheme::Stratified => Some(cfg.folds), CvScheme::LeaveOneRunOut => None },
        "permutations": a.permutations,
        "preprocessing": {
            "window_s": a.window.map(|(s, e)| [s, e]),
            "window_placed_by": if a.window.is_none() { "reader default" }
                else if got.window_placed_by_reader { "reader" } else { "crop of the epoch" },
            "channels": a.channels,
            "bandpass": got.bandpass.map(|b| serde_json::json!({
                "lo_hz": b.lo_hz, "hi_hz": b.hi_hz, "order_per_edge": b.order,
                "kind": "zero-phase Butterworth (sosfiltfilt)",
            })),
        },
        "class_names": names,
        "posteriors_csv": a.posteriors_csv.as_ref().map(|p| p.display().to_string()),
        "subjects": subjects,
        "mean": {"fc": mfc, "bp": mbp, "fused": mfu},
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        a: CalibrateArgs,
    }

    /// Run `calibrate ARGS --out DIR/cal --json DIR/acc.json` and return the JSON document.
    fn calibrate_into(dir: &std::path::Path, args: &[&str]) -> serde_json::Value {
        let out = dir.join("cal");
        let json = dir.join("acc.json");
        let mut v = vec!["calibrate"];
        v.extend_from_slice(args);
        v.extend([
            "--out",
            out.to_str().unwrap(),
            "--json",
            json.to_str().unwrap(),
        ]);
        run(Cli::try_parse_from(v).unwrap().a).unwrap();
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap()
    }

    #[test]
    fn synthetic_subject_round_trips_through_an_artifact() {
        let dir = tempfile::tempdir().unwrap();
        let doc = calibrate_into(
            dir.path(),
            &[
                "--dataset",
                "synthetic",
                "--subjects",
                "2",
                "--seed",
                "4",
                "--permutations",
                "0",
            ],
        );
        let cal = Calibration::load(&dir.path().join("cal/synthetic-kaya-s02.calb")).unwrap();
        assert_eq!(cal.provenance.subject, 2);
        assert_eq!(cal.summary.n_trials, 600);
        assert_eq!(
            doc["subjects"][0]["fused"],
            serde_json::json!(cal.summary.fused)
        );
        assert!(doc["subjects"][0]["run_kind_control"].is_null());
    }

    #[test]
    fn eegmmidb_reports_the_run_kind_control() {
        let dir = tempfile::tempdir().unwrap();
        let s001 =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/eegmmidb/S001");
        let doc = calibrate_into(
            dir.path(),
            &[
                "--dataset",
                "eegmmidb",
                "--path",
                s001.to_str().unwrap(),
                "--permutations",
                "0",
            ],
        );
        let c = &doc["subjects"][0]["run_kind_control"];
        assert_eq!(c["folds"], 10);
        assert_eq!(
            c["left_right"]["n_trials"].as_u64().unwrap()
                + c["fists_feet"]["n_trials"].as_u64().unwrap(),
            doc["subjects"][0]["n_trials"].as_u64().unwrap()
        );
        assert!(c["run_kind"]["n_trials"].as_u64().unwrap() > 0);
        assert!(c["verdict"].as_str().unwrap().starts_with("rest periods"));
    }

    #[test]
    fn synthetic_diagnostics_are_written_and_consistent() {
        let dir = tempfile::tempdir().unwrap();
        let csv = dir.path().join("post.csv");
        let doc = calibrate_into(
            dir.path(),
            &[
                "--dataset",
                "synthetic",
                "--subjects",
                "3,5",
                "--seed",
                "2",
                "--permutations",
                "4",
                "--threads",
                "2",
                "--posteriors-csv",
                csv.to_str().unwrap(),
            ],
        );
        assert_eq!(doc["permutations"], 4);
        assert!(doc["preprocessing"]["bandpass"].is_null());
        assert_eq!(doc["class_names"].as_array().unwrap().len(), 4);
        assert_eq!(doc["cv"], "stratified");
        assert_eq!(doc["folds"], 10);
        let text = std::fs::read_to_string(&csv).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        let names: Vec<String> = serde_json::from_value(doc["class_names"].clone()).unwrap();
        assert_eq!(lines[0], diagnostics::csv_header(&names));
        assert!(lines[0].contains("p_fused_left_hand"), "{}", lines[0]);
        let mut csv_rows = 1;
        for (k, s) in doc["subjects"].as_array().unwrap().iter().enumerate() {
            let n = s["n_trials"].as_u64().unwrap() as usize;
            check_confusion_and_folds(s, &doc["class_names"], n);
            check_chance_and_permutation(s);
            check_class_scores(s, n);
            check_posteriors(s, &names, &lines[csv_rows..csv_rows + n]);
            csv_rows += n;
            assert!(k < 2);
        }
        assert_eq!(lines.len(), csv_rows);
    }

    /// Trial counts under their name; per-class accuracy from the confusion matrix's rows,
    /// balanced accuracy their mean, the ITR by Wolpaw's formula on the 1 s synthetic trials.
    fn check_class_scores(s: &serde_json::Value, n: usize) {
        assert!(s.get("per_class").is_none(), "{s}");
        let counts: Vec<u64> = serde_json::from_value(s["trials_per_class"].clone()).unwrap();
        assert_eq!(counts.iter().sum::<u64>() as usize, n);
        let m = &s["confusion_fused"]["counts"];
        let per = &s["accuracy_per_class"]["fused"];
        let mut sum = 0.0;
        for c in 0..4 {
            let row: u64 = (0..4).map(|j| m[c][j].as_u64().unwrap()).sum();
            assert_eq!(row, counts[c]);
            let want = m[c][c].as_u64().unwrap() as f64 / row as f64;
            assert_eq!(num(&per[c]), want);
            sum += want;
        }
        assert!((num(&s["balanced_accuracy"]["fused"]) - sum / 4.0).abs() < 1e-12);
        let itr = &s["itr"];
        assert_eq!(num(&itr["trial_s"]), 1.0);
        assert_eq!(itr["n_classes"], 4);
        let p = num(&s["fused"]);
        let bits = if p <= 0.25 {
            0.0
        } else {
            2.0 + p * p.log2() + (1.0 - p) * ((1.0 - p) / 3.0).log2()
        };
        assert!((num(&itr["bits_per_trial"]["fused"]) - bits).abs() < 1e-12);
        assert!((num(&itr["bits_per_min"]["fused"]) - 60.0 * bits).abs() < 1e-9);
        assert_eq!(s["cv"]["scheme"], "stratified");
        assert!(s["cv"]["fold_runs"].is_null());
    }

    fn num(v: &serde_json::Value) -> f64 {
        v.as_f64().unwrap()
    }

    /// Confusion matrix: n trials, its diagonal is the fused accuracy; per-fold accuracies:
    /// one per fold, sizes summing to n, spread consistent.
    fn check_confusion_and_folds(s: &serde_json::Value, class_names: &serde_json::Value, n: usize) {
        let m = &s["confusion_fused"]["counts"];
        let cells: Vec<u64> = (0..4)
            .flat_map(|r| (0..4).map(move |c| (r, c)))
            .map(|(r, c)| m[r][c].as_u64().unwrap())
            .collect();
        assert_eq!(cells.iter().sum::<u64>() as usize, n);
        let diag: u64 = (0..4).map(|c| cells[c * 5]).sum();
        assert_eq!(diag as f64 / n as f64, num(&s["fused"]));
        assert_eq!(&s["confusion_fused"]["classes"], class_names);
        let per = s["per_fold"]["fused"].as_array().unwrap();
        assert_eq!(per.len(), 10);
        let sizes: u64 = s["per_fold"]["n_trials"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap())
            .sum();
        assert_eq!(sizes as usize, n);
        for d in ["fc", "bp", "fused"] {
            let sp = &s["fold_spread"][d];
            let v: Vec<f64> = s["per_fold"][d]
                .as_array()
                .unwrap()
                .iter()
                .map(num)
                .collect();
            let mean = v.iter().sum::<f64>() / v.len() as f64;
            assert!((num(&sp["mean"]) - mean).abs() < 1e-12);
            assert!(num(&sp["min"]) <= num(&sp["mean"]) && num(&sp["mean"]) <= num(&sp["max"]));
            assert!(num(&sp["sd"]) >= 0.0);
        }
    }

    /// Kappa in [-1, 1], the chance levels, and the permutation test: p in (0, 1] and the
    /// formula on the null it reports.
    fn check_chance_and_permutation(s: &serde_json::Value) {
        let kappa = num(&s["kappa_fused"]);
        assert!((-1.0..=1.0).contains(&kappa), "{kappa}");
        assert_eq!(num(&s["chance"]["uniform"]), 0.25);
        assert_eq!(num(&s["chance"]["majority"]), 0.25);
        let p = &s["permutation"];
        let p_fused = num(&p["p_fused"]);
        assert!(p_fused > 0.0 && p_fused <= 1.0);
        let null: Vec<f64> = p["null_fused"]
            .as_array()
            .unwrap()
            .iter()
            .map(num)
            .collect();
        assert_eq!(null.len(), 4);
        let at_least = null.iter().filter(|&&v| v >= num(&s["fused"])).count();
        assert_eq!(p_fused, (1 + at_least) as f64 / 5.0);
        assert_eq!(num(&p["p_floor"]), 0.2);
        assert_eq!(p["p_is_floor"]["fused"], at_least == 0);
        assert_eq!(num(&p["observed"]["fused"]), num(&s["fused"]));
    }

    /// The CSV rows of this subject match its artifact; the synthetic trials have no run or
    /// onset.
    fn check_posteriors(s: &serde_json::Value, names: &[String], lines: &[&str]) {
        let cal = Calibration::load(std::path::Path::new(s["artifact"].as_str().unwrap())).unwrap();
        for (i, t) in cal.trials.iter().enumerate() {
            let f: Vec<&str> = lines[i].split(',').collect();
            assert_eq!(f.len(), 22);
            assert_eq!(f[0], s["subject"].to_string());
            assert_eq!(f[1], i.to_string());
            assert_eq!((f[2], f[3], f[4]), ("", "", ""));
            assert_eq!(f[5], t.fold.to_string());
            let name = |c: u8| names[c as usize].as_str();
            assert_eq!(
                f[6..10],
                [name(t.label), name(t.a_fc), name(t.a_bp), name(t.a_pp)],
                "trial {i}"
            );
            let p_fc0: f64 = f[10].parse().unwrap();
            assert_eq!(p_fc0 as f32, t.p_fc[0]);
        }
    }

    #[test]
    fn eegmmidb_leave_one_run_out_tests_each_run_once() {
        let dir = tempfile::tempdir().unwrap();
        let csv = dir.path().join("post.csv");
        let s001 =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/eegmmidb/S001");
        let doc = calibrate_into(
            dir.path(),
            &[
                "--dataset",
                "eegmmidb",
                "--path",
                s001.to_str().unwrap(),
                "--cv",
                "grouped",
                "--channels",
                "C3,Cz,C4,FC3,FC4,CP3,CP4",
                "--permutations",
                "3",
                "--posteriors-csv",
                csv.to_str().unwrap(),
            ],
        );
        assert_eq!(doc["cv"], "grouped");
        assert!(doc["folds"].is_null());
        let s = &doc["subjects"][0];
        let runs = [4u64, 6, 8, 10, 12, 14];
        assert_eq!(s["cv"]["scheme"], "grouped");
        assert_eq!(s["cv"]["fold_runs"], serde_json::json!(runs));
        assert_eq!(s["per_fold"]["fused"].as_array().unwrap().len(), 6);
        assert_eq!(s["permutation"]["shuffled"], "within each run");
        assert!(num(&s["itr"]["trial_s"]) == 4.0, "{}", s["itr"]);
        let cal = Calibration::load(std::path::Path::new(s["artifact"].as_str().unwrap())).unwrap();
        assert_eq!(cal.decoder.folds, 6);
        // Every trial once; its fold is its run's; onsets inside the ~2 min runs, the sample
        // the second at 160 Hz.
        let text = std::fs::read_to_string(&csv).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        let n = s["n_trials"].as_u64().unwrap() as usize;
        assert_eq!(lines.len(), 1 + n);
        let names: Vec<String> = serde_json::from_value(doc["class_names"].clone()).unwrap();
        for (i, line) in lines[1..].iter().enumerate() {
            let f: Vec<&str> = line.split(',').collect();
            assert_eq!(f[1], i.to_string());
            let run: u64 = f[2].parse().unwrap();
            let fold: usize = f[5].parse().unwrap();
            assert_eq!(runs[fold], run, "trial {i}");
            assert_eq!(cal.trials[i].fold as usize, fold);
            let onset_sample: i64 = f[3].parse().unwrap();
            let onset_s: f64 = f[4].parse().unwrap();
            assert!((0.0..130.0).contains(&onset_s), "{onset_s}");
            assert_eq!(onset_sample, (onset_s * 160.0).round() as i64);
            // Runs 4/8/12 hold the fists, 6/10/14 fists-or-feet.
            let class = names.iter().position(|c| c == f[6]).unwrap();
            assert_eq!(class >= 2, run % 4 == 2, "trial {i}: {} in run {run}", f[6]);
        }
    }

    #[test]
    fn grouped_cv_refuses_folds_and_data_without_runs() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("cal");
        let parse = |extra: &[&str]| {
            let mut v = vec!["c", "--out", out.to_str().unwrap()];
            v.extend_from_slice(extra);
            Cli::try_parse_from(v).unwrap().a
        };
        let e = run(parse(&["--dataset", "synthetic", "--cv", "grouped"])).unwrap_err();
        let e = format!("{e:#}");
        assert!(
            e.contains("--cv grouped")
                && e.contains("no recording run")
                && e.contains("--cv stratified"),
            "{e}"
        );
        let e = run(parse(&[
            "--dataset",
            "eegmmidb",
            "--path",
            "/",
            "--cv",
            "grouped",
            "--folds",
            "5",
        ]))
        .unwrap_err();
        assert!(
            format!("{e:#}").contains("--folds 5 does not apply to --cv grouped"),
            "{e:#}"
        );
        assert!(Cli::try_parse_from(["c", "--dataset", "synthetic", "--cv", "runs"]).is_err());
        assert!(
            !out.exists(),
            "nothing written before the options are checked"
        );
    }

    #[test]
    fn channels_window_and_bandpass_shape_the_trials() {
        let dir = tempfile::tempdir().unwrap();
        let doc = calibrate_into(
            dir.path(),
            &[
                "--dataset",
                "synthetic",
                "--subjects",
                "1",
                "--permutations",
                "0",
                "--channels",
                "c3,CZ,C4,Fz",
                "--window",
                "0.25:0.75",
                "--bandpass",
                "8:30",
                "--bandpass-order",
                "2",
            ],
        );
        let s = &doc["subjects"][0];
        assert_eq!(s["channels"], serde_json::json!(["C3", "Cz", "C4", "Fz"]));
        assert_eq!(s["n_samples"], 100);
        assert!(s["permutation"].is_null());
        let pre = &doc["preprocessing"];
        assert_eq!(pre["window_s"], serde_json::json!([0.25, 0.75]));
        assert_eq!(pre["window_placed_by"], "crop of the epoch");
        assert_eq!(pre["bandpass"]["order_per_edge"], 2);
        assert!(s["fused"].as_f64().unwrap() > 0.25);
    }

    #[test]
    fn bad_channels_windows_and_bands_are_named() {
        let base = [
            "c",
            "--dataset",
            "synthetic",
            "--subjects",
            "1",
            "--out",
            "/tmp/x",
        ];
        let with = |extra: &[&str]| {
            let mut v: Vec<&str> = base.to_vec();
            v.extend_from_slice(extra);
            Cli::try_parse_from(v)
        };
        let err = |extra: &[&str]| run(with(extra).unwrap().a).unwrap_err();
        let e = format!("{:#}", err(&["--window", "0.5:1.5"]));
        assert!(e.contains("outside the trial (0:1 s"), "{e}");
        let e = format!("{:#}", err(&["--window=-0.5:0.5"]));
        assert!(e.contains("outside the trial"), "{e}");
        let e = format!("{:#}", err(&["--channels", "C3,Xx9"]));
        assert!(
            e.contains("unknown channel \"Xx9\"") && e.contains("Cz"),
            "{e}"
        );
        let e = format!("{:#}", err(&["--bandpass", "8:120"]));
        assert!(e.contains("below Nyquist (100 Hz"), "{e}");
        // Parse errors: low >= high, a zero low edge, a malformed window.
        let e = with(&["--bandpass", "30:8"]).err().unwrap().to_string();
        assert!(e.contains("must be below the end"), "{e}");
        let e = with(&["--bandpass", "0:8"]).err().unwrap().to_string();
        assert!(e.contains("above 0 Hz"), "{e}");
        let e = with(&["--window", "1-2"]).err().unwrap().to_string();
        assert!(e.contains("e.g. 0.5:3.5"), "{e}");
        assert!(with(&["--bandpass-order", "3"]).is_err());
        // EEGMMIDB's trial is 4.1 s: checked before anything is read.
        let e = run(Cli::try_parse_from([
            "c",
            "--dataset",
            "eegmmidb",
            "--path",
            "/",
            "--window",
            "1:5",
            "--out",
            "/tmp/x",
        ])
        .unwrap()
        .a)
        .unwrap_err();
        assert!(format!("{e:#}").contains("0:4.1 s"), "{e:#}");
    }

    #[test]
    fn unknown_subjects_and_missing_paths_are_named() {
        let parse = |args: &[&str]| Cli::try_parse_from(args).unwrap().a;
        let e = run(parse(&[
            "c",
            "--dataset",
            "synthetic",
            "--subjects",
            "13",
            "--out",
            "/tmp/x",
        ]))
        .unwrap_err()
        .to_string();
        assert!(e.contains("subject 13 not available"), "{e}");
        let e = run(parse(&["c", "--dataset", "bci2a", "--out", "/tmp/x"]))
            .unwrap_err()
            .to_string();
        assert!(e.contains("needs --path"), "{e}");
    }
}
