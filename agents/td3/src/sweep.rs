//! The seeds x grids study of a training configuration: every master seed trains one agent
//! (first attempt only, so an initialisation that does not learn counts as a failure rather
//! than being hidden by a restart), which is then evaluated on the standard worlds, disjoint
//! from its training, validation and confirmation worlds. The table says how often the
//! configuration learns, and how fast; the curves how it learns over the seeds.

use crate::config::{DqnConfig, Td3Config};
use crate::eval::{compare_with_oracle, Comparison};
use crate::policy::{DqnPolicy, Td3Policy};
use crate::training::{training_seed, TrainSummary};
use crate::{train_dqn, train_td3, Td3Error};
use copilot_env::EnvVariant;
use serde::Serialize;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// What a sweep trains.
#[derive(Debug, Clone)]
pub enum SweepAgent {
    Td3(Td3Config),
    Dqn(DqnConfig),
}

impl SweepAgent {
    pub fn name(&self) -> &'static str {
        match self {
            SweepAgent::Td3(_) => "td3",
            SweepAgent::Dqn(_) => "dqn",
        }
    }

    /// The same configuration with one attempt: a sweep measures the first attempt.
    fn first_attempt_only(&self) -> SweepAgent {
        match self {
            SweepAgent::Td3(c) => SweepAgent::Td3(Td3Config {
                max_attempts: 1,
                ..c.clone()
            }),
            other => other.clone(),
        }
    }
}

/// One seed of one grid.
#[derive(Debug, Clone, Serialize)]
pub struct SweepRow {
    pub variant: EnvVariant,
    pub master_seed: u64,
    pub training_seed: u64,
    pub attempts: u32,
    pub updates: u64,
    pub env_steps: u64,
    pub train_seconds: f64,
    /// Training seconds at the first validation at the bar (`None`: never reached).
    pub seconds_to_bar: Option<f64>,
    /// Gradient updates at the first validation at the bar.
    pub updates_to_bar: Option<u64>,
    pub targets: u64,
    pub oracle_targets: u64,
    pub ratio: f64,
    pub fails: u64,
    /// The quality bar on the evaluation worlds (>= 90% of the oracle's targets, 0 fails).
    pub success: bool,
    /// Targets per 1000 validation steps after each `eval_every` updates.
    pub curve: Vec<(u64, f64)>,
}

impl SweepRow {
    fn new(variant: EnvVariant, master: u64, s: &TrainSummary, c: &Comparison) -> SweepRow {
        let at_bar = s.time_to_bar_s.and_then(|t| {
            s.curve
                .iter()
                .find(|p| p.train_seconds >= t - 1e-9)
                .map(|p| (t, p.updates))
        });
        SweepRow {
            variant,
            master_seed: master,
            training_seed: s.seed,
            attempts: s.attempts,
            updates: s.updates,
            env_steps: s.env_steps,
            train_seconds: s.train_seconds,
            seconds_to_bar: at_bar.map(|(t, _)| t),
            updates_to_bar: at_bar.map(|(_, u)| u),
            targets: c.agent.visible,
            oracle_targets: c.oracle.visible,
            ratio: c.ratio,
            fails: c.agent.fails,
            success: c.meets_bar,
            curve: s
                .curve
                .iter()
                .map(|p| (p.updates, p.visible_per_1000))
                .collect(),
        }
    }
}

/// The summary of one grid's rows.
#[derive(Debug, Clone, Serialize)]
pub struct SweepSummary {
    pub variant: EnvVariant,
    pub seeds: usize,
    pub successes: usize,
    pub success_rate: f64,
    /// Over the successful seeds: training seconds (the run stops at the bar).
    pub median_seconds: Option<f64>,
    pub max_seconds: Option<f64>,
    pub median_updates: Option<f64>,
    pub median_ratio: f64,
}

/// The q-quantile (0..=1, linear interpolation) of `v`; `None` when empty.
pub fn quantile(v: &mut [f64], q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let pos = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    Some(v[lo] + (v[hi] - v[lo]) * (pos - lo as f64))
}

/// Summaries per grid, in the order the grids first appear in `rows`.
pub fn summarise(rows: &[SweepRow]) -> Vec<SweepSummary> {
    let mut grids: Vec<EnvVariant> = Vec::new();
    for r in rows {
        if !grids.contains(&r.variant) {
            grids.push(r.variant);
        }
    }
    grids
        .into_iter()
        .map(|v| {
            let of: Vec<&SweepRow> = rows.iter().filter(|r| r.variant == v).collect();
            let ok: Vec<&&SweepRow> = of.iter().filter(|r| r.success).collect();
            let mut secs: Vec<f64> = ok.iter().map(|r| r.train_seconds).collect();
            let mut ups: Vec<f64> = ok.iter().map(|r| r.updates as f64).collect();
            let mut ratios: Vec<f64> = of.iter().map(|r| r.ratio).collect();
            SweepSummary {
                variant: v,
                seeds: of.len(),
                successes: ok.len(),
                success_rate: ok.len() as f64 / of.len().max(1) as f64,
                max_seconds: secs.iter().copied().reduce(f64::max),
                median_seconds: quantile(&mut secs, 0.5),
                median_updates: quantile(&mut ups, 0.5),
                median_ratio: quantile(&mut ratios, 0.5).unwrap_or(0.0),
            }
        })
        .collect()
}

/// One point of the learning curves over the seeds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CurveQuantiles {
    pub updates: u64,
    pub median: f64,
    pub p10: f64,
    pub p90: f64,
}

/// The learning curves of one grid over its seeds: at every validated update count, the
/// median, 10th and 90th percentile of targets per 1000 steps. A seed that stopped early (at the
/// bar) holds its last value from then on, so the median does not drop when good seeds stop.
pub fn curve_quantiles(rows: &[SweepRow], variant: EnvVariant) -> Vec<CurveQuantiles> {
    let of: Vec<&SweepRow> = rows.iter().filter(|r| r.variant == variant).collect();
    let mut xs: Vec<u64> = of
        .iter()
        .flat_map(|r| r.curve.iter().map(|p| p.0))
        .collect();
    xs.sort_unstable();
    xs.dedup();
    xs.into_iter()
        .map(|x| {
            let mut ys: Vec<f64> = of
                .iter()
                .filter_map(|r| r.curve.iter().take_while(|p| p.0 <= x).last().map(|p| p.1))
                .collect();
            let q = |ys: &mut Vec<f64>, q| quantile(ys, q).unwrap_or(0.0);
            CurveQuantiles {
                updates: x,
                median: q(&mut ys, 0.5),
                p10: q(&mut ys, 0.1),
                p90: q(&mut ys, 0.9),
            }
        })
        .collect()
}

/// Train and evaluate one seed.
pub fn sweep_one(
    agent: &SweepAgent,
    variant: EnvVariant,
    master: u64,
    eval_runs: u32,
    eval_steps: u64,
) -> Result<SweepRow, Td3Error> {
    let seed = training_seed(master, variant);
    let (s, c) = match agent.first_attempt_only() {
        SweepAgent::Td3(cfg) => {
            let (w, s) = train_td3(&cfg, variant, seed)?;
            let mut p = Td3Policy::new(w);
            (
                s,
                compare_with_oracle(&mut p, variant, eval_runs, eval_steps),
            )
        }
        SweepAgent::Dqn(cfg) => {
            let (w, s) = train_dqn(&cfg, variant, seed)?;
            let mut p = DqnPolicy::new(w);
            (
                s,
                compare_with_oracle(&mut p, variant, eval_runs, eval_steps),
            )
        }
    };
    Ok(SweepRow::new(variant, master, &s, &c))
}

/// Every (grid, master seed) pair on `jobs` threads; rows come back in input order whatever
/// the number of jobs (each seed's training is independent and deterministic). `done` is called
/// after each row, in completion order.
pub fn sweep(
    agent: &SweepAgent,
    variants: &[EnvVariant],
    masters: &[u64],
    eval_runs: u32,
    eval_steps: u64,
    jobs: usize,
    done: &(dyn Fn(&SweepRow) + Sync),
) -> Result<Vec<SweepRow>, Td3Error> {
    let work: Vec<(EnvVariant, u64)> = variants
        .iter()
        .flat_map(|&v| masters.iter().map(move |&m| (v, m)))
        .collect();
    let next = AtomicUsize::new(0);
    let out: Mutex<Vec<Option<Result<SweepRow, Td3Error>>>> =
        Mutex::new((0..work.len()).map(|_| None).collect());
    std::thread::scope(|sc| {
        for _ in 0..jobs.clamp(1, work.len().max(1)) {
            sc.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(&(v, m)) = work.get(i) else { break };
                let r = sweep_one(agent, v, m, eval_runs, eval_steps);
                if let Ok(row) = &r {
                    done(row);
                }
                if let Ok(mut o) = out.lock() {
                    o[i] = Some(r);
                }
            });
        }
    });
    let slots = out
        .into_inner()
        .map_err(|_| Td3Error::Config("a sweep worker panicked".into()))?;
    slots
        .into_iter()
        .map(|r| r.unwrap_or_else(|| Err(Td3Error::Config("a sweep job did not finish".into()))))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny() -> Td3Config {
        Td3Config {
            total_steps: 500,
            warmup_steps: 300,
            batch_size: 16,
            eval_every: 100,
            eval_steps: 50,
            eval_seeds: 1,
            max_attempts: 7,
            ..Td3Config::default()
        }
    }

    #[test]
    fn rows_are_in_input_order_and_the_same_for_any_number_of_jobs() {
        let a = SweepAgent::Td3(tiny());
        let grids = [EnvVariant::Visible, EnvVariant::Invisible];
        let one = sweep(&a, &grids, &[1, 2], 1, 30, 1, &|_| {}).unwrap();
        let two = sweep(&a, &grids, &[1, 2], 1, 30, 2, &|_| {}).unwrap();
        let key = |r: &SweepRow| {
            (
                r.variant,
                r.master_seed,
                r.updates,
                r.targets,
                r.curve.clone(),
            )
        };
        assert_eq!(
            one.iter().map(key).collect::<Vec<_>>(),
            two.iter().map(key).collect::<Vec<_>>()
        );
        assert_eq!(
            one.iter()
                .map(|r| (r.variant, r.master_seed))
                .collect::<Vec<_>>(),
            vec![
                (EnvVariant::Visible, 1),
                (EnvVariant::Visible, 2),
                (EnvVariant::Invisible, 1),
                (EnvVariant::Invisible, 2)
            ]
        );
        // First attempt only, whatever the configuration's budget; the seed is derived as in
        // `copilot run`.
        assert!(one.iter().all(|r| r.attempts == 1));
        assert_eq!(one[0].training_seed, training_seed(1, EnvVariant::Visible));
        assert_eq!(one[0].curve.len(), 2);
    }

    #[test]
    fn summaries_and_quantiles() {
        let row = |seed, success, secs: f64, curve: Vec<(u64, f64)>| SweepRow {
            variant: EnvVariant::Visible,
            master_seed: seed,
            training_seed: seed,
            attempts: 1,
            updates: 10,
            env_steps: 10,
            train_seconds: secs,
            seconds_to_bar: None,
            updates_to_bar: None,
            targets: 0,
            oracle_targets: 1,
            ratio: if success { 1.0 } else { 0.0 },
            fails: 0,
            success,
            curve,
        };
        let rows = vec![
            row(1, true, 4.0, vec![(100, 10.0), (200, 90.0)]),
            row(2, false, 9.0, vec![(100, 0.0), (200, 5.0), (300, 7.0)]),
            row(3, true, 2.0, vec![(100, 95.0)]),
        ];
        let s = &summarise(&rows)[0];
        assert_eq!((s.seeds, s.successes), (3, 2));
        assert_eq!(s.median_seconds, Some(3.0));
        assert_eq!(s.max_seconds, Some(4.0));
        assert_eq!(s.median_ratio, 1.0);
        let q = curve_quantiles(&rows, EnvVariant::Visible);
        assert_eq!(q.len(), 3);
        // At 300 updates seed 1 holds 90 and seed 3 holds 95: median of 90, 7, 95.
        assert_eq!(q[2].median, 90.0);
        assert_eq!(q[0].median, 10.0);
        assert!(q.iter().all(|p| p.p10 <= p.median && p.median <= p.p90));
        assert_eq!(quantile(&mut [], 0.5), None);
        assert_eq!(quantile(&mut [1.0, 3.0], 0.5), Some(2.0));
    }
}
