//! Everything a study writes: per-run CSV, the tidy summary CSV, the statistics JSON, the
//! figures and REPORT.md. Every file is written atomically.

use super::analysis::{dvalue, fmt_p, metric, DModel, DatasetAnalysis, METRICS};
use super::claims::Claim;
use super::runner::ENVS;
use super::{DatasetResults, StudyError, StudyResults};
use crate::plots::{
    self, BarGrid, BarPanel, BarSeries, Heatmap, HeatmapGrid, Line, LineGrid, LinePanel,
};
use crate::stats::dindex::d_grid;
use copilot_core::metrics::{HumanActionRule, WorkloadRule};
use copilot_core::scheme::Scheme;
use copilot_env::EnvVariant;
pub use copilot_runfile::json::without_f32_noise;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

mod disclosure;
mod figures;
mod markdown;
pub mod paper_values;

pub use figures::figures;
#[cfg(test)]
pub(crate) use markdown::calibration_table;
pub use markdown::report_md;

pub(super) fn write(path: &Path, text: &str) -> Result<(), StudyError> {
    copilot_protocol::artifact::write_atomic(path, text.as_bytes()).map_err(|e| StudyError::Write {
        path: path.to_path_buf(),
        detail: e.to_string(),
    })
}

/// Per-run CSV.
pub fn runs_csv(res: &StudyResults) -> String {
    let mut s = String::from("dataset,subject,env,scheme,rep,env_seed,td3_role,blocker,steps,visible_targets,approach_score,invisible_targets,fails,blocks,human_action_pct,workload_pct,human_action_authority_pct,workload_printed_pct,workload_steps_pct,closer,away,halts,human_only,td3_only,shared,aggregated,score_human_action,score_workload,adjusted,disparity,exec_accuracy,a_pp_accuracy,disparity_shortest,exec_accuracy_shortest\n");
    for d in &res.datasets {
        for r in &d.rows {
            let m = &r.metrics;
            let _ = writeln!(
                s,
                "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{:.4},{:.4},{:.4},{:.4},{:.4},{},{},{},{},{},{},{},{:.4},{:.4},{:.4},{:.6},{:.6},{:.6},{:.6},{:.6}",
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
                m.human_action_pct_by(HumanActionRule::Authority),
                m.workload_pct_by(WorkloadRule::Printed),
                m.workload_pct_by(WorkloadRule::Steps),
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
                r.a_pp_accuracy,
                r.disparity_shortest,
                r.exec_accuracy_shortest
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
    for (name, text) in [("runs", runs_csv(res)), ("summary", tidy_csv(res))] {
        let csv = dir.join(format!("{name}.csv"));
        write(&csv, &text)?;
        written.push(csv);
    }
    let pb = super::bar(progress, res.datasets.len() as u64, "figures");
    let mut figs = Vec::new();
    for d in &res.datasets {
        pb.set_message(d.analysis.dataset.clone());
        figs.extend(figures(res, d, dir)?);
        pb.inc(1);
    }
    pb.finish();
    let stats = dir.join("statistics.json");
    let mut doc = statistics_json(res);
    without_f32_noise(&mut doc);
    let text = serde_json::to_string_pretty(&doc)
        .map_err(|e| StudyError::Internal(format!("encoding the statistics JSON: {e}")))?;
    write(&stats, &text)?;
    written.push(stats);
    let report = dir.join("REPORT.md");
    write(&report, &report_md(res, command, &figs))?;
    written.push(report);
    written.extend(figs);
    Ok(written)
}
