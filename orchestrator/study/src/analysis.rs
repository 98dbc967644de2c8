//! From runs to the paper's statistics: per-subject values, summaries over subjects, Wilcoxon
//! p-value matrices for every scheme pair and metric, the d-index curves with their
//! correlations, and the qualitative claims evaluated on our numbers.

use super::runner::{RunRow, ENVS};
use super::subjects::Subject;
use crate::stats::dindex::{self, CalibrationCells, TreePoint};
use crate::stats::paper_model::{self, PaperInputs, PaperPoint, W1Reading};
use crate::stats::{pearsonr, wilcoxon, Summary};
use copilot_core::metrics::{HumanActionRule, WorkloadRule};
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
/// the visible score given both ways, human action and workload under the rules that reproduce
/// the paper's values; the other rules follow them.
pub const METRICS: [MetricDef; 18] = [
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
        label: "Human action (paper's rule)",
        unit: "%",
        get: |r| r.metrics.human_action_pct_by(HumanActionRule::Paper),
    },
    MetricDef {
        key: "workload_pct",
        label: "Human workload (N_iv / (N_v + N_iv))",
        unit: "%",
        get: |r| r.metrics.workload_pct_by(WorkloadRule::Swapped),
    },
    MetricDef {
        key: "human_action_authority_pct",
        label: "Human action (by authority)",
        unit: "%",
        get: |r| r.metrics.human_action_pct_by(HumanActionRule::Authority),
    },
    MetricDef {
        key: "workload_printed_pct",
        label: "Human workload as printed (N_v / (N_v + N_iv))",
        unit: "%",
        get: |r| r.metrics.workload_pct_by(WorkloadRule::Printed),
    },
    MetricDef {
        key: "workload_steps_pct",
        label: "Human workload (steps with human-only authority)",
        unit: "%",
        get: |r| r.metrics.workload_pct_by(WorkloadRule::Steps),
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
        label: "Measured disparity (TD3-role action != intended move; the d-index's d)",
        unit: "fraction of steps",
        get: |r| r.disparity,
    },
    MetricDef {
        key: "exec_accuracy_shortest",
        label: "Executed move is a shortest-path move",
        unit: "fraction of steps",
        get: |r| r.exec_accuracy_shortest,
    },
    MetricDef {
        key: "disparity_shortest",
        label: "Disparity against every shortest-path move (TD3-role action not one of them)",
        unit: "fraction of steps",
        get: |r| r.disparity_shortest,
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

/// The d-index of one subject: the paper's equations (first) and the tree model (second).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SubjectDIndex {
    pub subject: String,
    pub calibration: CalibrationCells,
    /// P(b = 1): Co-FB vetoes per step, over both environments and all repetitions.
    pub p_block: f64,
    /// Measured disparity of the Co-FB runs per environment.
    pub measured_d: BTreeMap<String, f64>,
    /// The paper's Acc_c at the measured disparity, per environment.
    pub paper_acc_at_measured_d: BTreeMap<String, f64>,
    /// The tree model's Acc_c at the measured disparity, per environment.
    pub tree_acc_at_measured_d: BTreeMap<String, f64>,
    /// The Co-FB runs' measured accuracy (executed = intended), per environment.
    pub run_acc_co_fb: BTreeMap<String, f64>,
    /// The EEG-NB runs' measured accuracy, per environment.
    pub run_acc_eeg_nb: BTreeMap<String, f64>,
    /// The paper's equations over the d grid (`W1e = P(a_fc = a_bp)`).
    pub paper: Vec<PaperPoint>,
    /// The same with the other reading, `W1e = P(a_fc = a_bp = k)`.
    pub paper_agree_correct: Vec<PaperPoint>,
    /// The tree model over the d grid.
    pub tree: Vec<TreePoint>,
}

/// Which d-index curve a correlation is computed on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DModel {
    Paper,
    Tree,
}

impl DModel {
    pub fn name(self) -> &'static str {
        match self {
            DModel::Paper => "paper",
            DModel::Tree => "tree model",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Correlation {
    pub model: DModel,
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
    /// The schemes ordered by mean adjusted score under every pair of rules.
    pub rankings: Vec<Ranking>,
}

/// The schemes of one environment ordered by mean adjusted score (best first) when the scores
/// use `human_action` and `workload`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Ranking {
    pub env: EnvVariant,
    pub human_action: HumanActionRule,
    pub workload: WorkloadRule,
    pub order: Vec<(Scheme, f64)>,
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
    let (summaries, pvalues) = scheme_statistics(schemes, &ids, values);
    let dindex = subject_dindex(subjects, rows);
    let correlations = correlations(&dindex);
    let rankings = rankings(schemes, &ids, rows);
    DatasetAnalysis {
        dataset: dataset.to_string(),
        low_accuracy,
        schemes: schemes.to_vec(),
        n_subjects: subjects.len(),
        summaries,
        pvalues,
        dindex,
        correlations,
        rankings,
    }
}

/// Fewest subjects for a Wilcoxon p-value to be reported.
pub const MIN_PAIRED: usize = 2;
/// Fewest subjects for a Pearson correlation (with n = 2 it is always +-1).
pub const MIN_CORRELATED: usize = 3;

/// Every metric's summary per scheme and its Wilcoxon p-value matrix, per environment.
pub fn scheme_statistics(
    schemes: &[Scheme],
    ids: &[String],
    values: &[SubjectValue],
) -> (Vec<SchemeSummary>, Vec<PMatrix>) {
    let mut summaries = Vec::new();
    let mut pvalues = Vec::new();
    for env in ENVS {
        for m in METRICS.iter() {
            let cols: Vec<Vec<f64>> = schemes
                .iter()
                .map(|s| column(values, ids, env, *s, m.key))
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
                    // With one subject the test says nothing (p = 1 whatever the data): n/a.
                    if i == j || cols[i].len() < MIN_PAIRED {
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
    (summaries, pvalues)
}

/// Mean adjusted score per scheme under each pair of rules: subject means over repetitions, then
/// the mean over subjects, as for every other metric.
fn rankings(schemes: &[Scheme], ids: &[String], rows: &[RunRow]) -> Vec<Ranking> {
    let mut out = Vec::new();
    for env in ENVS {
        for ha in HumanActionRule::ALL {
            for wl in WorkloadRule::ALL {
                let mut order: Vec<(Scheme, f64)> = schemes
                    .iter()
                    .filter_map(|&sch| {
                        let per_subject: Vec<f64> = ids
                            .iter()
                            .filter_map(|id| {
                                let rs: Vec<&RunRow> = rows
                                    .iter()
                                    .filter(|r| &r.subject == id && r.env == env && r.scheme == sch)
                                    .collect();
                                let m = mean_of(&rs, |r| {
                                    super::scores::Scores::with_rules(&r.metrics, ha, wl).adjusted
                                });
                                m.is_finite().then_some(m)
                            })
                            .collect();
                        (!per_subject.is_empty()).then(|| {
                            (
                                sch,
                                per_subject.iter().sum::<f64>() / per_subject.len() as f64,
                            )
                        })
                    })
                    .collect();
                order.sort_by(|a, b| b.1.total_cmp(&a.1));
                out.push(Ranking {
                    env,
                    human_action: ha,
                    workload: wl,
                    order,
                });
            }
        }
    }
    out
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
            let mut run_acc = BTreeMap::new();
            let mut run_eeg = BTreeMap::new();
            for env in ENVS {
                let e: Vec<&RunRow> = co_fb.iter().copied().filter(|r| r.env == env).collect();
                measured_d.insert(env.name().to_string(), mean_of(&e, |r| r.disparity));
                run_acc.insert(env.name().to_string(), mean_of(&e, |r| r.exec_accuracy));
                let eeg: Vec<&RunRow> = rows
                    .iter()
                    .filter(|r| r.subject == s.id && r.scheme == Scheme::EegNb && r.env == env)
                    .collect();
                run_eeg.insert(env.name().to_string(), mean_of(&eeg, |r| r.exec_accuracy));
            }
            subject_dindex_of(&s.id, s.calibration, p_block, measured_d, run_acc, run_eeg)
        })
        .collect()
}

/// One subject's d-index from its calibration, its Co-FB block rate and what its runs measured.
pub fn subject_dindex_of(
    subject: &str,
    calibration: CalibrationCells,
    p_block: f64,
    measured_d: BTreeMap<String, f64>,
    run_acc_co_fb: BTreeMap<String, f64>,
    run_acc_eeg_nb: BTreeMap<String, f64>,
) -> SubjectDIndex {
    let paper_in = PaperInputs::of(&calibration, p_block, W1Reading::Agree);
    let alt_in = PaperInputs::of(&calibration, p_block, W1Reading::AgreeCorrect);
    let at = |f: &dyn Fn(f64) -> f64| -> BTreeMap<String, f64> {
        measured_d.iter().map(|(k, d)| (k.clone(), f(*d))).collect()
    };
    SubjectDIndex {
        subject: subject.to_string(),
        calibration,
        p_block,
        paper_acc_at_measured_d: at(&|d| paper_model::evaluate(&paper_in, d).acc_c),
        tree_acc_at_measured_d: at(&|d| dindex::evaluate(&calibration, d, p_block).acc_c),
        measured_d,
        run_acc_co_fb,
        run_acc_eeg_nb,
        paper: paper_model::curve(&paper_in),
        paper_agree_correct: paper_model::curve(&alt_in),
        tree: dindex::curve(&calibration, p_block),
    }
}

/// The three d-index quantities the paper correlates with Acc_pp.
pub const CORRELATED: [&str; 3] = ["delta_acc", "ath_r", "ath_e"];

/// The value of `y` (one of [`CORRELATED`]) at grid index `k` of one model's curve.
pub fn dvalue(s: &SubjectDIndex, model: DModel, k: usize, y: &str) -> Option<f64> {
    match model {
        DModel::Paper => s.paper.get(k).and_then(|p| match y {
            "delta_acc" => Some(p.delta_acc),
            "ath_r" => Some(p.ath_r),
            "ath_e" => Some(p.ath_e),
            "acc_c" => Some(p.acc_c),
            _ => None,
        }),
        DModel::Tree => s.tree.get(k).and_then(|p| match y {
            "delta_acc" => Some(p.delta_acc),
            "ath_r" => Some(p.ath_r),
            "ath_e" => Some(p.ath_e),
            "acc_c" => Some(p.acc_c),
            _ => None,
        }),
    }
}

pub fn correlations(di: &[SubjectDIndex]) -> Vec<Correlation> {
    let mut out = Vec::new();
    let acc_pp: Vec<f64> = di.iter().map(|s| s.calibration.acc_pp).collect();
    for model in [DModel::Paper, DModel::Tree] {
        for (k, d) in dindex::d_grid().into_iter().enumerate() {
            for yname in CORRELATED {
                let y: Vec<f64> = di
                    .iter()
                    .filter_map(|s| dvalue(s, model, k, yname))
                    .collect();
                let (r, p) = match pearsonr(&acc_pp, &y) {
                    Ok(res) if y.len() >= MIN_CORRELATED => (opt(res.r), opt(res.pvalue)),
                    _ => (None, None),
                };
                out.push(Correlation {
                    model,
                    d,
                    x: "acc_pp".into(),
                    y: yname.into(),
                    n: y.len(),
                    r,
                    p,
                });
            }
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

    pub fn correlation(&self, model: DModel, d: f64, y: &str) -> Option<&Correlation> {
        self.correlations
            .iter()
            .find(|c| c.model == model && (c.d - d).abs() < 1e-9 && c.y == y)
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

/// A p-value for prose: three significant digits, "n/a" when undefined.
pub fn fmt_p(p: Option<f64>) -> String {
    match p {
        None => "n/a".into(),
        Some(p) if p < 1e-3 => format!("{p:.2e}"),
        Some(p) => format!("{p:.3}"),
    }
}
