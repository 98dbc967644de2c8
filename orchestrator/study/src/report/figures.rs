//! The study's figures: bar panels per dataset, the d-index heatmaps and the correlation
//! scatter plots.

use super::*;

pub(super) fn env_label(e: EnvVariant) -> &'static str {
    match e {
        EnvVariant::Visible => "visible-only env",
        EnvVariant::Invisible => "env with invisible targets",
    }
}

pub(super) fn bar_panels(a: &DatasetAnalysis, d: &DatasetResults, keys: &[&str]) -> Vec<BarPanel> {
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
                        .map(|s| crate::analysis::column(&d.values, &ids, *env, *s, m.key))
                        .collect(),
                })
                .collect(),
        })
        .collect()
}

pub(super) fn agents_caption(res: &StudyResults) -> String {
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
        let k_of = |d: f64| d_grid().iter().position(|g| (g - d).abs() < 1e-9);
        let per_subject = |model: DModel, y: &'static str, dashed: bool, legend: bool| {
            a.dindex
                .iter()
                .map(|s| Line {
                    name: s.subject.clone(),
                    points: d_grid()
                        .into_iter()
                        .filter_map(|d| Some((d, dvalue(s, model, k_of(d)?, y)?)))
                        .collect(),
                    dashed,
                    legend,
                })
                .collect::<Vec<_>>()
        };
        let panel = |title: String, y_label: &str, lines: Vec<Line>, unit: bool| LinePanel {
            title,
            x_label: "disparity d = P(a_r != intended move)".into(),
            y_label: y_label.into(),
            lines,
            markers: Vec::new(),
            x_range: Some((0.0, 1.0)),
            y_range: unit.then_some((0.0, 1.0)),
        };
        let mut authority = per_subject(DModel::Paper, "ath_e", false, false);
        authority.extend(per_subject(DModel::Paper, "ath_r", true, false));
        let fig = LineGrid {
            name: format!("dindex_{name}"),
            title: format!(
                "{name}: d-index, the paper's equations (Section 2.6; top) and the tree model (bottom); P(b=1) from the runs, decoders from calibration"
            ),
            cols: 3,
            panels: vec![
                panel(
                    "Paper: Co-FB accuracy Acc_c".into(),
                    "Acc_c",
                    per_subject(DModel::Paper, "acc_c", false, true),
                    true,
                ),
                panel(
                    "Paper: gain dAcc = Acc_c - Acc_pp".into(),
                    "dAcc",
                    per_subject(DModel::Paper, "delta_acc", false, false),
                    false,
                ),
                panel(
                    "Paper: Ath_e (solid), Ath_r (dashed)".into(),
                    "authority",
                    authority,
                    false,
                ),
                panel(
                    "Tree model: Co-FB accuracy".into(),
                    "Acc_c (tree model)",
                    per_subject(DModel::Tree, "acc_c", false, false),
                    true,
                ),
                panel(
                    "Tree model: gain over Acc_pp".into(),
                    "dAcc (tree model)",
                    per_subject(DModel::Tree, "delta_acc", false, false),
                    false,
                ),
                panel(
                    "Tree model: TD3 authority (human = 1 - it)".into(),
                    "Ath_r (tree model)",
                    per_subject(DModel::Tree, "ath_r", false, false),
                    true,
                ),
            ],
        };
        out.extend(plots::save(&fig, &dir.join(format!("dindex_{name}"))).map_err(pe)?);
        let picks = [0usize, 5, 10];
        let xs: Vec<f64> = a.dindex.iter().map(|s| s.calibration.acc_pp).collect();
        let scatter = |y: &str| {
            let mut markers = Vec::new();
            let mut lines = Vec::new();
            for (ci, &k) in picks.iter().enumerate() {
                let ys: Vec<f64> = a
                    .dindex
                    .iter()
                    .filter_map(|s| dvalue(s, DModel::Paper, k, y))
                    .collect();
                for (x, yv) in xs.iter().zip(&ys) {
                    markers.push((*x, *yv, ci));
                }
                let d = d_grid()[k];
                let (r, p) = a
                    .correlation(DModel::Paper, d, y)
                    .map(|c| (c.r, c.p))
                    .unwrap_or((None, None));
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
        let scatter_panel = |title: &str, y_label: &str, y: &str| {
            let (markers, lines) = scatter(y);
            LinePanel {
                title: title.into(),
                x_label: "Acc_pp (fused EEG accuracy, fraction)".into(),
                y_label: y_label.into(),
                lines,
                markers,
                x_range: None,
                y_range: None,
            }
        };
        let fig = LineGrid {
            name: format!("correlation_{name}"),
            title: format!(
                "{name}: Pearson correlation across subjects, the paper's equations (least-squares lines; one dot per subject)"
            ),
            cols: 3,
            panels: vec![
                scatter_panel("EEG accuracy vs Co-FB gain", "dAcc = Acc_c - Acc_pp", "delta_acc"),
                scatter_panel("EEG accuracy vs TD3 authority", "Ath_r", "ath_r"),
                scatter_panel("EEG accuracy vs human authority", "Ath_e", "ath_e"),
            ],
        };
        out.extend(plots::save(&fig, &dir.join(format!("correlation_{name}"))).map_err(pe)?);
    }
    Ok(out)
}

/// The least-squares line through the points, over their x range.
pub(super) fn fit_line(x: &[f64], y: &[f64]) -> Vec<(f64, f64)> {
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
