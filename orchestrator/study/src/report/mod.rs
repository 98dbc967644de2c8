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

/// The table of a CSV the study writes as Parquet beside it (`runs.parquet`, `summary.parquet`):
/// the same columns and values, each column typed (int64, float64, bool or string).
pub(super) fn write_parquet(path: &Path, csv: &str) -> Result<(), StudyError> {
    let err = |e: copilot_export::ExportError| StudyError::Write {
        path: path.to_path_buf(),
        detail: e.to_string(),
    };
    let batch = copilot_export::csv_text_to_batch(csv).map_err(err)?;
    let software = format!("copilot {}", env!("CARGO_PKG_VERSION"));
    copilot_export::write_parquet(path, &batch, &[("copilot.software", software)]).map_err(err)
}

/// Rewrites every number of `v` that is an f32 widened to f64 (0.30000001192092896) as the
/// f32's own shortest decimal (0.3): configurations hold f32s, and JSON should show what was
/// configured, not the widening. A value computed in f64 is left alone unless it is exactly an
/// f32, in which case the two decimals denote the same f32.
pub fn without_f32_noise(v: &mut serde_json::Value) {
    match v {
        serde_json::Value::Number(n) => {
            if let Some(x) = n.as_f64().filter(|x| x.is_finite() && x.fract() != 0.0) {
                let f = x as f32;
                if f64::from(f) == x {
                    if let Some(short) = format!("{f}")
                        .parse::<f64>()
                        .ok()
                        .and_then(serde_json::Number::from_f64)
                    {
                        *n = short;
                    }
                }
            }
        }
        serde_json::Value::Array(a) => a.iter_mut().for_each(without_f32_noise),
        serde_json::Value::Object(o) => o.values_mut().for_each(without_f32_noise),
        _ => {}
    }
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
        let parquet = dir.join(format!("{name}.parquet"));
        write_parquet(&parquet, &text)?;
        written.push(parquet);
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

#[cfg(test)]
mod json_tests {
    use super::*;

    #[test]
    fn a_csv_table_is_written_as_parquet_beside_it() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("summary.parquet");
        write_parquet(
            &p,
            "dataset,subject,env,scheme,metric,value\nkaya,1,visible,co-fb,fails,0.5\n",
        )
        .unwrap();
        let bytes = std::fs::read(&p).unwrap();
        assert!(bytes.starts_with(b"PAR1") && bytes.ends_with(b"PAR1"));
        let err = write_parquet(&dir.path().join("x.parquet"), "a,b\n1\n").unwrap_err();
        assert!(err.to_string().contains("x.parquet"), "{err}");
    }

    #[test]
    fn f32_widening_noise_is_removed_and_f64_values_are_kept() {
        let mut v = serde_json::json!({
            "lr": 0.001f32, "threshold": [0.3f32], "mean": 0.32521500000000003, "n": 12, "half": 0.5
        });
        without_f32_noise(&mut v);
        assert_eq!(
            v.to_string(),
            r#"{"half":0.5,"lr":0.001,"mean":0.32521500000000003,"n":12,"threshold":[0.3]}"#
        );
    }
}
