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

/// Most steps any command runs (`--steps`).
pub const MAX_STEPS: u64 = 100_000_000;

/// `--steps`: a positive whole number of steps, checked the same way by every command.
pub fn step_count(s: &str) -> Result<u64, String> {
    let v: i128 = s
        .trim()
        .parse()
        .map_err(|_| format!("'{s}' is not a whole number: give a number of steps, e.g. 1000"))?;
    if v <= 0 {
        return Err(format!(
            "{v} steps: the number of steps must be positive, e.g. 1000"
        ));
    }
    match u64::try_from(v) {
        Ok(n) if n <= MAX_STEPS => Ok(n),
        _ => Err(format!("{v} steps: at most {MAX_STEPS} steps per run")),
    }
}

/// A clap value parser for a probability in [0, 1].
/// `--rate`: a step rate in Hz, checked the same way by every command that paces.
pub fn step_rate(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .parse()
        .map_err(|_| format!("'{s}' is not a number: give a step rate in Hz, e.g. 1000"))?;
    copilot_runtime::pacing::check_rate(v).map_err(|e| e.to_string())
}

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

#[cfg(test)]
mod rate_tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Run {
        #[command(flatten)]
        a: crate::cmd::run::RunArgs,
    }

    #[derive(Parser)]
    struct Chaos {
        #[command(flatten)]
        a: crate::cmd::chaos::ChaosArgs,
    }

    #[test]
    fn every_pacing_command_checks_the_rate_alike() {
        assert_eq!(step_rate("1000"), Ok(1000.0));
        for bad in ["0", "-100", "NaN", "inf", "100001"] {
            let e = step_rate(bad).unwrap_err();
            assert!(e.contains("must be positive"), "{bad}: {e}");
        }
        assert!(step_rate("fast").unwrap_err().contains("not a number"));
        for (argv, what) in [
            (["x", "--rate", "0"], "run"),
            (["x", "--rate", "-100"], "run"),
        ] {
            let e = Run::try_parse_from(argv).err().map(|e| e.to_string());
            assert!(
                e.as_deref().is_some_and(|e| e.contains("must be positive")),
                "{what} {argv:?}: {e:?}"
            );
            let e = Chaos::try_parse_from(argv).err().map(|e| e.to_string());
            assert!(
                e.as_deref().is_some_and(|e| e.contains("must be positive")),
                "chaos {argv:?}: {e:?}"
            );
        }
        let ok = Chaos::try_parse_from(["x", "--rate", "500"]).map(|c| c.a.rate);
        assert_eq!(ok.ok(), Some(Some(500.0)));
    }
}
