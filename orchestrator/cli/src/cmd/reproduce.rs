//! `copilot reproduce`: the whole study in one command (see docs/STUDY.md).

use super::dataset_arg::DatasetArg;
use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use copilot_runfile::json::write_json;
use copilot_runtime::launcher;
use copilot_runtime::role_command;
use copilot_study::ipc::IpcConfig;
use copilot_study::report::{statistics_json, write_all};
use copilot_study::subjects::DatasetSource;
use copilot_study::{run_study, AgentChoice, RuntimeChoice, StudyConfig, StudyResults, Training};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Debug, Args)]
pub struct ReproduceArgs {
    /// Output directory for CSVs, JSON, figures and REPORT.md.
    #[arg(long, default_value = "results")]
    pub out: PathBuf,
    /// Where the subjects come from.
    #[arg(long, value_enum, default_value_t = DatasetArg::Synthetic)]
    pub dataset: DatasetArg,
    /// Directory of the recordings (for kaya, bci2a, eegmmidb).
    #[arg(long)]
    pub path: Option<PathBuf>,
    /// Master seed; every run's seeds derive from it.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Repetitions (different seeds) per subject, environment and scheme.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub seeds_per_subject: u32,
    /// Steps per run.
    #[arg(long, default_value_t = 1000, value_parser = super::output::step_count, allow_negative_numbers = true)]
    pub steps: u64,
    /// Worker threads for the runs (with --ipc: concurrent multi-process runs).
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u64).range(1..=256))]
    pub workers: u64,
    /// Only the first N subjects of each dataset (default: all).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub subjects: Option<u64>,
    /// Run every run through the multi-process runtime (one lockstep `copilot run` with the four
    /// role processes over iceoryx2 per run) instead of the in-process evaluator; the per-run
    /// results are identical.
    #[arg(long)]
    pub ipc: bool,
    /// With --ipc: run names are <prefix>-<dataset>-<index> (default: s<pid>).
    #[arg(long, requires = "ipc")]
    pub ipc_prefix: Option<String>,
    /// With --ipc: how the EEG subjects' human decodes. replay: the calibration's out-of-fold
    /// outputs; online: an EEG source process streams each calibration's raw windows and the
    /// human decodes every one in the loop (five role processes per run). runs.csv is the same.
    #[arg(long, value_enum, default_value_t = super::run::HumanArg::Replay, requires = "ipc")]
    pub human: super::run::HumanArg,
    /// Training configuration of the TD3 role and the blocker ([td3], [dqn], [blocker] tables
    /// as in config/td3.toml; default: the built-in defaults).
    #[arg(long)]
    pub train_config: Option<PathBuf>,
    /// Also write the statistics JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
    /// Agents: trained (EEG human, TD3, learned blocker), trained-dqn (the DQN control in the
    /// TD3 role), stand-in (scripted human, oracle, wall rule); the same words as `copilot run
    /// --agents`.
    #[arg(long, value_enum, default_value_t = AgentsArg::Trained)]
    pub agents: AgentsArg,
    // --cache: the default run's TD3, blocker and subject 1 are the study's of master seed 1,
    // made once for both commands.
    #[command(flatten)]
    pub cache: super::cache_arg::CacheArg,
    /// Only these schemes, comma-separated (td3, eeg-nb, eeg-fb, co-nb, co-ppb, co-fb; co-fb-sp
    /// and eeg-nb-sc on the low-accuracy set); default: all. Claims about a scheme not run are
    /// undecided.
    #[arg(long, value_delimiter = ',')]
    pub schemes: Option<Vec<copilot_core::scheme::Scheme>>,
    /// Instead of the study: a session folder of `copilot session`; every block's run is
    /// re-decided and checked (complete, every step, every decision as recorded).
    #[arg(long, conflicts_with_all = ["ipc", "path", "schemes", "subjects", "train_config"])]
    pub session: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum AgentsArg {
    #[value(alias = "real")]
    Trained,
    #[value(alias = "real-dqn")]
    TrainedDqn,
    StandIn,
}

/// The default roles' programs exist: refused once, before any of the concurrent runs starts.
fn ensure_role_binaries() -> Result<()> {
    let bins = launcher::bin_dir();
    role_command::ensure_role_binaries(&role_command::default_commands(&bins, "visible")?, &bins)?;
    Ok(())
}

pub fn run(a: ReproduceArgs) -> Result<()> {
    if let Some(dir) = &a.session {
        return super::session_folder::verify(dir, a.json.as_deref());
    }
    let start = Instant::now();
    let cfg = study_config(&a, datasets(&a)?)?;
    let res = run_study(&cfg)?;
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    let mut written = write_all(&res, &a.out, &command, !a.quiet)
        .with_context(|| format!("writing the study outputs to {}", a.out.display()))?;
    written.extend(parquet_tables(&a.out)?);
    if let Some(p) = &a.json {
        write_json(p, &statistics_json(&res))?;
    }
    print_outcome(&res, written.len(), &a.out, start);
    Ok(())
}

/// The datasets `--dataset` and `--path` name.
fn datasets(a: &ReproduceArgs) -> Result<Vec<DatasetSource>> {
    Ok(match (a.dataset, &a.path) {
        (DatasetArg::Synthetic, None) => {
            vec![DatasetSource::SyntheticKaya, DatasetSource::SyntheticBci2a]
        }
        (DatasetArg::Synthetic, Some(p)) => bail!(
            "--path {} given with --dataset synthetic: the synthetic presets need no files; \
             choose --dataset kaya|bci2a|eegmmidb to read recordings",
            p.display()
        ),
        (kind, path) => match (kind.real(), path) {
            (Some(kind), Some(p)) => vec![DatasetSource::Files {
                kind,
                path: p.clone(),
            }],
            (kind, _) => bail!(
                "--dataset {} needs --path DIR with the recordings (e.g. --dataset eegmmidb --path tests/data/eegmmidb/S001)",
                kind.map_or("synthetic", |k| k.name())
            ),
        },
    })
}

/// The study the arguments ask for.
fn study_config(a: &ReproduceArgs, datasets: Vec<DatasetSource>) -> Result<StudyConfig> {
    Ok(StudyConfig {
        datasets,
        master_seed: a.seed,
        seeds_per_subject: a.seeds_per_subject,
        steps: a.steps,
        out_dir: a.out.clone(),
        workers: usize::try_from(a.workers).unwrap_or(2),
        progress: !a.quiet,
        agents: match a.agents {
            AgentsArg::Trained => AgentChoice::Real,
            AgentsArg::TrainedDqn => AgentChoice::RealDqn,
            AgentsArg::StandIn => AgentChoice::StandIn,
        },
        cache_dir: a.cache.path(),
        subjects: a.subjects.map(|n| usize::try_from(n).unwrap_or(usize::MAX)),
        training: {
            let c = super::train::load_configs(a.train_config.as_deref())?;
            Training {
                td3: c.td3,
                dqn: c.dqn,
                blocker: c.blocker,
            }
        },
        schemes: a.schemes.clone(),
        runtime: if a.ipc {
            let copilot = std::env::current_exe()
                .context("locating the copilot executable for the multi-process runs")?;
            ensure_role_binaries()?;
            // An interrupted study stops between runs and cleans its work folder up.
            copilot_ipc::signals::install();
            RuntimeChoice::Ipc(IpcConfig {
                copilot,
                run_prefix: a
                    .ipc_prefix
                    .clone()
                    .unwrap_or_else(|| format!("s{}", std::process::id())),
                online: a.human == super::run::HumanArg::Online,
            })
        } else {
            RuntimeChoice::InProcess
        },
    })
}

/// The closing lines: what was written, the agents and runtime, each claim's verdict.
fn print_outcome(res: &StudyResults, files: usize, out: &Path, start: Instant) {
    outln!(
        "reproduction finished in {:.1} s: {} files in {} (REPORT.md, runs.csv/.parquet, summary.csv/.parquet, statistics.json, figures)",
        start.elapsed().as_secs_f64(),
        files,
        out.display()
    );
    outln!(
        "TD3 role: {} | blocker: {}",
        res.machine.machine.kind(),
        res.machine.blocker.kind()
    );
    let rt = &res.runtime;
    match &rt.ipc {
        None => outln!(
            "runtime: {} ({} runs in {:.1} s)",
            rt.runtime, rt.runs, rt.run_seconds
        ),
        Some(i) => outln!(
            "runtime: {} ({} runs in {:.1} s; end-to-end latency p50 {:.1} us, p99 {:.1} us; deadline misses {})",
            rt.runtime, rt.runs, rt.run_seconds, i.end_to_end_p50_us, i.end_to_end_p99_us, i.deadline_misses
        ),
    }
    for c in &res.claims {
        let h = match c.holds {
            Some(true) => "holds",
            Some(false) => "DOES NOT HOLD",
            None => "undecided",
        };
        outln!("  [{h}] {}", c.claim);
    }
}

/// `runs.parquet` and `summary.parquet` beside the CSVs, typed column by column by
/// `copilot-export --tables` (Arrow and Parquet live in that binary, not in `copilot`). Without
/// that binary the study is complete all the same: the note says how to get the Parquet files.
fn parquet_tables(out: &Path) -> Result<Vec<PathBuf>> {
    let csvs = [out.join("runs.csv"), out.join("summary.csv")];
    let exe = match super::sibling::find("export") {
        Ok(exe) => exe,
        Err(e) => {
            outln!("note: runs.parquet and summary.parquet not written: {e:#}; then `copilot export --tables {} {}`", csvs[0].display(), csvs[1].display());
            return Ok(Vec::new());
        }
    };
    let st = std::process::Command::new(&exe)
        .arg("--tables")
        .args(&csvs)
        .stdout(std::process::Stdio::null())
        .status()
        .with_context(|| format!("starting {}", exe.display()))?;
    if !st.success() {
        bail!(
            "{} --tables failed ({st}) on the study's CSV tables in {}",
            exe.display(),
            out.display()
        );
    }
    Ok(csvs.iter().map(|c| c.with_extension("parquet")).collect())
}
