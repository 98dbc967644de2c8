//! Shared output helpers: aligned tables on stdout and the `--json PATH` files.

use anyhow::{Context, Result};
use serde::Serialize;
use std::path::Path;

/// Write `value` as pretty JSON to `path`, atomically.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value).context("encoding JSON")?;
    copilot_protocol::artifact::write_atomic(path, text.as_bytes())
        .with_context(|| format!("writing JSON to {}", path.display()))?;
    Ok(())
}

/// Render rows of `(name, value)` as a two-column table.
pub fn table(title: &str, rows: &[(&str, String)]) -> String {
    let w = rows.iter().map(|r| r.0.len()).max().unwrap_or(0).max(6);
    let mut s = format!("{title}\n");
    for (k, v) in rows {
        s.push_str(&format!("  {k:<w$}  {v:>10}\n"));
    }
    s
}

/// Format a figure: integers without decimals, others with two.
pub fn fmt_num(v: f64) -> String {
    if v.fract() == 0.0 && v.abs() < 1e15 {
        format!("{v:.0}")
    } else {
        format!("{v:.2}")
    }
}

/// A clap value parser for a probability in [0, 1].
pub fn probability(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|_| format!("'{s}' is not a number"))?;
    if (0.0..=1.0).contains(&v) {
        Ok(v)
    } else {
        Err(format!(
            "{v} is not a probability: give a value in [0, 1], e.g. 0.7"
        ))
    }
}
