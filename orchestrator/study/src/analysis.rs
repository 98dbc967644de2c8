//! From runs to the paper's statistics: per-subject values, summaries over subjects, Wilcoxon
//! p-value matrices for every scheme pair and metric, the d-index curves with their
//! correlations, and the qualitative claims evaluated on our numbers.

use super::runner::{RunRow, ENVS};
use super::subjects::Subject;
use crate::stats::dindex::{self, CalibrationCells, DPoint};
use crate::stats::{pearsonr, wilcoxon, Summary};
use copilot_core::scheme::Scheme;
use copilot_env::EnvVariant;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A per-run quantity the study reports.
pub struct MetricDef {
    pub key: &'static str,
    pub label: &'static str,
    pub unit: &'static str,
    pub get: fn(&RunRow) -> f64,
}

/// The metrics of the study, in report order. The first seven are the paper's six metrics with
/// the visible score given both ways.
pub const METRICS: [MetricDef; 13] = [
    MetricDef {
        key: "approach_score",
        label: "Visible score (target-approaching: closer moves + targets)",
        unit: "moves",
        get: |r| r.metrics.approach_score() as f64,
    },
    MetricDef {
        key: "visible_targets",
        label: "Visible targets reached",
        unit: "targets",
        get: |r| r.metrics.visible as f64,
    },
    MetricDef {
        key: "invisible_targets",
        label: "Invisible targets reached",
        unit: "targets",
        get: |r| r.metrics.invisible as f64,
    },
    MetricDef {
        key: "fails",
        label: "Total fail",
        unit: "moves across the wall",
        get: |r| r.metrics.fails as f64,
    },
    MetricDef {
        key: "blocks",
        label: "Total block",
        unit: "vetoes",
        get: |r| r.metrics.blocks as f64,
    },
    MetricDef {
        key: "human_action_pct",
        label: "Human action",
        unit: "%",
        get: |r| r.metrics.human_action_pct(),
    },
    MetricDef {
        key: "workload_pct",
        label: "Human workload",
        unit: "%",
        get: |r| r.metrics.workload_pct(),
    },
    MetricDef {
        key: "aggregated",
        label: "Aggregated score",
        unit: "points",
        get: |r| r.scores.aggregated,
    },
    MetricDef {
        key: "score_human_action",
        label: "Score weighted by human action",
        unit: "points",
        get: |r| r.scores.score_human_action,
    },
    MetricDef {
        key: "score_workload",
        label: "Score weighted by workload",
        unit: "points",
        get: |r| r.scores.score_workload,
    },
    MetricDef {
        key: "adjusted",
        label: "Adjusted score (mean of the two weightings)",
        unit: "points",
        get: |r| r.scores.adjusted,
    },
    MetricDef {
        key: "exec_accuracy",
        label: "Executed move = intended move",
        unit: "fraction of steps",
        get: |r| r.exec_accuracy,
    },
    MetricDef {
        key: "disparity",
        label: "Measured disparity (TD3-role action != intent)",
        unit: "fraction of steps",
        get: |r| r.disparity,
    },
];

pub fn metric(key: &str) -> Option<&'static MetricDef> {
    METRICS.iter().find(|m| m.key == key)
}

/// The subject-level value of every metric: the mean over repetitions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SubjectValue {
    pub dataset: String,
    pub subject: String,
    pub env: EnvVariant,
    pub scheme: Scheme,
    pub metric: String,
    pub value: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SchemeSummary {
    pub env: EnvVariant,
    pub scheme: Scheme,
    pub metric: String,
    pub summary: Summary,
}

/// One metric's p-value matrix in one environment (`p[i][j]` for schemes i and j; `None` on the
/// diagonal and where the test is undefined).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PMatrix {
    pub env: EnvVariant,
    pub metric: String,
    pub schemes: Vec<Scheme>,
    pub p: Vec<Vec<Option<f64>>>,
    /// SciPy's statistic, min(r+, r-).
    pub statistic: Vec<Vec<Option<f64>>>,
    pub method: Vec<Vec<Option<String>>>,
}

/// The d-index model of one subject.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SubjectDIndex {
    pub subject: String,
    pub calibration: CalibrationCells,
    /// P(b = 1): Co-FB vetoes per step, over both environments and all repetitions.
    pub p_block: f64,
    /// Measured disparity of the Co-FB runs per environment.
    pub measured_d: BTreeMap<String, f64>,
    /// The model's Co-FB accuracy at the measured disparity, per environment.
    pub model_acc_at_measured_d: BTreeMap<String, f64>,
    /// The Co-FB runs' measured accuracy (executed = intended), per environment.
    pub run_acc_co_fb: BTreeMap<String, f64>,
    /// The EEG-NB runs' measured accuracy, per environment.
    pub run_acc_eeg_nb: BTreeMap<String, f64>,
    pub curve: Vec<DPoint>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Correlation {
    pub d: f64,
    pub x: String,
    pub y: String,
    pub n: usize,
    pub r: Option<f64>,
    pub p: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetAnalysis {
    pub dataset: String,
    pub low_accuracy: bool,
    pub schemes: Vec<Scheme>,
    pub n_subjects: usize,
    pub summaries: Vec<SchemeSummary>,
    pub pvalues: Vec<PMatrix>,
    pub dindex: Vec<SubjectDIndex>,
    pub correlations: Vec<Correlation>,
}

fn opt(v: f64) -> Option<f64> {
    if v.is_finite() {
        Some(v)
    } else {
        None
    }
}

/// (dataset, subject, env code, scheme, metric index).
type ValueKey = (String, String, u8, Scheme, usize);

/// Per-subject means over repetitions, for every metric.
pub fn subject_values(rows: &[RunRow]) -> Vec<SubjectValue> {
    let mut acc: BTreeMap<ValueKey, (f64, u32)> = BTreeMap::new();
    let mut order: Vec<ValueKey> = Vec::new();
    for r in rows {
        for (mi, m) in METRICS.iter().enumerate() {
            let k = (
                r.dataset.clone(),
                r.subject.clone(),
                r.env as u8,
                r.scheme,
                mi,
            );
            let e = acc.entry(k.clone()).or_insert_with(|| {
                order.push(k);
                (0.0, 0)
            });
            e.0 += (m.get)(r);
            e.1 += 1;
        }
    }
    order
        .into_iter()
        .filter_map(|k| {
            let (s, n) = acc.get(&k).copied()?;
            Some(SubjectValue {
                dataset: k.0,
                subject: k.1,
                env: if k.2 == EnvVariant::Visible as u8 {
                    EnvVariant::Visible
                } else {
                    EnvVariant::Invisible
                },
                scheme: k.3,
                metric: METRICS[k.4].key.to_string(),
                value: s / f64::from(n),
            })
        })
        .collect()
}

/// Values of one metric for one scheme in one environment, in subject order.
pub fn column(
    values: &[SubjectValue],
    subjects: &[String],
    env: EnvVariant,
    scheme: Scheme,
    metric: &str,
) -> Vec<f64> {
    subjects
        .iter()
        .filter_map(|s| {
            values
                .iter()
                .find(|v| {
                    &v.subject == s && v.env == env && v.scheme == scheme && v.metric == metric
                })
                .map(|v| v.value)
        })
        .collect()
}

pub fn analyse(
    dataset: &str,
    low_accuracy: bool,
    schemes: &[Scheme],
    subjects: &[Subject],
    rows: &[RunRow],
    values: &[SubjectValue],
) -> DatasetAnalysis {
    let ids: Vec<String> = subjects.iter().map(|s| s.id.clone()).collect();
    let mut summaries = Vec::new();
    let mut pvalues = Vec::new();
    for env in ENVS {
        for m in METRICS.iter() {
            let cols: Vec<Vec<f64>> = schemes
                .iter()
                .map(|s| column(values, &ids, env, *s, m.key))
                .collect();
            for (s, c) in schemes.iter().zip(&cols) {
                summaries.push(SchemeSummary {
                    env,
                    scheme: *s,
                    metric: m.key.to_string(),
                    summary: Summary::of(c),
                });
            }
            let k = schemes.len();
            let mut p = vec![vec![None; k]; k];
            let mut st = vec![vec![None; k]; k];
            let mut me = vec![vec![None; k]; k];
            for i in 0..k {
                for j in 0..k {
                    if i == j {
                        continue;
                    }
                    if let Ok(w) = wilcoxon(&cols[i], &cols[j]) {
                        p[i][j] = opt(w.pvalue);
                        st[i][j] = opt(w.statistic);
                        me[i][j] = Some(format!("{:?}", w.method).to_lowercase());
                    }
                }
            }
            pvalues.push(PMatrix {
                env,
                metric: m.key.to_string(),
                schemes: schemes.to_vec(),
                p,
                statistic: st,
                method: me,
            });
        }
    }
    let dindex = subject_dindex(subjects, rows);
    let correlations = correlations(&dindex);
    DatasetAnalysis {
        dataset: dataset.to_string(),
        low_accuracy,
        schemes: schemes.to_vec(),
        n_subjects: subjects.len(),
        summaries,
        pvalues,
        dindex,
        correlations,
    }
}

fn mean_of(rows: &[&RunRow], f: impl Fn(&RunRow) -> f64) -> f64 {
    if rows.is_empty() {
        return f64::NAN;
    }
    rows.iter().map(|r| f(r)).sum::<f64>() / rows.len() as f64
}

fn subject_dindex(subjects: &[Subject], rows: &[RunRow]) -> Vec<SubjectDIndex> {
    subjects
        .iter()
        .map(|s| {
            let co_fb: Vec<&RunRow> = rows
                .iter()
                .filter(|r| r.subject == s.id && r.scheme == Scheme::CoFb)
                .collect();
            let steps: u64 = co_fb.iter().map(|r| r.metrics.steps).sum();
            let blocks: u64 = co_fb.iter().map(|r| r.metrics.blocks).sum();
            let p_block = if steps == 0 {
                0.0
            } else {
                blocks as f64 / steps as f64
            };
            let mut measured_d = BTreeMap::new();
            let mut model = BTreeMap::new();
            let mut run_acc = BTreeMap::new();
            let mut run_eeg = BTreeMap::new();
            for env in ENVS {
                let e: Vec<&RunRow> = co_fb.iter().copied().filter(|r| r.env == env).collect();
                let d = mean_of(&e, |r| r.disparity);
                measured_d.insert(env.name().to_string(), d);
                model.insert(
                    env.name().to_string(),
                    dindex::evaluate(&s.calibration, d, p_block).acc_c,
                );
                run_acc.insert(env.name().to_string(), mean_of(&e, |r| r.exec_accuracy));
                let eeg: Vec<&RunRow> = rows
                    .iter()
                    .filter(|r| r.subject == s.id && r.scheme == Scheme::EegNb && r.env == env)
                    .collect();
                run_eeg.insert(env.name().to_string(), mean_of(&eeg, |r| r.exec_accuracy));
            }
            SubjectDIndex {
                subject: s.id.clone(),
                calibration: s.calibration,
                p_block,
                measured_d,
                model_acc_at_measured_d: model,
                run_acc_co_fb: run_acc,
                run_acc_eeg_nb: run_eeg,
                curve: dindex::curve(&s.calibration, p_block),
            }
        })
        .collect()
}

fn correlations(di: &[SubjectDIndex]) -> Vec<Correlation> {
    let mut out = Vec::new();
    let acc_pp: Vec<f64> = di.iter().map(|s| s.calibration.acc_pp).collect();
    for (k, d) in dindex::d_grid().into_iter().enumerate() {
        for (yname, f) in [
            (
                "delta_acc",
                (|p: &DPoint| p.delta_acc) as fn(&DPoint) -> f64,
            ),
            ("ath_r", |p: &DPoint| p.ath_r),
        ] {
            let y: Vec<f64> = di.iter().filter_map(|s| s.curve.get(k).map(f)).collect();
            let (r, p) = match pearsonr(&acc_pp, &y) {
                Ok(res) => (opt(res.r), opt(res.pvalue)),
                Err(_) => (None, None),
            };
            out.push(Correlation {
                d,
                x: "acc_pp".into(),
                y: yname.into(),
                n: y.len(),
                r,
                p,
            });
        }
    }
    out
}

impl DatasetAnalysis {
    pub fn summary(&self, env: EnvVariant, scheme: Scheme, metric: &str) -> Option<Summary> {
        self.summaries
            .iter()
            .find(|s| s.env == env && s.scheme == scheme && s.metric == metric)
            .map(|s| s.summary)
    }

    pub fn pvalue(&self, env: EnvVariant, metric: &str, a: Scheme, b: Scheme) -> Option<f64> {
        let m = self
            .pvalues
            .iter()
            .find(|m| m.env == env && m.metric == metric)?;
        let i = m.schemes.iter().position(|s| *s == a)?;
        let j = m.schemes.iter().position(|s| *s == b)?;
        m.p[i][j]
    }
}

/// One of the paper's qualitative claims, evaluated on our numbers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Claim {
    pub claim: String,
    /// `None` when the data cannot decide it (e.g. the dataset is absent).
    pub holds: Option<bool>,
    pub evidence: String,
}

/// A p-value for prose: three significant digits, "n/a" when undefined.
pub fn fmt_p(p: Option<f64>) -> String {
    match p {
        None => "n/a".into(),
        Some(p) if p < 1e-3 => format!("{p:.2e}"),
        Some(p) => format!("{p:.3}"),
    }
}

fn fmt(v: f64) -> String {
    format!("{v:.2}")
}

/// The checklist of Section 3's claims.
pub fn claims(main: Option<&DatasetAnalysis>, low: Option<&DatasetAnalysis>) -> Vec<Claim> {
    let mut out = Vec::new();
    let undecided = |c: &str, why: &str| Claim {
        claim: c.to_string(),
        holds: None,
        evidence: why.to_string(),
    };
    let c1 = "Co-FB has the best adjusted score of the six schemes";
    match main {
        Some(a) => {
            let mut ev = Vec::new();
            let mut all = true;
            for env in ENVS {
                let best = Scheme::MAIN
                    .iter()
                    .filter_map(|s| a.summary(env, *s, "adjusted").map(|x| (*s, x.mean)))
                    .fold(None::<(Scheme, f64)>, |b, x| match b {
                        Some(b) if b.1 >= x.1 => Some(b),
                        _ => Some(x),
                    });
                if let Some((s, v)) = best {
                    let cofb = a.summary(env, Scheme::CoFb, "adjusted").map(|x| x.mean);
                    all &= s == Scheme::CoFb;
                    ev.push(format!(
                        "{} env: best {} ({}), Co-FB {}",
                        env.name(),
                        s.label(),
                        fmt(v),
                        cofb.map(fmt).unwrap_or_default()
                    ));
                }
            }
            out.push(Claim {
                claim: c1.into(),
                holds: Some(all),
                evidence: format!("{} set: {}", a.dataset, ev.join("; ")),
            });
        }
        None => out.push(undecided(c1, "main dataset not run")),
    }

    let c2 = "Full blocking (EEG-FB, Co-FB) drives fails to 0";
    let sets: Vec<&DatasetAnalysis> = main.into_iter().chain(low).collect();
    if sets.is_empty() {
        out.push(undecided(c2, "no dataset run"));
    } else {
        let mut worst = 0.0f64;
        for a in &sets {
            for env in ENVS {
                for s in [Scheme::EegFb, Scheme::CoFb] {
                    if let Some(x) = a.summary(env, s, "fails") {
                        worst = worst.max(x.max);
                    }
                }
            }
        }
        let nb = sets
            .iter()
            .filter_map(|a| a.summary(EnvVariant::Visible, Scheme::EegNb, "fails"))
            .map(|x| x.mean)
            .fold(0.0, f64::max);
        out.push(Claim {
            claim: c2.into(),
            holds: Some(worst == 0.0),
            evidence: format!(
                "largest per-subject mean fails under EEG-FB/Co-FB: {}; EEG-NB (visible env) mean fails up to {}",
                fmt(worst),
                fmt(nb)
            ),
        });
    }

    let c3 = "Co-FB workload far below EEG-NB (less than half, Wilcoxon p < 0.05)";
    match main {
        Some(a) => {
            let mut ok = true;
            let mut undefined = false;
            let mut ev = Vec::new();
            for env in ENVS {
                let co = a.summary(env, Scheme::CoFb, "workload_pct");
                let eeg = a.summary(env, Scheme::EegNb, "workload_pct");
                let p = a.pvalue(env, "workload_pct", Scheme::CoFb, Scheme::EegNb);
                if let (Some(co), Some(eeg)) = (co, eeg) {
                    let sig = p.is_some_and(|p| p < 0.05);
                    undefined |= p.is_none();
                    ok &= co.mean < 0.5 * eeg.mean && sig;
                    ev.push(format!(
                        "{} env: Co-FB {}% +- {} vs EEG-NB {}% (p = {})",
                        env.name(),
                        fmt(co.mean),
                        fmt(co.sd),
                        fmt(eeg.mean),
                        fmt_p(p)
                    ));
                }
            }
            out.push(Claim {
                claim: c3.into(),
                // With too few subjects the test is undefined: the data cannot decide.
                holds: if undefined { None } else { Some(ok) },
                evidence: ev.join("; "),
            });
        }
        None => out.push(undecided(c3, "main dataset not run")),
    }

    let c4 = "Co-FB accuracy (d-index model, at each subject's measured disparity) above the EEG-only accuracy Acc_pp for every subject";
    let c5 = "Co-FB accuracy falls with d for every subject";
    let c6 = "Acc_pp negatively correlated with dAcc = Acc_c - Acc_pp (Pearson r < 0 at every d)";
    match main {
        Some(a) if !a.dindex.is_empty() => {
            let mut below = Vec::new();
            for s in &a.dindex {
                for (env, acc) in &s.model_acc_at_measured_d {
                    if *acc <= s.calibration.acc_pp {
                        below.push(format!("{} ({env})", s.subject));
                    }
                }
            }
            let run_below: Vec<String> = a
                .dindex
                .iter()
                .flat_map(|s| {
                    s.run_acc_co_fb.iter().filter_map(|(env, acc)| {
                        let eeg = s.run_acc_eeg_nb.get(env).copied().unwrap_or(f64::NAN);
                        (*acc <= eeg).then(|| format!("{} ({env})", s.subject))
                    })
                })
                .collect();
            out.push(Claim {
                claim: c4.into(),
                holds: Some(below.is_empty()),
                evidence: format!(
                    "{} subjects x 2 envs; model at or below Acc_pp: [{}]; in the runs themselves Co-FB executed-move accuracy at or below EEG-NB's: [{}]",
                    a.dindex.len(),
                    below.join(", "),
                    run_below.join(", ")
                ),
            });
            let not_falling: Vec<String> = a
                .dindex
                .iter()
                .filter(|s| s.curve.windows(2).any(|w| w[1].acc_c >= w[0].acc_c))
                .map(|s| s.subject.clone())
                .collect();
            let span: Vec<String> = a
                .dindex
                .iter()
                .filter_map(|s| Some((s.curve.first()?.acc_c, s.curve.last()?.acc_c)))
                .map(|(a0, a1)| format!("{a0:.2}->{a1:.2}"))
                .collect();
            out.push(Claim {
                claim: c5.into(),
                holds: Some(not_falling.is_empty()),
                evidence: format!(
                    "Acc_c(d=0)->Acc_c(d=1) per subject: {}; not strictly falling: [{}]",
                    span.join(", "),
                    not_falling.join(", ")
                ),
            });
            let rs: Vec<&Correlation> = a
                .correlations
                .iter()
                .filter(|c| c.y == "delta_acc")
                .collect();
            let all_neg = rs.iter().all(|c| c.r.is_some_and(|r| r < 0.0));
            let undefined = rs.iter().any(|c| c.r.is_none() || c.n < 3);
            let sig = rs.iter().filter(|c| c.p.is_some_and(|p| p < 0.05)).count();
            let range = rs
                .iter()
                .filter_map(|c| c.r)
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), r| {
                    (lo.min(r), hi.max(r))
                });
            out.push(Claim {
                claim: c6.into(),
                holds: if undefined { None } else { Some(all_neg) },
                evidence: format!(
                    "r from {:.3} to {:.3} over d = 0..1; p < 0.05 at {sig} of {} d values",
                    range.0,
                    range.1,
                    rs.len()
                ),
            });
        }
        _ => {
            for c in [c4, c5, c6] {
                out.push(undecided(c, "main dataset not run"));
            }
        }
    }

    let c7 = "On the low-accuracy set Co-FB-SP beats Co-FB (adjusted score, invisible env)";
    match low {
        Some(a) => {
            let sp = a.summary(EnvVariant::Invisible, Scheme::CoFbSp, "adjusted");
            let fb = a.summary(EnvVariant::Invisible, Scheme::CoFb, "adjusted");
            let p = a.pvalue(
                EnvVariant::Invisible,
                "adjusted",
                Scheme::CoFbSp,
                Scheme::CoFb,
            );
            match (sp, fb) {
                (Some(sp), Some(fb)) => out.push(Claim {
                    claim: c7.into(),
                    holds: Some(sp.mean > fb.mean),
                    evidence: format!(
                        "{} set: Co-FB-SP {} +- {} vs Co-FB {} +- {} (p = {})",
                        a.dataset,
                        fmt(sp.mean),
                        fmt(sp.sd),
                        fmt(fb.mean),
                        fmt(fb.sd),
                        fmt_p(p)
                    ),
                }),
                _ => out.push(undecided(c7, "switching schemes not run")),
            }
        }
        None => out.push(undecided(c7, "low-accuracy dataset not run")),
    }
    out
}
