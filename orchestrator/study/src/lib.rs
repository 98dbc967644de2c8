//! The reproduction study: every scheme on every subject in both environments, the paper's
//! statistics, its figures and a report that puts our numbers beside the paper's.
//!
//! Phases: subjects (calibration) -> machine side (TD3 role, blocker) -> runs -> statistics ->
//! outputs. Each long phase shows a progress bar on stderr. The runs execute in-process (the
//! evaluator) or, with `--ipc`, through the multi-process runtime ([`ipc`]); both give the same
//! rows.

pub(crate) mod agents;
pub(crate) mod analysis;
pub(crate) mod cache;
pub(crate) mod claims;
pub mod curve;
pub mod defaults;
pub mod ipc;
pub mod plots;
pub(crate) mod real;
pub mod report;
pub(crate) mod runner;
pub(crate) mod scores;
pub(crate) mod stats;
pub mod subjects;
pub mod train_agent;

use agents::MachineSide;
use analysis::{DatasetAnalysis, SubjectValue};
use copilot_blocker::BlockerConfig;
use copilot_core::scheme::Scheme;
use copilot_td3::{DqnConfig, Td3Config};
use runner::RunRow;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::time::Instant;
use subjects::{DatasetSource, Subject};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum StudyError {
    #[error("{0}")]
    Unavailable(String),
    #[error("invalid study configuration: {0}")]
    Config(String),
    #[error("writing {path}: {detail}")]
    Write { path: PathBuf, detail: String },
    #[error("internal error: {0}")]
    Internal(String),
    #[error("interrupted (SIGINT/SIGTERM): no results were written")]
    Interrupted,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StudyConfig {
    pub datasets: Vec<DatasetSource>,
    pub master_seed: u64,
    pub seeds_per_subject: u32,
    pub steps: u64,
    pub out_dir: PathBuf,
    pub workers: usize,
    pub progress: bool,
    /// Which agents: the real ones (EEG human, TD3 or DQN, learned blocker) or the stand-ins.
    pub agents: AgentChoice,
    /// Where calibrations and trained weights are cached.
    pub cache_dir: PathBuf,
    /// Only the first N subjects of each dataset (all if None).
    pub subjects: Option<usize>,
    /// Hyper-parameters of the machine side's training (part of every cache key).
    pub training: Training,
    /// Which runtime executes the runs.
    pub runtime: RuntimeChoice,
    /// Only these schemes (of those each dataset runs); None: all of them.
    pub schemes: Option<Vec<Scheme>>,
}

/// The training configuration of the machine side (`copilot train --config` format).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Training {
    pub td3: Td3Config,
    pub dqn: DqnConfig,
    pub blocker: BlockerConfig,
}

/// Which runtime executes the runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
pub enum RuntimeChoice {
    /// The in-process evaluator: every run on a worker thread of this process.
    InProcess,
    /// The multi-process runtime: every run is one lockstep `copilot run` with the four role
    /// processes over iceoryx2.
    Ipc(ipc::IpcConfig),
}

/// Which runtime produced a study's numbers, for the report and the statistics JSON.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RuntimeSummary {
    /// "in-process" or "multi-process (iceoryx2)".
    pub runtime: String,
    pub description: String,
    pub runs: usize,
    /// Wall time of all run phases together.
    pub run_seconds: f64,
    /// Multi-process only: latency and frame counts over every run.
    pub ipc: Option<ipc::IpcStats>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AgentChoice {
    /// EEG human (calibrated synthetic presets or recordings), TD3, learned blocker.
    Real,
    /// Real EEG human and learned blocker, the Double-DQN control in the TD3 role.
    RealDqn,
    /// Scripted human, oracle in the TD3 role, exact wall blocker.
    StandIn,
}

impl StudyConfig {
    pub fn validate(&self) -> Result<(), StudyError> {
        if self.datasets.is_empty() {
            return Err(StudyError::Config("no dataset selected".into()));
        }
        if self.seeds_per_subject == 0 {
            return Err(StudyError::Config(
                "--seeds-per-subject must be at least 1".into(),
            ));
        }
        if self.steps == 0 {
            return Err(StudyError::Config("--steps must be at least 1".into()));
        }
        if self.subjects == Some(0) {
            return Err(StudyError::Config(
                "--subjects must be at least 1 (or left out for all subjects)".into(),
            ));
        }
        if let RuntimeChoice::Ipc(c) = &self.runtime {
            c.validate()?;
        }
        if let Some(list) = &self.schemes {
            if list.is_empty() {
                return Err(StudyError::Config(
                    "--schemes is empty: name at least one scheme (or leave it out for all)".into(),
                ));
            }
            let any_low = self.datasets.iter().any(|d| d.low_accuracy());
            for s in list {
                if !runner::schemes_for(any_low).contains(s) {
                    return Err(StudyError::Config(format!(
                        "--schemes {}: the switching schemes co-fb-sp and eeg-nb-sc run only on the low-accuracy set (bci2a); choose from {}",
                        s.name(),
                        runner::schemes_for(any_low)
                            .iter()
                            .map(|x| x.name())
                            .collect::<Vec<_>>()
                            .join(", ")
                    )));
                }
            }
        }
        Ok(())
    }
}

/// One dataset's share of a study.
#[derive(Debug, Clone)]
pub struct DatasetResults {
    pub source: DatasetSource,
    pub subjects: Vec<Subject>,
    pub rows: Vec<RunRow>,
    pub values: Vec<SubjectValue>,
    pub analysis: DatasetAnalysis,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PhaseTime {
    pub phase: String,
    pub seconds: f64,
}

#[derive(Debug, Clone)]
pub struct StudyResults {
    pub config: StudyConfig,
    pub machine: MachineSide,
    /// The configuration and training summary stored in each machine-side weights file (also
    /// when loaded from the cache); empty for the stand-ins. For REPORT.md's disclosure.
    pub machine_training: agents::MachineTraining,
    pub datasets: Vec<DatasetResults>,
    pub claims: Vec<claims::Claim>,
    pub timings: Vec<PhaseTime>,
    pub runtime: RuntimeSummary,
}

impl StudyResults {
    /// The dataset of the main comparison (the first that is not the low-accuracy set).
    pub fn main_set(&self) -> Option<&DatasetResults> {
        self.datasets.iter().find(|d| !d.source.low_accuracy())
    }
    pub fn low_set(&self) -> Option<&DatasetResults> {
        self.datasets.iter().find(|d| d.source.low_accuracy())
    }
}

/// A progress bar for a phase of `len` units (hidden when progress is off or stderr is not a
/// terminal).
pub fn bar(show: bool, len: u64, what: &str) -> indicatif::ProgressBar {
    if !show {
        return indicatif::ProgressBar::hidden();
    }
    let b = indicatif::ProgressBar::new(len);
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{prefix:>12} [{bar:40}] {pos}/{len} {msg} ({elapsed})",
    ) {
        b.set_style(style.progress_chars("=> "));
    }
    b.set_prefix(what.to_string());
    b
}

/// Run the whole study (without writing outputs; see [`report::write_all`]).
pub fn run_study(cfg: &StudyConfig) -> Result<StudyResults, StudyError> {
    cfg.validate()?;
    let mut timings = Vec::new();
    let t = Instant::now();
    let mut all_subjects = Vec::new();
    for d in &cfg.datasets {
        all_subjects.push(match cfg.agents {
            AgentChoice::StandIn => subjects::subjects(d, cfg.master_seed, cfg.subjects)?,
            AgentChoice::Real | AgentChoice::RealDqn => real::eeg_subjects(
                d,
                cfg.master_seed,
                &cfg.cache_dir,
                cfg.workers,
                cfg.progress,
                cfg.subjects,
            )?,
        });
    }
    timings.push(PhaseTime {
        phase: "subjects and calibration".into(),
        seconds: t.elapsed().as_secs_f64(),
    });
    let t = Instant::now();
    let choice = match cfg.agents {
        AgentChoice::Real => real::MachineChoice::Td3,
        AgentChoice::RealDqn => real::MachineChoice::Dqn,
        AgentChoice::StandIn => real::MachineChoice::Oracle,
    };
    let machine = real::machine_side(
        choice,
        cfg.master_seed,
        &cfg.cache_dir,
        &cfg.training,
        cfg.progress,
    )?;
    let machine_training = machine.training()?;
    timings.push(PhaseTime {
        phase: "TD3 role and blocker (train or load)".into(),
        seconds: t.elapsed().as_secs_f64(),
    });

    let ipc_runner = match &cfg.runtime {
        RuntimeChoice::InProcess => None,
        RuntimeChoice::Ipc(c) => Some(ipc::IpcRunner::new(c)?),
    };
    let (mut n_runs, mut run_seconds) = (0usize, 0.0f64);
    let mut datasets = Vec::new();
    for (d, subj) in cfg.datasets.iter().zip(all_subjects) {
        let t = Instant::now();
        let schemes: Vec<Scheme> = runner::schemes_for(d.low_accuracy())
            .into_iter()
            .filter(|s| cfg.schemes.as_ref().is_none_or(|l| l.contains(s)))
            .collect();
        let jobs = runner::jobs(subj.len(), &schemes, cfg.seeds_per_subject);
        let label = match ipc_runner {
            None => format!("runs {}", d.name()),
            Some(_) => format!("ipc runs {}", d.name()),
        };
        let pb = bar(cfg.progress, jobs.len() as u64, &label);
        let rows = match &ipc_runner {
            None => runner::run_all(&jobs, cfg.workers, &pb, |_, j| {
                runner::run_one(j, &subj, &machine, cfg.master_seed, cfg.steps)
            }),
            Some(r) => runner::run_all(&jobs, cfg.workers, &pb, |i, j| {
                r.run_one(d.name(), i, j, &subj, &machine, cfg.master_seed, cfg.steps)
            }),
        }?;
        pb.finish();
        let secs = t.elapsed().as_secs_f64();
        n_runs += jobs.len();
        run_seconds += secs;
        timings.push(PhaseTime {
            phase: format!("{label} ({} runs x {} steps)", jobs.len(), cfg.steps),
            seconds: secs,
        });
        let t = Instant::now();
        let values = analysis::subject_values(&rows);
        let a = analysis::analyse(d.name(), d.low_accuracy(), &schemes, &subj, &rows, &values);
        timings.push(PhaseTime {
            phase: format!("statistics {}", d.name()),
            seconds: t.elapsed().as_secs_f64(),
        });
        datasets.push(DatasetResults {
            source: d.clone(),
            subjects: subj,
            rows,
            values,
            analysis: a,
        });
    }
    let main = datasets
        .iter()
        .find(|d| !d.source.low_accuracy())
        .map(|d| &d.analysis);
    let low = datasets
        .iter()
        .find(|d| d.source.low_accuracy())
        .map(|d| &d.analysis);
    let claims = claims::claims(main, low);
    let runtime = match ipc_runner {
        None => RuntimeSummary {
            runtime: "in-process".into(),
            description: "every run by the in-process evaluator (copilot_core::Evaluator) on a worker thread of this process, the agents as trait objects".into(),
            runs: n_runs,
            run_seconds,
            ipc: None,
        },
        Some(r) => RuntimeSummary {
            runtime: "multi-process (iceoryx2)".into(),
            description: ipc::DESCRIPTION.into(),
            runs: n_runs,
            run_seconds,
            ipc: Some(r.finish()),
        },
    };
    Ok(StudyResults {
        config: cfg.clone(),
        machine,
        machine_training,
        datasets,
        claims,
        timings,
        runtime,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small(agents: AgentChoice, dir: &std::path::Path) -> StudyConfig {
        StudyConfig {
            datasets: vec![DatasetSource::SyntheticKaya, DatasetSource::SyntheticBci2a],
            master_seed: 3,
            seeds_per_subject: 1,
            steps: 200,
            out_dir: dir.to_path_buf(),
            workers: 2,
            progress: false,
            agents,
            cache_dir: dir.join("cache"),
            subjects: None,
            training: Training::default(),
            runtime: RuntimeChoice::InProcess,
            schemes: None,
        }
    }

    #[test]
    fn stand_in_study_writes_every_output_and_labels_its_agents() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = small(AgentChoice::StandIn, dir.path());
        let res = run_study(&cfg).unwrap();
        assert_eq!(res.datasets.len(), 2);
        assert_eq!(res.datasets[0].rows.len(), 12 * 2 * 6);
        assert_eq!(res.datasets[1].rows.len(), 9 * 2 * 8);
        let files = report::write_all(&res, dir.path(), "test", false).unwrap();
        for f in &files {
            assert!(f.exists(), "{}", f.display());
        }
        let names: Vec<String> = files
            .iter()
            .filter_map(|f| f.file_name().map(|n| n.to_string_lossy().into_owned()))
            .collect();
        for n in [
            "runs.csv",
            "summary.csv",
            "statistics.json",
            "REPORT.md",
            "metrics_kaya.png",
            "pvalues_bci2a_invisible.svg",
            "dindex_kaya.svg",
            "correlation_bci2a.png",
            "scores_kaya.png",
        ] {
            assert!(names.iter().any(|x| x == n), "{n} missing from {names:?}");
        }
        let report = std::fs::read_to_string(dir.path().join("REPORT.md")).unwrap();
        assert!(report.contains("Stand-in agents"));
        assert!(report.contains("NOT TD3"));
        assert!(!report.contains("TD3 (copilot_td3"));
        let tidy = std::fs::read_to_string(dir.path().join("summary.csv")).unwrap();
        assert!(tidy.starts_with("dataset,subject,env,scheme,metric,value\n"));
        // 21 subjects x 2 envs x schemes x metrics rows.
        let rows = tidy.lines().count() - 1;
        assert_eq!(rows, (12 * 6 + 9 * 8) * 2 * analysis::METRICS.len());
        let json: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(dir.path().join("statistics.json")).unwrap(),
        )
        .unwrap();
        assert_eq!(json["agents"]["td3_role_is_stand_in"], true);
        assert_eq!(json["claims"].as_array().unwrap().len(), 9);
        for section in [
            "### d-index, the paper's equations (Section 2.6)",
            "### d-index, tree model",
            "The two curves disagree",
            "### Scheme ranking under each rule",
            "### d-index values (Section 3.3)",
            "### Calibration of every subject",
            "(synthetic stand-in, not recordings)",
            "| verdict |",
        ] {
            assert!(report.contains(section), "REPORT.md lacks {section:?}");
        }
        let kaya = &json["datasets"][0]["analysis"]["dindex"][0];
        assert_eq!(kaya["paper"].as_array().unwrap().len(), 11);
        assert_eq!(kaya["tree"].as_array().unwrap().len(), 11);
        // Same seed, same numbers.
        let again = run_study(&cfg).unwrap();
        assert_eq!(report::runs_csv(&again), report::runs_csv(&res));
    }

    #[test]
    fn one_subject_gives_n_a_statistics_and_undecided_claims() {
        let dir = tempfile::tempdir().unwrap();
        let mut cfg = small(AgentChoice::StandIn, dir.path());
        cfg.subjects = Some(1);
        let res = run_study(&cfg).unwrap();
        report::write_all(&res, dir.path(), "test", false).unwrap();
        let report = std::fs::read_to_string(dir.path().join("REPORT.md")).unwrap();
        assert!(
            report.contains("Too few subjects for the statistics"),
            "{report}"
        );
        assert!(report.contains("+- n/a (n = 1)"));
        assert!(
            !report.contains("+- 0.00 |"),
            "an SD of one subject printed as 0"
        );
        let json: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(dir.path().join("statistics.json")).unwrap(),
        )
        .unwrap();
        let a = &json["datasets"][0]["analysis"];
        for m in a["pvalues"].as_array().unwrap() {
            for row in m["p"].as_array().unwrap() {
                assert!(row.as_array().unwrap().iter().all(|p| p.is_null()), "{m}");
            }
        }
        assert!(a["summaries"][0]["summary"]["sd"].is_null());
        assert!(a["correlations"]
            .as_array()
            .unwrap()
            .iter()
            .all(|c| c["r"].is_null()));
        for c in json["claims"].as_array().unwrap() {
            let text = c["claim"].as_str().unwrap();
            if text.contains("Wilcoxon") || text.contains("correlated") {
                assert!(c["holds"].is_null(), "{c}");
            }
        }
    }

    #[test]
    fn schemes_choose_the_runs_and_undecide_what_needs_the_others() {
        let dir = tempfile::tempdir().unwrap();
        let mut cfg = small(AgentChoice::StandIn, dir.path());
        cfg.subjects = Some(3);
        cfg.schemes = Some(vec![Scheme::CoFb, Scheme::EegNb]);
        let res = run_study(&cfg).unwrap();
        for d in &res.datasets {
            assert_eq!(d.analysis.schemes, vec![Scheme::EegNb, Scheme::CoFb]);
            assert_eq!(d.rows.len(), 3 * 2 * 2);
        }
        let best = &res.claims[0];
        assert!(best.claim.starts_with("Co-FB significantly outperforms"));
        assert_eq!(best.holds, None, "{best:?}");
        assert!(best.evidence.contains("not run: TD3"), "{best:?}");
        // A switching scheme without the low-accuracy set, or an empty list, is refused.
        cfg.datasets = vec![DatasetSource::SyntheticKaya];
        cfg.schemes = Some(vec![Scheme::CoFbSp]);
        let e = run_study(&cfg).unwrap_err().to_string();
        assert!(e.contains("co-fb-sp") && e.contains("low-accuracy"), "{e}");
        cfg.schemes = Some(Vec::new());
        assert!(matches!(run_study(&cfg), Err(StudyError::Config(_))));
    }

    #[test]
    fn bad_configuration_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let mut cfg = small(AgentChoice::StandIn, dir.path());
        cfg.steps = 0;
        assert!(matches!(run_study(&cfg), Err(StudyError::Config(_))));
        let mut cfg = small(AgentChoice::Real, dir.path());
        cfg.datasets = vec![DatasetSource::Files {
            kind: copilot_eeg_files::discover::Dataset::Kaya,
            path: dir.path().join("missing"),
        }];
        let e = run_study(&cfg).unwrap_err().to_string();
        assert!(e.contains("missing"), "{e}");
    }
}
