//! Every run of a study: subjects x environment x scheme x repetition, executed by the in-process
//! evaluator (or, with `--ipc`, by the multi-process runtime: [`super::ipc`]) on a small pool of
//! worker threads. Both produce the same step records, and [`row_of`] turns them into a row.
//!
//! Seeds: a run's environment and agent streams derive from the master seed, the dataset, the
//! subject and the repetition, never from the scheme, so every scheme of a subject faces the
//! same targets and the same decoder noise (a paired comparison, which the Wilcoxon test needs).

use super::agents::MachineSide;
use super::scores::Scores;
use super::subjects::Subject;
use super::StudyError;
use copilot_core::decision_tree::TreeConfig;
use copilot_core::evaluator::{EvalConfig, Evaluator, StepRecord};
use copilot_core::metrics::Metrics;
use copilot_core::scheme::Scheme;
use copilot_env::{EnvConfig, EnvVariant};
use copilot_protocol::geometry::closer_moves;
use copilot_protocol::seed;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;

/// One run to execute.
#[derive(Debug, Clone, PartialEq)]
pub struct Job {
    pub subject: usize,
    pub env: EnvVariant,
    pub scheme: Scheme,
    pub rep: u32,
}

/// The result of one run: the paper's metrics plus what the d-index needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRow {
    pub dataset: String,
    pub subject: String,
    pub env: EnvVariant,
    pub scheme: Scheme,
    pub rep: u32,
    pub env_seed: u64,
    pub metrics: Metrics,
    pub scores: Scores,
    /// Fraction of steps whose TD3-role action differed from the human's intended move: the
    /// measured disparity d of this run, the one the d-index uses (the tree compares moves: a
    /// TD3 action that is another shortest-path move still disagrees with the decoders).
    pub disparity: f64,
    /// Fraction of steps whose TD3-role action was not a shortest-path move towards the human's
    /// goal: disparity with the intent read as the set of equally good moves.
    pub disparity_shortest: f64,
    /// Fraction of steps whose executed move was the intended one.
    pub exec_accuracy: f64,
    /// Fraction of steps whose executed move was a shortest-path move towards the human's goal.
    pub exec_accuracy_shortest: f64,
    /// Fraction of steps whose fused EEG decision a_pp was the intended one.
    pub a_pp_accuracy: f64,
}

/// The schemes a dataset runs: the six of the main comparison, plus the two switching schemes on
/// the low-accuracy set (Section 3.4).
pub fn schemes_for(low_accuracy: bool) -> Vec<Scheme> {
    let mut v = Scheme::MAIN.to_vec();
    if low_accuracy {
        v.push(Scheme::CoFbSp);
        v.push(Scheme::EegNbSc);
    }
    v
}

pub const ENVS: [EnvVariant; 2] = [EnvVariant::Visible, EnvVariant::Invisible];

/// The seed of a subject's repetition in one environment (shared by all its schemes).
pub fn run_seed(master: u64, dataset: &str, subject: usize, rep: u32, env: EnvVariant) -> u64 {
    let s = seed::derive_index(master, &format!("subject:{dataset}"), subject as u64);
    let r = seed::derive_index(s, "rep", u64::from(rep));
    seed::derive(r, env.name())
}

pub fn jobs(n_subjects: usize, schemes: &[Scheme], reps: u32) -> Vec<Job> {
    let mut out = Vec::new();
    for subject in 0..n_subjects {
        for env in ENVS {
            for &scheme in schemes {
                for rep in 0..reps {
                    out.push(Job {
                        subject,
                        env,
                        scheme,
                        rep,
                    });
                }
            }
        }
    }
    out
}

/// The subject of a job.
pub fn subject_of<'a>(job: &Job, subjects: &'a [Subject]) -> Result<&'a Subject, StudyError> {
    subjects
        .get(job.subject)
        .ok_or_else(|| StudyError::Internal(format!("no subject {}", job.subject)))
}

/// Execute one run in-process.
pub fn run_one(
    job: &Job,
    subjects: &[Subject],
    machine: &MachineSide,
    master: u64,
    steps: u64,
) -> Result<RunRow, StudyError> {
    let subj = subject_of(job, subjects)?;
    let base = run_seed(master, &subj.dataset, job.subject, job.rep, job.env);
    let mut human = subj.human.build(seed::derive(base, "human"))?;
    let mut td3 = machine.machine.build(job.env, seed::derive(base, "td3"));
    let mut blocker = machine.blocker.build(job.env);
    let env_seed = seed::derive(base, "env");
    let cfg = EvalConfig {
        scheme: job.scheme,
        env: EnvConfig::new(job.env),
        steps,
        env_seed,
        tree: TreeConfig::default(),
    };
    let result = Evaluator::new(cfg, human.as_mut(), td3.as_mut(), blocker.as_mut())
        .run()
        .map_err(|e| StudyError::Internal(format!("environment configuration: {e}")))?;
    Ok(row_of(job, subj, env_seed, &result.records, result.metrics))
}

/// The row of a finished run from its step records and metrics (whichever runtime ran it).
pub fn row_of(
    job: &Job,
    subj: &Subject,
    env_seed: u64,
    records: &[StepRecord],
    metrics: Metrics,
) -> RunRow {
    let (mut differ, mut exec_ok, mut pp_ok, mut n) = (0u64, 0u64, 0u64, 0u64);
    let (mut differ_set, mut exec_ok_set) = (0u64, 0u64);
    for r in records {
        let (Some(h), Some(t)) = (r.inputs.human, r.inputs.td3) else {
            continue;
        };
        n += 1;
        differ += u64::from(t.action != h.intent);
        exec_ok += u64::from(r.decision.executed == Some(h.intent));
        pp_ok += u64::from(h.a_pp() == h.intent);
        let mut good = closer_moves(r.state.obs.player, r.state.human_goal());
        if good.is_empty() {
            good.push(h.intent);
        }
        differ_set += u64::from(!good.contains(&t.action));
        exec_ok_set += u64::from(r.decision.executed.is_some_and(|m| good.contains(&m)));
    }
    let frac = |k: u64| if n == 0 { 0.0 } else { k as f64 / n as f64 };
    RunRow {
        dataset: subj.dataset.clone(),
        subject: subj.id.clone(),
        env: job.env,
        scheme: job.scheme,
        rep: job.rep,
        env_seed,
        metrics,
        scores: Scores::of(&metrics),
        disparity: frac(differ),
        disparity_shortest: frac(differ_set),
        exec_accuracy: frac(exec_ok),
        exec_accuracy_shortest: frac(exec_ok_set),
        a_pp_accuracy: frac(pp_ok),
    }
}

/// Run every job (`exec(index, job)`) on `workers` threads; rows come back in job order whatever
/// the scheduling. After the first failure no further job starts, and the first failure (in job
/// order) is returned.
pub fn run_all<F>(
    jobs: &[Job],
    workers: usize,
    progress: &indicatif::ProgressBar,
    exec: F,
) -> Result<Vec<RunRow>, StudyError>
where
    F: Fn(usize, &Job) -> Result<RunRow, StudyError> + Sync,
{
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let slots: Mutex<Vec<Option<Result<RunRow, StudyError>>>> =
        Mutex::new((0..jobs.len()).map(|_| None).collect());
    std::thread::scope(|s| {
        for _ in 0..workers.max(1) {
            s.spawn(|| loop {
                if failed.load(Ordering::Relaxed) {
                    break;
                }
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(job) = jobs.get(i) else { break };
                let r = exec(i, job);
                if r.is_err() {
                    failed.store(true, Ordering::Relaxed);
                }
                if let Ok(mut g) = slots.lock() {
                    g[i] = Some(r);
                }
                progress.inc(1);
            });
        }
    });
    let slots = slots
        .into_inner()
        .map_err(|_| StudyError::Internal("a worker thread panicked".into()))?;
    let mut rows = Vec::with_capacity(slots.len());
    let mut unfinished = false;
    for r in slots {
        match r {
            Some(Ok(row)) => rows.push(row),
            Some(Err(e)) => return Err(e),
            None => unfinished = true,
        }
    }
    if unfinished {
        return Err(StudyError::Internal("a run did not finish".into()));
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agents::MachineSide;
    use crate::subjects::{subjects, DatasetSource};

    #[test]
    fn seeds_ignore_the_scheme_and_separate_everything_else() {
        let a = run_seed(1, "kaya", 0, 0, EnvVariant::Visible);
        assert_eq!(a, run_seed(1, "kaya", 0, 0, EnvVariant::Visible));
        for b in [
            run_seed(2, "kaya", 0, 0, EnvVariant::Visible),
            run_seed(1, "bci2a", 0, 0, EnvVariant::Visible),
            run_seed(1, "kaya", 1, 0, EnvVariant::Visible),
            run_seed(1, "kaya", 0, 1, EnvVariant::Visible),
            run_seed(1, "kaya", 0, 0, EnvVariant::Invisible),
        ] {
            assert_ne!(a, b);
        }
    }

    #[test]
    fn another_shortest_path_move_disagrees_with_the_intent_but_not_with_the_set() {
        use copilot_core::decision_tree::{decide, StepInputs, TreeConfig};
        use copilot_protocol::agent::{BlockerOutput, HumanOutput, MachineOutput};
        use copilot_protocol::geometry::{FullState, Move, Observation, Pos};
        let subj = subjects(&DatasetSource::SyntheticBci2a, 5, None).unwrap();
        // The goal is up and to the right: Right (the intent) and Up are both shortest-path moves.
        let state = FullState {
            obs: Observation {
                player: Pos::new(5, 5),
                target: Pos::new(8, 3),
                size: 16,
            },
            invisible: None,
        };
        let record = |td3: Move| {
            let inputs = StepInputs {
                human: Some(HumanOutput {
                    a_fc: Move::Right,
                    a_bp: Move::Right,
                    p_fc: [0.0, 1.0, 0.0, 0.0],
                    p_bp: [0.0, 1.0, 0.0, 0.0],
                    gives_input: true,
                    intent: Move::Right,
                }),
                td3: Some(MachineOutput {
                    action: td3,
                    proto: [0.0; 4],
                }),
                blocker: Some(BlockerOutput::from_risk([0.0; 4], 0.5)),
            };
            StepRecord {
                step: 0,
                state,
                decision: decide(Scheme::Td3, &TreeConfig::default(), &inputs),
                inputs,
                info: Default::default(),
            }
        };
        let job = Job {
            subject: 0,
            env: EnvVariant::Visible,
            scheme: Scheme::Td3,
            rep: 0,
        };
        let rows: Vec<RunRow> = [Move::Up, Move::Left]
            .into_iter()
            .map(|m| row_of(&job, &subj[0], 1, &[record(m)], Metrics::default()))
            .collect();
        // Up: another shortest-path move.
        assert_eq!((rows[0].disparity, rows[0].disparity_shortest), (1.0, 0.0));
        assert_eq!(
            (rows[0].exec_accuracy, rows[0].exec_accuracy_shortest),
            (0.0, 1.0)
        );
        // Left: away from the goal under both definitions.
        assert_eq!((rows[1].disparity, rows[1].disparity_shortest), (1.0, 1.0));
        assert_eq!(
            (rows[1].exec_accuracy, rows[1].exec_accuracy_shortest),
            (0.0, 0.0)
        );
    }

    #[test]
    fn parallel_runs_equal_serial_runs() {
        let subj = subjects(&DatasetSource::SyntheticBci2a, 5, None).unwrap();
        let machine = MachineSide::stand_ins();
        let js = jobs(2, &schemes_for(true), 1);
        assert_eq!(js.len(), 2 * 2 * 8);
        let bar = indicatif::ProgressBar::hidden();
        let par = run_all(&js, 2, &bar, |_, j| run_one(j, &subj, &machine, 5, 300)).unwrap();
        let ser: Vec<RunRow> = js
            .iter()
            .map(|j| run_one(j, &subj, &machine, 5, 300).unwrap())
            .collect();
        assert_eq!(par, ser);
        // Paired design: the TD3 scheme with the oracle never fails and never defers to the human.
        for r in par.iter().filter(|r| r.scheme == Scheme::Td3) {
            assert_eq!(r.metrics.fails, 0);
            assert_eq!(r.metrics.human_action_pct(), 0.0);
            if r.env == EnvVariant::Visible {
                assert_eq!(r.disparity, 0.0);
            }
        }
    }
}
