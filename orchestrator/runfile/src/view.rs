//! The run file's header and summary as JSON for people and their tools (`copilot report
//! --json`, the export's metadata): names instead of enum spellings (`co-fb`, `paced`), every
//! per-agent or per-layer array keyed by role or layer, the mode in words.

use crate::recorder::{RunHeader, RunMode, RunSummary};
use copilot_core::decision_tree::Layer;
use serde_json::{json, Value};

/// A per-agent array (`Role::AGENTS` order: human, td3, blocker) keyed by role.
pub fn per_agent<T: serde::Serialize>(v: &[T; 3]) -> Value {
    json!({"human": v[0], "td3": v[1], "blocker": v[2]})
}

/// A per-role array (`[env, human, td3, blocker]`) keyed by role.
pub fn per_role<T: serde::Serialize>(v: &[T; 4]) -> Value {
    json!({"env": v[0], "human": v[1], "td3": v[2], "blocker": v[3]})
}

/// A run's mode as a structured value: `{"kind": "lockstep"}` or `{"kind": "paced",
/// "rate_hz": 100, "deadline_us": {"human": .., "td3": .., "blocker": ..}}`, with its words.
pub fn mode_json(mode: &RunMode) -> Value {
    match mode {
        RunMode::Lockstep => json!({"kind": "lockstep", "words": mode_words(mode)}),
        RunMode::Paced {
            rate_hz,
            deadlines_ns,
        } => json!({
            "kind": "paced", "rate_hz": rate_hz,
            "deadline_us": per_agent(&deadlines_ns.map(|d| d / 1000)),
            "words": mode_words(mode),
        }),
    }
}

/// The mode in words: "lockstep", "paced 200 Hz, deadline 2.5 ms" (one deadline when the
/// agents share it, else "deadlines human/td3/blocker 2.5/2.5/4 ms").
pub fn mode_words(mode: &RunMode) -> String {
    match mode {
        RunMode::Lockstep => "lockstep".into(),
        RunMode::Paced {
            rate_hz,
            deadlines_ns,
        } => {
            let ms = |d: &u64| format!("{}", *d as f64 / 1e6);
            if deadlines_ns.iter().all(|d| *d == deadlines_ns[0]) {
                format!("paced {rate_hz} Hz, deadline {} ms", ms(&deadlines_ns[0]))
            } else {
                let v: Vec<String> = deadlines_ns.iter().map(ms).collect();
                format!(
                    "paced {rate_hz} Hz, deadlines human/td3/blocker {} ms",
                    v.join("/")
                )
            }
        }
    }
}

/// The header, every field named for a reader.
pub fn header_json(h: &RunHeader) -> Value {
    json!({
        "run": h.run,
        "scheme": h.scheme.name(),
        "env": h.env,
        "steps": h.steps,
        "seed": h.seed,
        "subject": h.subject,
        "tree": h.tree,
        "mode": mode_json(&h.mode),
        "wait": h.wait,
        "commands": h.commands.iter().map(|(r, argv)| (r.clone(), json!(argv))).collect::<serde_json::Map<_, _>>(),
        "started_unix_ms": h.started_unix_ms,
        "provenance": h.provenance,
        "clock": h.clock,
    })
}

/// The summary, per-agent and per-role arrays keyed, the metrics' steps by layer keyed by
/// layer name.
pub fn summary_json(s: &RunSummary) -> Value {
    let mut metrics = serde_json::to_value(s.metrics).unwrap_or(Value::Null);
    if let Some(m) = metrics.as_object_mut() {
        let by_layer: serde_json::Map<_, _> = (0..Layer::COUNT)
            .filter_map(|i| {
                let layer = Layer::from_code(u8::try_from(i).ok()?)?;
                Some((layer.name().to_string(), json!(s.metrics.by_layer[i])))
            })
            .collect();
        m.insert("by_layer".into(), by_layer.into());
    }
    json!({
        "steps_run": s.steps_run,
        "metrics": metrics,
        "misses": per_agent(&s.misses),
        "malformed": per_agent(&s.malformed),
        "late": per_agent(&s.late),
        "interrupted": s.interrupted,
        "degraded_steps": s.degraded_steps,
        "lost_steps": s.lost_steps,
        "duplicated_steps": s.duplicated_steps,
        "restarts": per_role(&s.restarts),
        "clock_end": s.clock_end,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use copilot_core::Scheme;

    #[test]
    fn schemes_are_named_as_on_the_command_line() {
        for s in Scheme::ALL {
            assert_eq!(serde_json::to_value(s).unwrap(), json!(s.name()));
        }
    }

    #[test]
    fn modes_read_as_words() {
        assert_eq!(mode_words(&RunMode::Lockstep), "lockstep");
        let paced = RunMode::Paced {
            rate_hz: 200.0,
            deadlines_ns: [2_500_000; 3],
        };
        assert_eq!(mode_words(&paced), "paced 200 Hz, deadline 2.5 ms");
        let mixed = RunMode::Paced {
            rate_hz: 100.0,
            deadlines_ns: [5_000_000, 2_500_000, 2_500_000],
        };
        assert_eq!(
            mode_words(&mixed),
            "paced 100 Hz, deadlines human/td3/blocker 5/2.5/2.5 ms"
        );
        assert_eq!(mode_json(&paced)["deadline_us"]["td3"], 2500);
    }

    #[test]
    fn summary_arrays_are_keyed_by_role_and_layer() {
        let mut s = RunSummary {
            late: [1, 2, 3],
            restarts: [4, 0, 0, 1],
            ..RunSummary::default()
        };
        s.metrics.by_layer[Layer::Veto as usize] = 9;
        let j = summary_json(&s);
        assert_eq!(j["late"], json!({"human": 1, "td3": 2, "blocker": 3}));
        assert_eq!(j["restarts"]["env"], 4);
        assert_eq!(j["metrics"]["by_layer"]["veto"], 9);
        assert_eq!(j["metrics"]["by_layer"]["td3"], 0);
    }
}
