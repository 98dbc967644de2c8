//! `copilot reproduce --ipc`: every run of the study through the multi-process runtime.
//!
//! A run is one lockstep `copilot run` (the library's step loop as the orchestrator, the four
//! role processes over iceoryx2) started with a launch file written for that run: the
//! environment; the human replaying the subject's calibration artifact (or the scripted stand-in
//! with the subject's accuracies); the TD3 role with the trained TD3 or DQN weights (or the
//! oracle); the blocker with its trained weights (or the wall rule). The artifacts are the very
//! files the in-process agents were loaded from or saved to, and `copilot run --seed` gets the
//! run's base seed, from which each role derives its stream exactly as the in-process agents'
//! seeds are derived, so the recorded steps are the evaluator's (tests/tests/study_ipc.rs).
//!
//! Every run has its own service prefix (`copilot/<prefix>-<dataset>-<index>/`); `copilot run`
//! stops its processes and removes the run's iceoryx2 resources when it ends. This module is the
//! study's only contact with the runtime, through the `copilot run --launch --record` contract
//! and the run file it writes.

use super::agents::{BlockerSpec, HumanSpec, MachineSide, MachineSpec};
use super::runner::{self, Job, RunRow};
use super::subjects::Subject;
use super::StudyError;
use copilot_core::metrics::Metrics;
use copilot_env::EnvVariant;
use copilot_protocol::seed;
use copilot_protocol::services::RunName;
use copilot_runfile::latency::Latency;
use copilot_runfile::recorder::read_all;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::time::Instant;

/// What the report says about this runtime.
pub const DESCRIPTION: &str = "every run is one lockstep `copilot run` (the orchestrator's step loop) with four role processes (`copilot role env|human|td3|blocker`) started from a launch file naming the same artifacts and seeds as the in-process agents";

/// The processes of one run besides the orchestrator (a fifth, the EEG source, runs in front of
/// an online human).
pub const ROLE_PROCESSES: u32 = 4;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IpcConfig {
    /// The `copilot` executable that runs each run (`copilot run`); the role binaries sit
    /// beside it.
    pub copilot: PathBuf,
    /// Run names are `<prefix>-<dataset>-<index>`.
    pub run_prefix: String,
    /// Replayed EEG subjects decode online instead: each such run adds the EEG source process
    /// (`copilot role eeg`), which streams the calibration's raw windows, and the human runs
    /// the calibration's decoders on them (`--mode online`). The runs equal the replayed ones.
    #[serde(default)]
    pub online: bool,
}

impl IpcConfig {
    pub fn validate(&self) -> Result<(), StudyError> {
        if !self.copilot.is_file() {
            return Err(StudyError::Config(format!(
                "--ipc: the copilot executable {} does not exist",
                self.copilot.display()
            )));
        }
        // The longest run name of a study must still be a valid run name.
        RunName::new(&format!("{}-eegmmidb-99999999", self.run_prefix)).map_err(|e| {
            StudyError::Config(format!(
                "--ipc run prefix '{}': {e} (the prefix may have at most 47 characters)",
                self.run_prefix
            ))
        })?;
        Ok(())
    }
}

/// What the multi-process runs measured, over every run of the study.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct IpcStats {
    pub runs: u64,
    pub steps: u64,
    pub processes_per_run: u32,
    /// Sum over the runs of each `copilot run`'s wall time (start-up, steps, shutdown).
    pub run_process_seconds: f64,
    /// Steps with latency timestamps (step 0 of each run, which includes start-up, excluded).
    pub latency_steps: u64,
    /// State published -> its action received by the environment.
    pub end_to_end_p50_us: f64,
    pub end_to_end_p99_us: f64,
    pub end_to_end_max_us: f64,
    /// State published -> next state published (the lockstep cycle).
    pub step_p50_us: f64,
    pub step_p99_us: f64,
    /// Frames counted by the runtime (all 0 in a healthy lockstep run).
    pub deadline_misses: u64,
    pub malformed_frames: u64,
    pub late_frames: u64,
    /// Every stage of the step loop (as `copilot report --json` prints it).
    pub latency: serde_json::Value,
}

#[derive(Debug, Clone, Copy, Default)]
struct Totals {
    runs: u64,
    steps: u64,
    seconds: f64,
    misses: u64,
    malformed: u64,
    late: u64,
}

/// Runs study jobs through `copilot run`; collects their latency.
pub struct IpcRunner {
    cfg: IpcConfig,
    /// Launch and run files while a run is in flight (removed after each run and at the end).
    dir: PathBuf,
    latency: Mutex<Latency>,
    totals: Mutex<Totals>,
}

#[derive(Serialize)]
struct LaunchToml {
    roles: BTreeMap<&'static str, RoleToml>,
}

#[derive(Serialize)]
struct RoleToml {
    command: Vec<String>,
}

fn utf8(p: &Path) -> Result<String, StudyError> {
    p.to_str().map(str::to_string).ok_or_else(|| {
        StudyError::Config(format!(
            "{}: the multi-process runtime passes artifact paths on a command line and needs them in UTF-8; use a --cache directory with a UTF-8 path",
            p.display()
        ))
    })
}

/// One role started as `copilot role <name>`: the `copilot` that runs the study has every role
/// in it, so the study needs no other build.
fn role(name: &str, extra: &[String]) -> RoleToml {
    let mut command = vec![
        "{bin_dir}/copilot".into(),
        "role".into(),
        name.into(),
        "--run".into(),
        "{run}".into(),
        "--seed".into(),
        "{seed}".into(),
    ];
    command.extend_from_slice(extra);
    RoleToml { command }
}

/// The `copilot run` command line (after the program) of one study run: lockstep, `launch`'s
/// roles, the run's seed, recorded to `record`. The run is built by `copilot run`'s plan, as
/// every run is (the CLI's tests parse these words into it).
pub fn run_args(
    launch: &Path,
    scheme: copilot_core::Scheme,
    env: EnvVariant,
    steps: u64,
    seed: u64,
    run: &RunName,
    record: &Path,
) -> Vec<std::ffi::OsString> {
    let mut v: Vec<std::ffi::OsString> = vec!["run".into(), "--launch".into(), launch.into()];
    for w in [
        "--scheme",
        scheme.name(),
        "--env",
        env.name(),
        "--steps",
        &steps.to_string(),
        "--seed",
        &seed.to_string(),
        "--run",
        run.as_str(),
        "--record",
    ] {
        v.push(w.into());
    }
    v.push(record.into());
    v
}

impl IpcRunner {
    pub fn new(cfg: &IpcConfig) -> Result<IpcRunner, StudyError> {
        cfg.validate()?;
        let dir = std::env::temp_dir().join(format!("copilot-study-{}", cfg.run_prefix));
        // 0700: the study's run files hold the decoded EEG of every run.
        copilot_protocol::artifact::create_private_dir_all(&dir).map_err(|e| {
            StudyError::Write {
                path: dir.clone(),
                detail: e.to_string(),
            }
        })?;
        Ok(IpcRunner {
            cfg: cfg.clone(),
            dir,
            latency: Mutex::new(Latency::new()),
            totals: Mutex::new(Totals::default()),
        })
    }

    /// The calibration artifact of a replayed subject: its cache file, or (for a calibration
    /// that exists only in memory) a copy written for the run.
    fn calibration_file(&self, subj: &Subject) -> Result<PathBuf, StudyError> {
        if let Some(f) = &subj.calibration_file {
            return Ok(f.clone());
        }
        let HumanSpec::Replay(cal) = &subj.human else {
            return Err(StudyError::Internal(format!(
                "subject {} has no calibration",
                subj.id
            )));
        };
        let path = self.dir.join(format!("{}.calb", subj.id));
        if !path.exists() {
            cal.save(&path).map_err(|e| StudyError::Write {
                path: path.clone(),
                detail: e.to_string(),
            })?;
        }
        Ok(path)
    }

    /// The launch file of one run: every role's command line with this subject's and
    /// environment's artifacts.
    fn launch_text(
        &self,
        subj: &Subject,
        machine: &MachineSide,
        env: EnvVariant,
    ) -> Result<String, StudyError> {
        let s = |v: &str| v.to_string();
        let mut roles = BTreeMap::new();
        roles.insert("env", role("env", &[s("--env"), s("{env}")]));
        let human = match &subj.human {
            HumanSpec::Scripted { acc_fc, acc_bp } => vec![
                s("--mode"),
                s("scripted"),
                s("--acc-fc"),
                // f64 Display prints the shortest text that parses back to the same bits.
                acc_fc.to_string(),
                s("--acc-bp"),
                acc_bp.to_string(),
            ],
            HumanSpec::Replay(_) => {
                let cal = utf8(&self.calibration_file(subj)?)?;
                if self.cfg.online {
                    roles.insert("eeg", role("eeg", &[s("--artifact"), cal.clone()]));
                }
                let mode = if self.cfg.online { "online" } else { "replay" };
                vec![s("--mode"), s(mode), s("--artifact"), cal]
            }
        };
        roles.insert("human", role("human", &human));
        let weights = |what: &str| -> Result<String, StudyError> {
            let files = machine.machine_files.as_ref().ok_or_else(|| {
                StudyError::Unavailable(format!(
                    "--ipc: the {what} weights exist only in memory; the multi-process runtime needs their file"
                ))
            })?;
            utf8(files.get(env))
        };
        let td3 = match &machine.machine {
            MachineSpec::Oracle => vec![s("--policy"), s("oracle")],
            MachineSpec::Td3 { .. } => {
                vec![s("--policy"), s("weights"), s("--weights"), weights("TD3")?]
            }
            MachineSpec::Dqn { .. } => {
                vec![s("--policy"), s("dqn"), s("--weights"), weights("DQN")?]
            }
        };
        roles.insert("td3", role("td3", &td3));
        let blocker = match &machine.blocker {
            BlockerSpec::Wall => vec![s("--model"), s("wall")],
            BlockerSpec::Net { .. } => {
                let files = machine.blocker_files.as_ref().ok_or_else(|| {
                    StudyError::Unavailable(
                        "--ipc: the blocker weights exist only in memory; the multi-process runtime needs their file".into(),
                    )
                })?;
                vec![
                    s("--model"),
                    s("weights"),
                    s("--weights"),
                    utf8(files.get(env))?,
                ]
            }
        };
        roles.insert("blocker", role("blocker", &blocker));
        toml::to_string(&LaunchToml { roles })
            .map_err(|e| StudyError::Internal(format!("writing a launch file: {e}")))
    }

    /// Execute job `index` of `dataset` as one multi-process run.
    #[allow(clippy::too_many_arguments)]
    pub fn run_one(
        &self,
        dataset: &str,
        index: usize,
        job: &Job,
        subjects: &[Subject],
        machine: &MachineSide,
        master: u64,
        steps: u64,
    ) -> Result<RunRow, StudyError> {
        // `copilot reproduce --ipc` catches SIGINT/SIGTERM so that the study ends through
        // here and its work folder is removed (by Drop) instead of left behind.
        if copilot_ipc::signals::shutdown_requested() {
            return Err(StudyError::Interrupted);
        }
        let subj = runner::subject_of(job, subjects)?;
        let base = runner::run_seed(master, &subj.dataset, job.subject, job.rep, job.env);
        let env_seed = seed::derive(base, "env");
        let name = format!("{}-{dataset}-{index}", self.cfg.run_prefix);
        let run = RunName::new(&name).map_err(|e| StudyError::Config(e.to_string()))?;
        let what = format!(
            "multi-process run {run} ({}, {}, {}, repetition {})",
            subj.id,
            job.env.name(),
            job.scheme.name(),
            job.rep
        );
        let launch = self.dir.join(format!("{run}.toml"));
        let record = self.dir.join(format!("{run}.run"));
        copilot_protocol::artifact::write_atomic(
            &launch,
            self.launch_text(subj, machine, job.env)?.as_bytes(),
        )
        .map_err(|e| StudyError::Write {
            path: launch.clone(),
            detail: e.to_string(),
        })?;
        let t = Instant::now();
        let out = Command::new(&self.cfg.copilot)
            .args(run_args(
                &launch, job.scheme, job.env, steps, base, &run, &record,
            ))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .output();
        let seconds = t.elapsed().as_secs_f64();
        let _ = std::fs::remove_file(&launch);
        let file = match out {
            Err(e) => Err(format!("starting {}: {e}", self.cfg.copilot.display())),
            Ok(o) if !o.status.success() => {
                let err = String::from_utf8_lossy(&o.stderr);
                let tail: Vec<&str> = err.lines().rev().take(12).collect();
                Err(format!(
                    "`copilot run` failed ({}):\n{}",
                    o.status,
                    tail.into_iter().rev().collect::<Vec<_>>().join("\n")
                ))
            }
            Ok(_) => read_all(&record).map_err(|e| format!("reading its run file: {e}")),
        };
        let _ = std::fs::remove_file(&record);
        if file.is_err() && copilot_ipc::signals::shutdown_requested() {
            // The run failed because the same Ctrl-C reached it too.
            return Err(StudyError::Interrupted);
        }
        let file = file.map_err(|e| StudyError::Unavailable(format!("{what}: {e}")))?;
        if let Some(d) = &file.damaged {
            return Err(StudyError::Unavailable(format!(
                "{what}: damaged run file: {d}"
            )));
        }
        let summary = file.summary.ok_or_else(|| {
            StudyError::Unavailable(format!("{what}: the run file has no summary"))
        })?;
        let in_order = file
            .steps
            .iter()
            .enumerate()
            .all(|(i, r)| r.record.step == i as u64);
        if file.steps.len() as u64 != steps || !in_order {
            return Err(StudyError::Unavailable(format!(
                "{what}: recorded {} steps, expected steps 0..{steps} in order",
                file.steps.len()
            )));
        }
        let records: Vec<_> = file.steps.iter().map(|r| r.record).collect();
        let mut metrics = Metrics::default();
        for r in &records {
            metrics.add(&r.decision, &r.info);
        }
        if let Ok(mut l) = self.latency.lock() {
            for r in &file.steps {
                l.add(r);
            }
        }
        if let Ok(mut t) = self.totals.lock() {
            t.runs += 1;
            t.steps += steps;
            t.seconds += seconds;
            t.misses += summary.misses.iter().sum::<u64>();
            t.malformed += summary.malformed.iter().sum::<u64>();
            t.late += summary.late.iter().sum::<u64>();
        }
        Ok(runner::row_of(job, subj, env_seed, &records, metrics))
    }

    /// The latency and frame counts over every run so far; removes the working directory.
    pub fn finish(self) -> IpcStats {
        let t = self.totals.lock().map(|t| *t).unwrap_or_default();
        let (lat, json) = match self.latency.lock() {
            Ok(l) => {
                let q = |stage: &str, q: f64| {
                    l.histogram(stage)
                        .filter(|h| !h.is_empty())
                        .map_or(f64::NAN, |h| h.value_at_quantile(q) as f64 / 1000.0)
                };
                (
                    [
                        q("end-to-end", 0.5),
                        q("end-to-end", 0.99),
                        q("end-to-end", 1.0),
                        q("step", 0.5),
                        q("step", 0.99),
                    ],
                    (l.steps, l.json()),
                )
            }
            Err(_) => ([f64::NAN; 5], (0, serde_json::Value::Null)),
        };
        IpcStats {
            runs: t.runs,
            steps: t.steps,
            processes_per_run: ROLE_PROCESSES + u32::from(self.cfg.online),
            run_process_seconds: t.seconds,
            latency_steps: json.0,
            end_to_end_p50_us: lat[0],
            end_to_end_p99_us: lat[1],
            end_to_end_max_us: lat[2],
            step_p50_us: lat[3],
            step_p99_us: lat[4],
            deadline_misses: t.misses,
            malformed_frames: t.malformed,
            late_frames: t.late,
            latency: json.1,
        }
    }
}

impl Drop for IpcRunner {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agents::VariantFiles;
    use crate::subjects::{subjects, DatasetSource};

    /// A runner with a prefix (and so a work folder) of this test's own: `tag` names the test.
    fn runner(dir: &Path, tag: &str) -> IpcRunner {
        let exe = dir.join("copilot");
        std::fs::write(&exe, b"").unwrap();
        IpcRunner::new(&IpcConfig {
            copilot: exe,
            run_prefix: format!("unit{}{tag}", std::process::id()),
            online: false,
        })
        .unwrap()
    }

    #[test]
    fn launch_files_name_the_subjects_agents_and_artifacts() {
        let dir = tempfile::tempdir().unwrap();
        let r = runner(dir.path(), "launch");
        let subj = subjects(&DatasetSource::SyntheticKaya, 2, Some(1)).unwrap();
        let text = r
            .launch_text(&subj[0], &MachineSide::stand_ins(), EnvVariant::Visible)
            .unwrap();
        let f = copilot_runtime::launcher::LaunchFile::parse(&text, "test").unwrap();
        let human = &f.roles["human"].command;
        let HumanSpec::Scripted { acc_fc, .. } = subj[0].human else {
            panic!()
        };
        let i = human.iter().position(|a| a == "--acc-fc").unwrap();
        assert_eq!(human[i + 1].parse::<f64>().unwrap(), acc_fc);
        assert!(f.roles["td3"].command.contains(&"oracle".to_string()));
        assert!(f.roles["blocker"].command.contains(&"wall".to_string()));
        assert_eq!(
            f.roles["env"].command[..3],
            ["{bin_dir}/copilot", "role", "env"]
        );

        // Trained agents: the files of the run's environment variant.
        let mut m = MachineSide::stand_ins();
        m.blocker_files = Some(VariantFiles {
            visible: dir.path().join("b-vis.blkw"),
            invisible: dir.path().join("b-inv.blkw"),
        });
        use copilot_nn::{Activation, Mlp};
        let mut rng = seed::rng(1);
        let mlp = Mlp::new(&[8, 1], Activation::Relu, Activation::Identity, &mut rng).unwrap();
        let net = copilot_blocker::BlockerNet::from_mlp(mlp, 0.5);
        m.blocker = BlockerSpec::Net {
            visible: Box::new(net.clone()),
            invisible: Box::new(net),
        };
        let text = r.launch_text(&subj[0], &m, EnvVariant::Invisible).unwrap();
        assert!(text.contains("b-inv.blkw") && !text.contains("b-vis.blkw"));
        // Weights without a file are refused with a clear error.
        m.blocker_files = None;
        let e = r
            .launch_text(&subj[0], &m, EnvVariant::Invisible)
            .unwrap_err();
        assert!(e.to_string().contains("only in memory"), "{e}");
    }

    #[test]
    fn a_missing_executable_or_bad_prefix_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let c = IpcConfig {
            copilot: dir.path().join("nope"),
            run_prefix: "p".into(),
            online: false,
        };
        assert!(c.validate().unwrap_err().to_string().contains("nope"));
        let exe = dir.path().join("copilot");
        std::fs::write(&exe, b"").unwrap();
        let c = IpcConfig {
            copilot: exe,
            run_prefix: "bad/prefix".into(),
            online: false,
        };
        assert!(matches!(c.validate(), Err(StudyError::Config(_))));
    }

    #[test]
    fn a_failing_run_names_the_run_and_cleans_up() {
        let dir = tempfile::tempdir().unwrap();
        let r = runner(dir.path(), "fail");
        let work = r.dir.clone();
        assert!(work.is_dir());
        let subj = subjects(&DatasetSource::SyntheticKaya, 2, Some(1)).unwrap();
        let job = Job {
            subject: 0,
            env: EnvVariant::Visible,
            scheme: copilot_core::Scheme::CoFb,
            rep: 0,
        };
        // An empty file is not an executable.
        let e = r
            .run_one("kaya", 3, &job, &subj, &MachineSide::stand_ins(), 1, 10)
            .unwrap_err()
            .to_string();
        assert!(e.contains("-kaya-3") && e.contains("co-fb"), "{e}");
        let stats = r.finish();
        assert_eq!(stats.runs, 0);
        assert!(!work.exists());
    }
}
