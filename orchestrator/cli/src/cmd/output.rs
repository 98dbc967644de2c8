//! Shared output helpers: aligned tables on stdout and the `--json PATH` files.

use anyhow::Result;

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

/// The metrics as a JSON object: counts as integers, percentages and sums as numbers.
pub fn metrics_json(figures: &[(&'static str, f64)]) -> serde_json::Value {
    figures
        .iter()
        .map(|(k, v)| {
            // Every figure but the percentages and the reward is a count of steps or events.
            let count = !k.ends_with("_pct") && *k != "reward";
            let value = if count && v.fract() == 0.0 && v.abs() < 9.0e15 {
                serde_json::json!(*v as i64)
            } else {
                serde_json::json!(v)
            };
            (k.to_string(), value)
        })
        .collect::<serde_json::Map<_, _>>()
        .into()
}

pub use copilot_runfile::view::{mode_json, per_agent, per_role};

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

/// `--rate`: a step rate in Hz, checked the same way by every command that paces.
pub fn step_rate(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .parse()
        .map_err(|_| format!("'{s}' is not a number: give a step rate in Hz, e.g. 1000"))?;
    copilot_runtime::pacing::check_rate(v).map_err(|e| e.to_string())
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
        let ok = Chaos::try_parse_from(["x", "--rate", "500"]).map(|c| c.a.opts.rate);
        assert_eq!(ok.ok(), Some(Some(500.0)));
    }
}

#[cfg(test)]
mod json_tests {
    use super::*;

    #[test]
    fn counts_are_integers_and_modes_and_roles_are_structured() {
        let j = metrics_json(&[
            ("steps", 1000.0),
            ("human_action_pct", 99.5),
            ("reward", 12.0),
        ]);
        assert_eq!(
            j.to_string(),
            r#"{"human_action_pct":99.5,"reward":12.0,"steps":1000}"#
        );
        let m = copilot_runfile::recorder::RunMode::Paced {
            rate_hz: 100.0,
            deadlines_ns: [5_000_000, 4_000_000, 3_000_000],
        };
        assert_eq!(
            mode_json(&m),
            serde_json::json!({"kind": "paced", "rate_hz": 100.0, "deadline_us": {"human": 5000, "td3": 4000, "blocker": 3000}, "words": "paced 100 Hz, deadlines human/td3/blocker 5/4/3 ms"})
        );
        assert_eq!(
            mode_json(&copilot_runfile::recorder::RunMode::Lockstep),
            serde_json::json!({"kind": "lockstep", "words": "lockstep"})
        );
        assert_eq!(per_role(&[1, 2, 3, 4])["td3"], 3);
    }
}
