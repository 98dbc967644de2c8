//! `copilot train --sweep N`: the seeds x grids table of a training configuration (master seeds
//! 1..=N, first attempt only) with its learning curves, as CSV, JSON, PNG and SVG.

use anyhow::{Context, Result};
use copilot_env::EnvVariant;
use copilot_protocol::artifact::write_atomic;
use copilot_runfile::json::write_json;
use copilot_study::plots::{self, Line, LineGrid, LinePanel};
use copilot_td3::sweep::{
    curve_quantiles, summarise, sweep, CurveQuantiles, SweepAgent, SweepRow, SweepSummary,
};
use std::path::{Path, PathBuf};

/// What the sweep wrote.
pub struct SweepFiles {
    pub summaries: Vec<SweepSummary>,
    pub files: Vec<PathBuf>,
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(String::new, |x| format!("{x:.digits$}"))
}

/// One row per (grid, seed).
pub fn rows_csv(agent: &str, rows: &[SweepRow]) -> String {
    let mut s = String::from(
        "agent,grid,master_seed,training_seed,attempts,updates,env_steps,train_seconds,seconds_to_bar,updates_to_bar,targets,oracle_targets,ratio,fails,success\n",
    );
    for r in rows {
        s.push_str(&format!(
            "{agent},{},{},{},{},{},{},{:.3},{},{},{},{},{:.4},{},{}\n",
            r.variant.name(),
            r.master_seed,
            r.training_seed,
            r.attempts,
            r.updates,
            r.env_steps,
            r.train_seconds,
            opt(r.seconds_to_bar, 3),
            r.updates_to_bar.map_or_else(String::new, |u| u.to_string()),
            r.targets,
            r.oracle_targets,
            r.ratio,
            r.fails,
            r.success
        ));
    }
    s
}

/// The median and the 10-90% band of the validation curves, per grid.
pub fn curves_csv(agent: &str, rows: &[SweepRow], grids: &[EnvVariant]) -> String {
    let mut s = String::from("agent,grid,updates,median,p10,p90\n");
    for &g in grids {
        for p in curve_quantiles(rows, g) {
            s.push_str(&format!(
                "{agent},{},{},{:.2},{:.2},{:.2}\n",
                g.name(),
                p.updates,
                p.median,
                p.p10,
                p.p90
            ));
        }
    }
    s
}

fn figure(agent: &str, rows: &[SweepRow], grids: &[EnvVariant], seeds: usize) -> LineGrid {
    let panels = grids
        .iter()
        .map(|&g| {
            let q = curve_quantiles(rows, g);
            let line = |name: &str, f: fn(&CurveQuantiles) -> f64, dashed| Line {
                name: name.into(),
                points: q.iter().map(|p| (p.updates as f64, f(p))).collect(),
                dashed,
                legend: true,
            };
            LinePanel {
                title: format!("{} grid", g.name()),
                x_label: "gradient updates".into(),
                y_label: "validation targets per 1000 steps".into(),
                lines: vec![
                    line("median", |p| p.median, false),
                    line("10th percentile", |p| p.p10, true),
                    line("90th percentile", |p| p.p90, true),
                ],
                markers: Vec::new(),
                x_range: None,
                y_range: Some((0.0, 110.0)),
            }
        })
        .collect();
    LineGrid {
        name: format!("sweep-{agent}"),
        title: format!(
            "{} learning curves over {seeds} master seeds (first attempt only)",
            agent.to_uppercase()
        ),
        cols: grids.len().max(1),
        panels,
    }
}

/// The printed table: one line per grid.
pub fn summary_table(agent: &str, summaries: &[SweepSummary]) -> String {
    let mut s = format!(
        "{} sweep, first attempt only\n  {:<10} {:>6} {:>9} {:>10} {:>9} {:>14} {:>12}\n",
        agent.to_uppercase(),
        "grid",
        "seeds",
        "success",
        "median s",
        "max s",
        "median updates",
        "median ratio"
    );
    for m in summaries {
        s.push_str(&format!(
            "  {:<10} {:>6} {:>8.0}% {:>10} {:>9} {:>14} {:>12.3}\n",
            m.variant.name(),
            m.seeds,
            100.0 * m.success_rate,
            opt(m.median_seconds, 1),
            opt(m.max_seconds, 1),
            opt(m.median_updates, 0),
            m.median_ratio
        ));
    }
    s
}

/// Run the sweep and write `sweep-<agent>.csv`, `sweep-<agent>-curves.csv`, the figure and
/// (with `json`) everything as JSON.
#[allow(clippy::too_many_arguments)]
pub fn run_sweep(
    agent: &SweepAgent,
    grids: &[EnvVariant],
    seeds: u64,
    eval: (u32, u64),
    jobs: usize,
    out: &Path,
    json: Option<&Path>,
    quiet: bool,
) -> Result<SweepFiles> {
    let name = agent.name();
    let masters: Vec<u64> = (1..=seeds).collect();
    let total = masters.len() * grids.len();
    let bar = copilot_study::defaults::training_bar(!quiet, total as u64, &format!("{name} sweep"));
    let rows = sweep(agent, grids, &masters, eval.0, eval.1, jobs, &|r| {
        bar.inc(1);
        bar.set_message(format!(
            "seeds; {} seed {}: {}",
            r.variant.name(),
            r.master_seed,
            if r.success {
                "learned"
            } else {
                "missed the bar"
            }
        ));
        tracing::info!(
            "{name} {} master seed {}: ratio {:.3}, {} fails, {:.1} s",
            r.variant.name(),
            r.master_seed,
            r.ratio,
            r.fails,
            r.train_seconds
        );
    })?;
    bar.finish_and_clear();
    let summaries = summarise(&rows);
    std::fs::create_dir_all(out)
        .with_context(|| format!("creating the output directory {}", out.display()))?;
    let table = out.join(format!("sweep-{name}.csv"));
    write_atomic(&table, rows_csv(name, &rows).as_bytes())?;
    let curves = out.join(format!("sweep-{name}-curves.csv"));
    write_atomic(&curves, curves_csv(name, &rows, grids).as_bytes())?;
    let mut files = vec![table, curves];
    files.extend(plots::save(
        &figure(name, &rows, grids, masters.len()),
        &out.join(format!("sweep-{name}-curves")),
    )?);
    if let Some(p) = json {
        let doc = serde_json::json!({
            "agent": name,
            "config": match agent {
                SweepAgent::Td3(c) => serde_json::to_value(c)?,
                SweepAgent::Dqn(c) => serde_json::to_value(c)?,
            },
            "first_attempt_only": true,
            "evaluation": {"runs": eval.0, "steps": eval.1},
            "summaries": summaries,
            "rows": rows,
        });
        write_json(p, &doc)?;
        files.push(p.to_path_buf());
    }
    Ok(SweepFiles { summaries, files })
}
