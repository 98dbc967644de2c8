//! `copilot calibrate`: decode one or more subjects with 10-fold CV and write one calibration
//! artifact per subject (what the EEG-driven human agent replays); `--inspect FILE` summarises
//! an artifact. For EEGMMIDB it adds the run-kind control (`copilot_human::run_kind`): is the
//! run a trial came from decodable from the rest periods, and the two within-run accuracies.

use super::dataset_arg::DatasetArg;
use super::output::write_json;
use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use copilot_human::calibration::{calibrate, Calibration, Provenance};
use copilot_human::cv::DecoderConfig;
use copilot_human::io::{bci2a, discover, eegmmidb, kaya};
use copilot_human::lda::Solver;
use copilot_human::run_kind::run_kind_control;
use copilot_human::synthetic::{self, Preset};
use copilot_human::{Threads, Trials};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use std::time::Instant;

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
    /// Cross-validation folds.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u32).range(2..=1000))]
    pub folds: u32,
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
}

/// One subject to load: its number, a label for files, and how to get its trials.
struct Job {
    subject: u32,
    files: Vec<PathBuf>,
}

fn need_path(a: &CalibrateArgs, what: &str) -> Result<PathBuf> {
    match &a.path {
        Some(p) if p.exists() => Ok(p.clone()),
        Some(p) => bail!("--path {}: no such file or folder", p.display()),
        None => bail!("--dataset {what} needs --path: where the recordings are"),
    }
}

fn jobs(a: &CalibrateArgs, dataset: DatasetArg) -> Result<Vec<Job>> {
    let all: Vec<Job> = match dataset.real() {
        None => {
            let n = preset(a).info().n_subjects as u32;
            (1..=n)
                .map(|subject| Job {
                    subject,
                    files: vec![],
                })
                .collect()
        }
        Some(real) => {
            let p = need_path(a, real.name())?;
            let session = match a.session {
                SessionArg::Training => bci2a::Session::Training,
                SessionArg::Evaluation => bci2a::Session::Evaluation,
            };
            discover::subjects(real, &p, session)?
                .into_iter()
                .map(|s| Job {
                    subject: s.subject,
                    files: vec![s.path],
                })
                .collect()
        }
    };
    match &a.subjects {
        None => Ok(all),
        Some(want) => {
            let mut out = Vec::new();
            for &s in want {
                match all.iter().position(|j| j.subject == s) {
                    Some(i) => out.push(Job {
                        subject: s,
                        files: all[i].files.clone(),
                    }),
                    None => bail!(
                        "--subjects: subject {s} not available; have {}",
                        all.iter()
                            .map(|j| j.subject.to_string())
                            .collect::<Vec<_>>()
                            .join(",")
                    ),
                }
            }
            Ok(out)
        }
    }
}

fn preset(a: &CalibrateArgs) -> Preset {
    match a.preset {
        PresetArg::Kaya => Preset::Kaya,
        PresetArg::Bci2a => Preset::Bci2a,
    }
}

fn dataset_name(a: &CalibrateArgs, d: DatasetArg) -> String {
    match d.real() {
        None => format!("synthetic-{}", preset(a).name()),
        Some(real) => real.name().into(),
    }
}

fn class_names(a: &CalibrateArgs, d: DatasetArg) -> Vec<String> {
    let names: [&str; 4] = match d {
        DatasetArg::Synthetic => preset(a).info().class_names,
        DatasetArg::Kaya => ["left hand", "right hand", "left leg", "right leg"],
        DatasetArg::Bci2a => ["left hand", "right hand", "tongue", "feet"],
        DatasetArg::Eegmmidb => ["left fist", "right fist", "both fists", "both feet"],
    };
    names.iter().map(|s| s.to_string()).collect()
}

fn load(a: &CalibrateArgs, d: DatasetArg, job: &Job) -> Result<Trials> {
    let file = job.files.first();
    let t = match (d, file) {
        (DatasetArg::Synthetic, _) => synthetic::generate(preset(a), job.subject, a.seed),
        (DatasetArg::Kaya, Some(f)) => kaya::read_file(f)?,
        (DatasetArg::Bci2a, Some(f)) => {
            let session = match a.session {
                SessionArg::Training => bci2a::Session::Training,
                SessionArg::Evaluation => bci2a::Session::Evaluation,
            };
            bci2a::read_subject(f, session, bci2a::DEFAULT_WINDOW)?
        }
        (DatasetArg::Eegmmidb, Some(f)) => eegmmidb::read_subject(f)?,
        (_, None) => bail!("subject {}: no file to read", job.subject),
    };
    Ok(t)
}

pub fn run(a: CalibrateArgs) -> Result<()> {
    if let Some(f) = &a.inspect {
        let c = Calibration::load(f)?;
        print!("{}", c.describe());
        if let Some(p) = &a.json {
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
        return Ok(());
    }
    let (Some(dataset), Some(out)) = (a.dataset, a.out.clone()) else {
        bail!("give --dataset and --out, or --inspect FILE");
    };
    let cfg = DecoderConfig {
        solver: match a.solver {
            SolverArg::Svd => Solver::Svd,
            SolverArg::LsqrLw => Solver::LsqrLedoitWolf,
        },
        folds: a.folds as usize,
    };
    let threads = a
        .threads
        .and_then(|n| Threads::new(n as usize))
        .unwrap_or_default();
    let jobs = jobs(&a, dataset)?;
    let name = dataset_name(&a, dataset);
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let bar = ProgressBar::new(jobs.len() as u64);
    if let Ok(style) = ProgressStyle::with_template(
        "{bar:30} {pos}/{len} subjects, {elapsed} elapsed, ETA {eta} {msg}",
    ) {
        bar.set_style(style);
    }
    let mut rows = Vec::new();
    for job in &jobs {
        bar.set_message(format!("subject {}", job.subject));
        let t0 = Instant::now();
        let trials =
            load(&a, dataset, job).with_context(|| format!("{name} subject {}", job.subject))?;
        let prov = Provenance {
            dataset: name.clone(),
            subject: job.subject,
            files: job.files.iter().map(|f| f.display().to_string()).collect(),
            class_names: class_names(&a, dataset),
        };
        let cal = calibrate(&trials, &cfg, a.seed, prov, threads)
            .with_context(|| format!("{name} subject {}", job.subject))?;
        let file = out.join(format!("{name}-s{:02}.calb", job.subject));
        cal.save(&file)?;
        let control = match (dataset, job.files.first()) {
            (DatasetArg::Eegmmidb, Some(dir)) => Some(
                run_kind_control(dir, &cfg, a.seed, threads)
                    .with_context(|| format!("{name} subject {}", job.subject))?,
            ),
            _ => None,
        };
        let secs = t0.elapsed().as_secs_f64();
        rows.push((job.subject, file, cal.summary, secs, control));
        bar.inc(1);
    }
    bar.finish_and_clear();
    println!(
        "{name}: {} subject(s), LDA {}, {} folds, seed {}",
        rows.len(),
        cfg.solver.name(),
        cfg.folds,
        a.seed
    );
    println!("  subject  trials     FC     BP  fused  seconds  artifact");
    let n = rows.len().max(1) as f64;
    let (mut mfc, mut mbp, mut mfu) = (0.0, 0.0, 0.0);
    for (s, f, sum, secs, _) in &rows {
        println!(
            "  {s:>7}  {:>6}  {:.3}  {:.3}  {:.3}  {secs:>7.2}  {}",
            sum.n_trials,
            sum.fc,
            sum.bp,
            sum.fused,
            f.display()
        );
        mfc += sum.fc / n;
        mbp += sum.bp / n;
        mfu += sum.fused / n;
    }
    println!("  {:>7}  {:>6}  {mfc:.3}  {mbp:.3}  {mfu:.3}", "mean", "");
    for (s, _, _, _, control) in &rows {
        if let Some(c) = control {
            print!("subject {s} {}", c.describe());
        }
    }
    if let Some(p) = &a.json {
        let subjects: Vec<serde_json::Value> = rows
            .iter()
            .map(|(s, f, sum, secs, control)| {
                serde_json::json!({
                    "subject": s, "artifact": f.display().to_string(), "n_trials": sum.n_trials,
                    "fc": sum.fc, "bp": sum.bp, "fused": sum.fused, "seconds": secs,
                    "run_kind_control": control,
                })
            })
            .collect();
        write_json(
            p,
            &serde_json::json!({
                "dataset": name, "seed": a.seed, "solver": cfg.solver.name(), "folds": cfg.folds,
                "subjects": subjects,
                "mean": {"fc": mfc, "bp": mbp, "fused": mfu},
            }),
        )?;
    }
    Ok(())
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

    #[test]
    fn synthetic_subject_round_trips_through_an_artifact() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("cal");
        let json = dir.path().join("acc.json");
        let cli = Cli::try_parse_from([
            "calibrate",
            "--dataset",
            "synthetic",
            "--subjects",
            "2",
            "--seed",
            "4",
            "--out",
            out.to_str().unwrap(),
            "--json",
            json.to_str().unwrap(),
        ])
        .unwrap();
        run(cli.a).unwrap();
        let cal = Calibration::load(&out.join("synthetic-kaya-s02.calb")).unwrap();
        assert_eq!(cal.provenance.subject, 2);
        assert_eq!(cal.summary.n_trials, 600);
        let doc: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        assert_eq!(
            doc["subjects"][0]["fused"],
            serde_json::json!(cal.summary.fused)
        );
        assert!(doc["subjects"][0]["run_kind_control"].is_null());
    }

    #[test]
    fn eegmmidb_reports_the_run_kind_control() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("cal");
        let json = dir.path().join("acc.json");
        let s001 =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/eegmmidb/S001");
        let cli = Cli::try_parse_from([
            "calibrate",
            "--dataset",
            "eegmmidb",
            "--path",
            s001.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--json",
            json.to_str().unwrap(),
        ])
        .unwrap();
        run(cli.a).unwrap();
        let doc: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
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
