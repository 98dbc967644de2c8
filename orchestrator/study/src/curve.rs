//! A training curve as files: one CSV row per validation, and a PNG/SVG of the greedy
//! validations against the oracle (`copilot train`'s `<agent>-curve.*`).

use crate::plots::{self, Line, LineGrid, LinePanel, PlotError};
use copilot_td3::TrainSummary;
use std::path::{Path, PathBuf};

/// The curve as CSV: one row per validation.
pub fn curve_csv(s: &TrainSummary) -> String {
    let mut out = String::from(
        "agent,variant,seed,updates,env_steps,train_seconds,targets_per_1000,oracle_per_1000,fails,closer_per_1000\n",
    );
    for p in &s.curve {
        out.push_str(&format!(
            "{},{},{},{},{},{:.3},{:.2},{:.2},{},{:.1}\n",
            s.agent,
            s.variant.name(),
            s.seed,
            p.updates,
            p.env_steps,
            p.train_seconds,
            p.visible_per_1000,
            p.oracle_per_1000,
            p.fails,
            p.closer_per_1000
        ));
    }
    out
}

/// A PNG/SVG of the curve: targets per 1000 greedy steps against gradient updates.
pub fn curve_figure(s: &TrainSummary, base: &Path) -> Result<Vec<PathBuf>, PlotError> {
    let agent = s.agent.to_uppercase();
    let pts: Vec<(f64, f64)> = s
        .curve
        .iter()
        .map(|p| (p.updates as f64, p.visible_per_1000))
        .collect();
    let oracle: Vec<(f64, f64)> = s
        .curve
        .iter()
        .map(|p| (p.updates as f64, p.oracle_per_1000))
        .collect();
    let bar: Vec<(f64, f64)> = oracle.iter().map(|&(x, y)| (x, 0.9 * y)).collect();
    let fails: Vec<(f64, f64, usize)> = s
        .curve
        .iter()
        .filter(|p| p.fails > 0)
        .map(|p| (p.updates as f64, p.visible_per_1000, 3))
        .collect();
    let line = |name: String, points: Vec<(f64, f64)>, dashed: bool| Line {
        name,
        points,
        dashed,
        legend: true,
    };
    let fig = LineGrid {
        name: format!("{}-curve", s.agent),
        title: format!(
            "{agent} training curve, {} grid, seed {}",
            s.variant.name(),
            s.seed
        ),
        cols: 1,
        panels: vec![LinePanel {
            title: "greedy validation (markers: runs with a fail)".into(),
            x_label: "gradient updates".into(),
            y_label: "visible targets per 1000 steps".into(),
            lines: vec![
                line(agent.clone(), pts, false),
                line("oracle".into(), oracle, true),
                line("90% of oracle".into(), bar, true),
            ],
            markers: fails,
            x_range: None,
            y_range: Some((0.0, 110.0)),
        }],
    };
    plots::save(&fig, base)
}
