//! Everything a study writes: per-run CSV, the tidy summary CSV, the statistics JSON, the
//! figures and REPORT.md. Every file is written atomically.

use super::analysis::{fmt_p, metric, Claim, DatasetAnalysis, METRICS};
use super::runner::ENVS;
use super::{DatasetResults, StudyError, StudyResults};
use crate::plots::{
    self, BarGrid, BarPanel, BarSeries, Heatmap, HeatmapGrid, Line, LineGrid, LinePanel,
};
use crate::stats::dindex::d_grid;
use copilot_core::scheme::Scheme;
use copilot_env::EnvVariant;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

fn write(path: &Path, text: &str) -> Result<(), StudyError> {
    copilot_shared::artifact::write_atomic(path, text.as_bytes()).map_err(|e| StudyError::Write {
        path: path.to_path_buf(),
        detail: e.to_string(),
    })
}

/// The paper's reported values (quoted), for the side-by-side table: (dataset role, scheme,
/// metric key, label, mean, sd, note).
pub struct PaperValue {
    pub low_set: bool,
    pub scheme: Scheme,
    pub metric: &'static str,
    pub quote: &'static str,
    pub mean: f64,
    pub sd: Option<f64>,
}

pub const PAPER: [PaperValue; 9] = [
    PaperValue {
        low_set: false,
        scheme: Scheme::Td3,
        metric: "approach_score",
        quote: "TD3 visible score ~1068 (target-approaching score)",
        mean: 1068.0,
        sd: None,
    },
    PaperValue {
        low_set: false,
        scheme: Scheme::CoFb,
        metric: "visible_targets",
        quote: "Co-FB visible 61.75 +- 18.66 (compared with targets reached)",
        mean: 61.75,
        sd: Some(18.66),
    },
    PaperValue {
        low_set: false,
        scheme: Scheme::CoFb,
        metric: "approach_score",
        quote: "Co-FB visible 61.75 +- 18.66 (compared with the approach score)",
        mean: 61.75,
        sd: Some(18.66),
    },
    PaperValue {
        low_set: false,
        scheme: Scheme::CoFb,
        metric: "workload_pct",
        quote: "Co-FB workload 10.81% +- 2.69%",
        mean: 10.81,
        sd: Some(2.69),
    },
    PaperValue {
        low_set: false,
        scheme: Scheme::CoFb,
        metric: "adjusted",
        quote: "Co-FB adjusted 406.66 +- 147.28",
        mean: 406.66,
        sd: Some(147.28),
    },
    PaperValue {
        low_set: false,
        scheme: Scheme::EegNb,
        metric: "adjusted",
        quote: "EEG-NB adjusted 148.33 +- 279.19",
        mean: 148.33,
        sd: Some(279.19),
    },
    PaperValue {
        low_set: false,
        scheme: Scheme::Td3,
        metric: "adjusted",
        quote: "TD3 adjusted 92.67 +- 5.42",
        mean: 92.67,
        sd: Some(5.42),
    },
    PaperValue {
        low_set: true,
        scheme: Scheme::CoFb,
        metric: "adjusted",
        quote: "BCI-2a Co-FB 71.18 +- 37.76",
        mean: 71.18,
        sd: Some(37.76),
    },
    PaperValue {
        low_set: true,
        scheme: Scheme::CoFbSp,
        metric: "adjusted",
        quote: "BCI-2a Co-FB-SP 139.53 +- 39.71",
        mean: 139.53,
        sd: Some(39.71),
    },
];

fn pm(mean: f64, sd: f64) -> String {
    if mean.is_finite() {
        format!("{mean:.2} +- {sd:.2}")
    } else {
        "n/a".into()
    }
}

/// Per-run CSV.
pub fn runs_csv(res: &StudyResults) -> String {
    let mut s = String::from("dataset,subject,env,scheme,rep,env_seed,td3_role,blocker,steps,visible_targets,approach_score,invisible_targets,fails,blocks,human_action_pct,workload_pct,closer,away,halts,human_only,td3_only,shared,aggregated,score_human_action,score_workload,adjusted,disparity,exec_accuracy,a_pp_accuracy\n");
    for d in &res.datasets {
        for r in &d.rows {
            let m = &r.metrics;
            let _ = writeln!(
                s,
                "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{:.4},{:.4},{},{},{},{},{},{},{},{:.4},{:.4},{:.4},{:.6},{:.6},{:.6}",
                r.dataset,
                r.subject,
                r.env.name(),
                r.scheme.name(),
                r.rep,
                r.env_seed,
                res.machine.machine.short(),
                res.machine.blocker.short(),
                m.steps,
                m.visible,
                m.approach_score(),
                m.invisible,
                m.fails,
                m.blocks,
                m.human_action_pct(),
                m.workload_pct(),
                m.closer,
                m.away,
                m.halts,
                m.human_only,
                m.td3_only,
                m.shared,
                r.scores.aggregated,
                r.scores.score_human_action,
                r.scores.score_workload,
                r.scores.adjusted,
                r.disparity,
                r.exec_accuracy,
                r.a_pp_accuracy
            );
        }
    }
    s
}

/// Tidy summary: one row per subject x env x scheme x metric (mean over repetitions).
pub fn tidy_csv(res: &StudyResults) -> String {
    let mut s = String::from("dataset,subject,env,scheme,metric,value\n");
    for d in &res.datasets {
        for v in &d.values {
            let _ = writeln!(
                s,
                "{},{},{},{},{},{}",
                v.dataset,
                v.subject,
                v.env.name(),
                v.scheme.name(),
                v.metric,
                v.value
            );
        }
    }
    s
}

/// The statistics JSON: configuration, agents, summaries, p-value matrices, d-index, claims.
pub fn statistics_json(res: &StudyResults) -> serde_json::Value {
    serde_json::json!({
        "software": format!("copilot {}", env!("CARGO_PKG_VERSION")),
        "config": res.config,
        "agents": agents_json(res),
        "metrics": METRICS.iter().map(|m| serde_json::json!({"key": m.key, "label": m.label, "unit": m.unit})).collect::<Vec<_>>(),
        "datasets": res.datasets.iter().map(|d| serde_json::json!({
            "dataset": d.analysis.dataset,
            "source": d.source.describe(),
            "subjects": d.subjects,
            "analysis": d.analysis,
        })).collect::<Vec<_>>(),
        "claims": res.claims,
        "timings": res.timings,
        "runtime": res.runtime,
    })
}

fn agents_json(res: &StudyResults) -> serde_json::Value {
    let humans: Vec<String> = res
        .datasets
        .iter()
        .flat_map(|d| d.subjects.iter().map(|s| s.human.kind().to_string()))
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .collect();
    serde_json::json!({
        "human": humans,
        "td3_role": res.machine.machine.kind(),
        "td3_role_is_stand_in": res.machine.machine.is_stand_in(),
        "blocker": res.machine.blocker.kind(),
        "blocker_is_stand_in": res.machine.blocker.is_stand_in(),
        "notes": res.machine.notes,
    })
}

fn env_label(e: EnvVariant) -> &'static str {
    match e {
        EnvVariant::Visible => "visible-only env",
        EnvVariant::Invisible => "env with invisible targets",
    }
}

fn bar_panels(a: &DatasetAnalysis, d: &DatasetResults, keys: &[&str]) -> Vec<BarPanel> {
    let ids: Vec<String> = d.subjects.iter().map(|s| s.id.clone()).collect();
    keys.iter()
        .filter_map(|k| metric(k))
        .map(|m| BarPanel {
            title: m.label.to_string(),
            y_label: m.unit.to_string(),
            groups: a.schemes.iter().map(|s| s.label().to_string()).collect(),
            series: ENVS
                .iter()
                .map(|env| BarSeries {
                    name: env_label(*env).to_string(),
                    mean_sd: a
                        .schemes
                        .iter()
                        .map(|s| {
                            a.summary(*env, *s, m.key)
                                .map(|x| (x.mean, x.sd))
                                .unwrap_or((f64::NAN, f64::NAN))
                        })
                        .collect(),
                    points: a
                        .schemes
                        .iter()
                        .map(|s| super::analysis::column(&d.values, &ids, *env, *s, m.key))
                        .collect(),
                })
                .collect(),
        })
        .collect()
}

fn agents_caption(res: &StudyResults) -> String {
    format!(
        "TD3 role: {}; blocker: {}",
        res.machine.machine.short(),
        res.machine.blocker.short()
    )
}

/// Draw every figure of one dataset; returns the written paths.
pub fn figures(
    res: &StudyResults,
    d: &DatasetResults,
    dir: &Path,
) -> Result<Vec<PathBuf>, StudyError> {
    let a = &d.analysis;
    let name = &a.dataset;
    let caption = agents_caption(res);
    let mut out = Vec::new();
    let pe = |e: plots::PlotError| StudyError::Write {
        path: dir.to_path_buf(),
        detail: e.to_string(),
    };
    let six = [
        "approach_score",
        "visible_targets",
        "invisible_targets",
        "fails",
        "blocks",
        "human_action_pct",
        "workload_pct",
        "exec_accuracy",
    ];
    let fig = BarGrid {
        name: format!("metrics_{name}"),
        title: format!(
            "{name}: the six metrics per scheme (mean +- SD over {} subjects; dots = subjects; {} steps; {caption})",
            a.n_subjects, res.config.steps
        ),
        cols: 4,
        panels: bar_panels(a, d, &six),
    };
    out.extend(plots::save(&fig, &dir.join(format!("metrics_{name}"))).map_err(pe)?);
    let fig = BarGrid {
        name: format!("scores_{name}"),
        title: format!("{name}: weighted and adjusted scores (mean +- SD; {caption})"),
        cols: 2,
        panels: bar_panels(
            a,
            d,
            &[
                "aggregated",
                "score_human_action",
                "score_workload",
                "adjusted",
            ],
        ),
    };
    out.extend(plots::save(&fig, &dir.join(format!("scores_{name}"))).map_err(pe)?);
    for env in ENVS {
        let panels = [
            "approach_score",
            "visible_targets",
            "invisible_targets",
            "fails",
            "blocks",
            "human_action_pct",
            "workload_pct",
            "adjusted",
        ]
        .iter()
        .filter_map(|k| {
            let m = metric(k)?;
            let pm = a.pvalues.iter().find(|p| p.env == env && p.metric == *k)?;
            Some(Heatmap {
                title: m.label.to_string(),
                labels: pm.schemes.iter().map(|s| s.label().to_string()).collect(),
                values: pm.p.clone(),
            })
        })
        .collect();
        let fig = HeatmapGrid {
            name: format!("pvalues_{name}_{}", env.name()),
            title: format!(
                "{name}, {}: Wilcoxon p-values between schemes ({} subjects)",
                env_label(env),
                a.n_subjects
            ),
            cols: 4,
            panels,
        };
        out.extend(
            plots::save(&fig, &dir.join(format!("pvalues_{name}_{}", env.name()))).map_err(pe)?,
        );
    }
    if !a.dindex.is_empty() {
        let per_subject = |f: fn(&crate::stats::dindex::DPoint) -> f64, legend: bool| {
            a.dindex
                .iter()
                .map(|s| Line {
                    name: s.subject.clone(),
                    points: s.curve.iter().map(|p| (p.d, f(p))).collect(),
                    dashed: false,
                    legend,
                })
                .collect::<Vec<_>>()
        };
        let fig = LineGrid {
            name: format!("dindex_{name}"),
            title: format!(
                "{name}: d-index model of Co-FB (P(b=1) from the runs, decoders from calibration)"
            ),
            cols: 3,
            panels: vec![
                LinePanel {
                    title: "Co-FB accuracy Acc_c against disparity d".into(),
                    x_label: "disparity d = P(a_r != intended move)".into(),
                    y_label: "Acc_c (fraction of correct moves)".into(),
                    lines: per_subject(|p| p.acc_c, true),
                    markers: Vec::new(),
                    x_range: Some((0.0, 1.0)),
                    y_range: Some((0.0, 1.0)),
                },
                LinePanel {
                    title: "Accuracy gain dAcc = Acc_c - Acc_pp".into(),
                    x_label: "disparity d".into(),
                    y_label: "dAcc (fraction)".into(),
                    lines: per_subject(|p| p.delta_acc, false),
                    markers: Vec::new(),
                    x_range: Some((0.0, 1.0)),
                    y_range: None,
                },
                LinePanel {
                    title: "TD3 control authority Ath_r (Ath_e = 1 - Ath_r)".into(),
                    x_label: "disparity d".into(),
                    y_label: "Ath_r (fraction of steps)".into(),
                    lines: per_subject(|p| p.ath_r, false),
                    markers: Vec::new(),
                    x_range: Some((0.0, 1.0)),
                    y_range: Some((0.0, 1.0)),
                },
            ],
        };
        out.extend(plots::save(&fig, &dir.join(format!("dindex_{name}"))).map_err(pe)?);
        let picks = [0usize, 5, 10];
        let scatter = |f: fn(&crate::stats::dindex::DPoint) -> f64, y: &str| {
            let mut markers = Vec::new();
            let mut lines = Vec::new();
            for (ci, &k) in picks.iter().enumerate() {
                let xs: Vec<f64> = a.dindex.iter().map(|s| s.calibration.acc_pp).collect();
                let ys: Vec<f64> = a
                    .dindex
                    .iter()
                    .filter_map(|s| s.curve.get(k).map(f))
                    .collect();
                for (x, yv) in xs.iter().zip(&ys) {
                    markers.push((*x, *yv, ci));
                }
                let d = d_grid()[k];
                let corr = a
                    .correlations
                    .iter()
                    .find(|c| (c.d - d).abs() < 1e-9 && c.y == y);
                let (r, p) = corr.map(|c| (c.r, c.p)).unwrap_or((None, None));
                lines.push(Line {
                    name: format!(
                        "d = {d:.1}: r = {}, p = {}",
                        r.map(|r| format!("{r:.3}")).unwrap_or_else(|| "n/a".into()),
                        fmt_p(p)
                    ),
                    points: fit_line(&xs, &ys),
                    dashed: false,
                    legend: true,
                });
            }
            (markers, lines)
        };
        let (m1, l1) = scatter(|p| p.delta_acc, "delta_acc");
        let (m2, l2) = scatter(|p| p.ath_r, "ath_r");
        let fig = LineGrid {
            name: format!("correlation_{name}"),
            title: format!(
                "{name}: Pearson correlation across subjects (least-squares lines; one dot per subject)"
            ),
            cols: 2,
            panels: vec![
                LinePanel {
                    title: "EEG accuracy vs Co-FB accuracy gain".into(),
                    x_label: "Acc_pp (fused EEG accuracy, fraction)".into(),
                    y_label: "dAcc = Acc_c - Acc_pp".into(),
                    lines: l1,
                    markers: m1,
                    x_range: None,
                    y_range: None,
                },
                LinePanel {
                    title: "EEG accuracy vs TD3 control authority".into(),
                    x_label: "Acc_pp (fused EEG accuracy, fraction)".into(),
                    y_label: "Ath_r (fraction of steps)".into(),
                    lines: l2,
                    markers: m2,
                    x_range: None,
                    y_range: None,
                },
            ],
        };
        out.extend(plots::save(&fig, &dir.join(format!("correlation_{name}"))).map_err(pe)?);
    }
    Ok(out)
}

/// The least-squares line through the points, over their x range.
fn fit_line(x: &[f64], y: &[f64]) -> Vec<(f64, f64)> {
    let n = x.len().min(y.len());
    if n < 2 {
        return Vec::new();
    }
    let mx = x.iter().take(n).sum::<f64>() / n as f64;
    let my = y.iter().take(n).sum::<f64>() / n as f64;
    let sxx: f64 = x.iter().take(n).map(|v| (v - mx).powi(2)).sum();
    let sxy: f64 = x
        .iter()
        .zip(y)
        .take(n)
        .map(|(a, b)| (a - mx) * (b - my))
        .sum();
    if sxx <= 0.0 {
        return Vec::new();
    }
    let b = sxy / sxx;
    let lo = x.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = x.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    vec![(lo, my + b * (lo - mx)), (hi, my + b * (hi - mx))]
}

fn claims_md(claims: &[Claim]) -> String {
    let mut s = String::from("| claim | holds here | evidence |\n|---|---|---|\n");
    for c in claims {
        let h = match c.holds {
            Some(true) => "yes",
            Some(false) => "**no**",
            None => "undecided",
        };
        let _ = writeln!(
            s,
            "| {} | {h} | {} |",
            c.claim,
            c.evidence.replace('|', "/")
        );
    }
    s
}

fn paper_table(res: &StudyResults) -> String {
    let mut s = String::from(
        "| paper (quoted) | paper | ours, visible-only env | ours, env with invisible targets |\n|---|---|---|---|\n",
    );
    for p in &PAPER {
        let set = if p.low_set {
            res.low_set()
        } else {
            res.main_set()
        };
        let cell = |env| {
            set.and_then(|d| d.analysis.summary(env, p.scheme, p.metric))
                .map(|x| pm(x.mean, x.sd))
                .unwrap_or_else(|| "not run".into())
        };
        let paper = match p.sd {
            Some(sd) => format!("{:.2} +- {sd:.2}", p.mean),
            None => format!("~{:.0}", p.mean),
        };
        let ours_metric = metric(p.metric).map(|m| m.label).unwrap_or(p.metric);
        let _ = writeln!(
            s,
            "| {} [{} / {}] | {paper} | {} | {} |",
            p.quote,
            set.map(|d| d.analysis.dataset.as_str()).unwrap_or("-"),
            ours_metric,
            cell(EnvVariant::Visible),
            cell(EnvVariant::Invisible)
        );
    }
    s
}

fn scheme_table(a: &DatasetAnalysis, env: EnvVariant, keys: &[&str]) -> String {
    let mut s = String::from("| scheme |");
    for k in keys {
        let m = metric(k);
        let _ = write!(
            s,
            " {} ({}) |",
            m.map(|m| m.label).unwrap_or(k),
            m.map(|m| m.unit).unwrap_or("")
        );
    }
    s.push_str("\n|---|");
    for _ in keys {
        s.push_str("---|");
    }
    s.push('\n');
    for sch in &a.schemes {
        let _ = write!(s, "| {} |", sch.label());
        for k in keys {
            let cell = a
                .summary(env, *sch, k)
                .map(|x| pm(x.mean, x.sd))
                .unwrap_or_default();
            let _ = write!(s, " {cell} |");
        }
        s.push('\n');
    }
    s
}

fn dindex_table(a: &DatasetAnalysis) -> String {
    let mut s = String::from("| subject | Acc_fc | Acc_bp | Acc_pp | P(a_fc=a_bp) | Acc_e1 | Acc_e2 | P(b=1) | d measured (vis / inv) | Acc_c model at measured d (vis / inv) | Co-FB run accuracy (vis / inv) | EEG-NB run accuracy (vis / inv) | Acc_c d=0 / 0.5 / 1 |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for d in &a.dindex {
        let c = &d.calibration;
        let two = |m: &std::collections::BTreeMap<String, f64>| {
            format!(
                "{:.3} / {:.3}",
                m.get("visible").copied().unwrap_or(f64::NAN),
                m.get("invisible").copied().unwrap_or(f64::NAN)
            )
        };
        let at = |k: usize| d.curve.get(k).map(|p| p.acc_c).unwrap_or(f64::NAN);
        let _ = writeln!(
            s,
            "| {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.4} | {} | {} | {} | {} | {:.3} / {:.3} / {:.3} |",
            d.subject,
            c.acc_fc,
            c.acc_bp,
            c.acc_pp,
            c.p_agree,
            c.acc_e1,
            c.acc_e2,
            d.p_block,
            two(&d.measured_d),
            two(&d.model_acc_at_measured_d),
            two(&d.run_acc_co_fb),
            two(&d.run_acc_eeg_nb),
            at(0),
            at(5),
            at(10)
        );
    }
    s
}

fn correlation_table(a: &DatasetAnalysis) -> String {
    let mut s =
        String::from("| d | r(Acc_pp, dAcc) | p | r(Acc_pp, Ath_r) | p |\n|---|---|---|---|---|\n");
    for d in d_grid() {
        let get = |y: &str| {
            a.correlations
                .iter()
                .find(|c| (c.d - d).abs() < 1e-9 && c.y == y)
                .map(|c| (c.r, c.p))
                .unwrap_or((None, None))
        };
        let (r1, p1) = get("delta_acc");
        let (r2, p2) = get("ath_r");
        let r = |v: Option<f64>| v.map(|v| format!("{v:.3}")).unwrap_or_else(|| "n/a".into());
        let _ = writeln!(
            s,
            "| {d:.1} | {} | {} | {} | {} |",
            r(r1),
            fmt_p(p1),
            r(r2),
            fmt_p(p2)
        );
    }
    s
}

fn pvalue_rows(a: &DatasetAnalysis, env: EnvVariant) -> String {
    let mut s = String::from("| Co-FB vs | visible targets | approach score | invisible targets | fails | blocks | human action | workload | adjusted |\n|---|---|---|---|---|---|---|---|---|\n");
    for other in a.schemes.iter().filter(|s| **s != Scheme::CoFb) {
        let _ = write!(s, "| {} |", other.label());
        for k in [
            "visible_targets",
            "approach_score",
            "invisible_targets",
            "fails",
            "blocks",
            "human_action_pct",
            "workload_pct",
            "adjusted",
        ] {
            let _ = write!(s, " {} |", fmt_p(a.pvalue(env, k, Scheme::CoFb, *other)));
        }
        s.push('\n');
    }
    s
}

/// The provenance lines that say which runtime produced the numbers.
fn runtime_md(res: &StudyResults) -> String {
    let r = &res.runtime;
    let mut s = format!(
        "- runtime: **{}**: {}; {} runs, total run time {:.2} s\n",
        r.runtime, r.description, r.runs, r.run_seconds
    );
    if let Some(i) = &r.ipc {
        let _ = writeln!(
            s,
            "- multi-process latency over all {} runs ({} steps with timestamps; step 0 of each run, which includes start-up, excluded): end-to-end (state published -> its action received by the environment) p50 {:.1} us, p99 {:.1} us, max {:.1} us; lockstep step cycle p50 {:.1} us, p99 {:.1} us; {} processes per run besides the orchestrator, {:.2} s of `copilot run` wall time summed over the runs; deadline misses {}, malformed frames {}, late frames {}",
            i.runs,
            i.latency_steps,
            i.end_to_end_p50_us,
            i.end_to_end_p99_us,
            i.end_to_end_max_us,
            i.step_p50_us,
            i.step_p99_us,
            i.processes_per_run,
            i.run_process_seconds,
            i.deadline_misses,
            i.malformed_frames,
            i.late_frames
        );
    }
    s
}

/// REPORT.md.
pub fn report_md(res: &StudyResults, command: &str, figures: &[PathBuf]) -> String {
    let mut s = String::new();
    let cfg = &res.config;
    let _ = writeln!(
        s,
        "# Reproduction of Phang & Hirata: multiagent copilot for shared autonomy\n"
    );
    let stand_in = res.machine.machine.is_stand_in()
        || res.machine.blocker.is_stand_in()
        || res
            .datasets
            .iter()
            .any(|d| d.subjects.iter().any(|x| x.human.is_stand_in()));
    if stand_in {
        let _ = writeln!(
            s,
            "> **Stand-in agents.** At least one role below is a stand-in, not the paper's agent. Numbers from a stand-in say how the copilot tree behaves with that stand-in; they are not a reproduction of the paper's agent. In particular, results labelled \"TD3\" as a *scheme* use whatever policy fills the TD3 role: here **{}**.\n",
            res.machine.machine.short()
        );
    }
    let _ = writeln!(s, "## Configuration and provenance\n");
    let _ = writeln!(s, "- command: `{command}`");
    let _ = writeln!(s, "- software: copilot {}", env!("CARGO_PKG_VERSION"));
    let _ = writeln!(
        s,
        "- master seed {}, {} seed(s) per subject, {} steps per run, {} {}",
        cfg.master_seed,
        cfg.seeds_per_subject,
        cfg.steps,
        cfg.workers,
        if res.runtime.ipc.is_some() {
            "concurrent runs"
        } else {
            "worker threads"
        }
    );
    s.push_str(&runtime_md(res));
    for d in &res.datasets {
        let _ = writeln!(
            s,
            "- dataset `{}`: {}; {} subjects; schemes: {}; {} runs",
            d.analysis.dataset,
            d.source.describe(),
            d.subjects.len(),
            d.analysis
                .schemes
                .iter()
                .map(|x| x.label())
                .collect::<Vec<_>>()
                .join(", "),
            d.rows.len()
        );
    }
    let humans: std::collections::BTreeSet<&str> = res
        .datasets
        .iter()
        .flat_map(|d| d.subjects.iter().map(|x| x.human.kind()))
        .collect();
    let _ = writeln!(
        s,
        "- human agent: {}",
        humans.into_iter().collect::<Vec<_>>().join("; ")
    );
    let _ = writeln!(s, "- TD3 role: {}", res.machine.machine.kind());
    let _ = writeln!(s, "- blocker: {}", res.machine.blocker.kind());
    for n in &res.machine.notes {
        let _ = writeln!(s, "- note: {n}");
    }
    let _ = writeln!(
        s,
        "- seeds: every run's environment and agent streams derive from (master seed, dataset, subject, repetition, environment), not from the scheme: all schemes of a subject see the same targets and decoder noise (paired design)."
    );
    let _ = writeln!(s, "\n## Metric definitions\n");
    let _ = writeln!(s, "- **Visible score** is reported two ways: *targets reached* (`visible_targets`) and the *target-approaching score* (`approach_score` = closer moves + targets; a move onto the target counts as both). The paper's TD3 visible score of ~1068 in 1000 steps exceeds the ~93 targets an oracle can reach, so the paper's visible score is the approach score.");
    let _ = writeln!(s, "- human action = 100 N_human / (N_human + N_td3), a step where the executed move had shared authority counts for both; workload = 100 x (steps decided by the human's decoded command alone) / steps (TD3 0 %, EEG-NB 100 %).");
    let _ = writeln!(s, "- aggregated = 1 x visible targets + 10 x invisible targets - 10 x fails - 5 x blocks; score_human_action = aggregated x (1 + human action fraction); score_workload = aggregated x (2 - workload fraction); **adjusted = mean of the two**.");
    let _ = writeln!(s, "- Mean +- SD over subjects (sample SD, n - 1), each subject the mean over its repetitions. Statistics: two-sided Wilcoxon signed-rank across subjects with SciPy 1.17.1 defaults; Pearson r with its t-test p.\n");
    let _ = writeln!(s, "## Paper vs ours\n");
    let _ = writeln!(s, "The paper does not state for each figure which environment it comes from, so both are shown.\n");
    s.push_str(&paper_table(res));
    let _ = writeln!(s, "\n## The paper's qualitative claims, evaluated here\n");
    s.push_str(&claims_md(&res.claims));
    for d in &res.datasets {
        let a = &d.analysis;
        let _ = writeln!(
            s,
            "\n## Dataset `{}` ({} subjects)\n",
            a.dataset, a.n_subjects
        );
        for env in ENVS {
            let _ = writeln!(s, "### Metrics, {}\n", env_label(env));
            s.push_str(&scheme_table(
                a,
                env,
                &[
                    "approach_score",
                    "visible_targets",
                    "invisible_targets",
                    "fails",
                    "blocks",
                    "human_action_pct",
                    "workload_pct",
                ],
            ));
            let _ = writeln!(s, "\n### Scores, {}\n", env_label(env));
            s.push_str(&scheme_table(
                a,
                env,
                &[
                    "aggregated",
                    "score_human_action",
                    "score_workload",
                    "adjusted",
                ],
            ));
            let _ = writeln!(
                s,
                "\n### Wilcoxon p-values of Co-FB against each scheme, {}\n",
                env_label(env)
            );
            s.push_str(&pvalue_rows(a, env));
            s.push('\n');
        }
        let _ = writeln!(s, "### d-index (Section 2.6; model in docs/STUDY.md)\n");
        s.push_str(&dindex_table(a));
        let _ = writeln!(s, "\nPearson correlation across subjects:\n");
        s.push_str(&correlation_table(a));
    }
    let _ = writeln!(s, "\n## Files\n");
    let _ = writeln!(s, "- `runs.csv`: one row per run; `summary.csv`: tidy (dataset, subject, env, scheme, metric, value), subject means over repetitions; `statistics.json`: everything above including every p-value matrix and d-index curve.");
    for f in figures {
        if let Some(n) = f.file_name() {
            let _ = writeln!(s, "- `{}`", n.to_string_lossy());
        }
    }
    let _ = writeln!(s, "\n## Timings\n");
    for t in &res.timings {
        let _ = writeln!(s, "- {}: {:.2} s", t.phase, t.seconds);
    }
    s
}

/// Write every output into `dir`; returns the paths written.
pub fn write_all(
    res: &StudyResults,
    dir: &Path,
    command: &str,
    progress: bool,
) -> Result<Vec<PathBuf>, StudyError> {
    std::fs::create_dir_all(dir).map_err(|e| StudyError::Write {
        path: dir.to_path_buf(),
        detail: e.to_string(),
    })?;
    let mut written = Vec::new();
    let runs = dir.join("runs.csv");
    write(&runs, &runs_csv(res))?;
    written.push(runs);
    let tidy = dir.join("summary.csv");
    write(&tidy, &tidy_csv(res))?;
    written.push(tidy);
    let pb = super::bar(progress, res.datasets.len() as u64, "figures");
    let mut figs = Vec::new();
    for d in &res.datasets {
        pb.set_message(d.analysis.dataset.clone());
        figs.extend(figures(res, d, dir)?);
        pb.inc(1);
    }
    pb.finish();
    let stats = dir.join("statistics.json");
    let text = serde_json::to_string_pretty(&statistics_json(res))
        .map_err(|e| StudyError::Internal(format!("encoding the statistics JSON: {e}")))?;
    write(&stats, &text)?;
    written.push(stats);
    let report = dir.join("REPORT.md");
    write(&report, &report_md(res, command, &figs))?;
    written.push(report);
    written.extend(figs);
    Ok(written)
}
