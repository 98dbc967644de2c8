//! The allowed arrows between the workspace's crates (docs/DESIGN.md, "Crate map"), read from
//! `cargo metadata`: a dependency that breaks the layering fails here, not in review.

use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::process::Command;

/// Each package's normal (not dev, not build) dependencies, by name.
fn normal_deps() -> BTreeMap<String, BTreeSet<String>> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args([
            "metadata",
            "--format-version",
            "1",
            "--no-deps",
            "--offline",
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("running cargo metadata");
    assert!(
        out.status.success(),
        "cargo metadata failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).expect("cargo metadata prints JSON");
    let mut m = BTreeMap::new();
    for p in v["packages"].as_array().expect("packages") {
        let name = p["name"].as_str().expect("name").to_string();
        let deps = p["dependencies"]
            .as_array()
            .expect("dependencies")
            .iter()
            .filter(|d| d["kind"].is_null())
            .map(|d| d["name"].as_str().expect("dependency name").to_string())
            .collect();
        m.insert(name, deps);
    }
    m
}

/// Everything `krate` reaches through normal dependencies: workspace crates followed
/// transitively, external crates as named by a workspace crate on the way.
fn reach(m: &BTreeMap<String, BTreeSet<String>>, krate: &str) -> BTreeSet<String> {
    let mut seen = BTreeSet::new();
    let mut todo = vec![krate.to_string()];
    while let Some(k) = todo.pop() {
        for d in m.get(&k).into_iter().flatten() {
            if seen.insert(d.clone()) && m.contains_key(d) {
                todo.push(d.clone());
            }
        }
    }
    seen
}

fn forbid(m: &BTreeMap<String, BTreeSet<String>>, krate: &str, banned: &[&str]) {
    assert!(m.contains_key(krate), "{krate} is not a workspace package");
    let r = reach(m, krate);
    let bad: Vec<_> = banned.iter().filter(|b| r.contains(**b)).collect();
    assert!(
        bad.is_empty(),
        "{krate} must not depend on {bad:?} (reaches {r:?})"
    );
}

const MODELS: [&str; 3] = ["copilot-human", "copilot-td3", "copilot-blocker"];
const ORCHESTRATOR: [&str; 7] = [
    "copilot-core",
    "copilot-runfile",
    "copilot-runtime",
    "copilot-conformance",
    "copilot-study",
    "copilot-uds",
    "copilot-cli",
];

#[test]
fn the_runtime_uses_no_study_plots_progress_bars_or_model() {
    let m = normal_deps();
    let mut banned = vec!["copilot-study", "plotters", "indicatif", "copilot-cli"];
    banned.extend(MODELS);
    banned.extend(["copilot-uds", "copilot-conformance"]);
    forbid(&m, "copilot-runtime", &banned);
}

#[test]
fn the_study_reaches_the_runtime_only_through_copilot_run_and_the_run_file() {
    let m = normal_deps();
    forbid(
        &m,
        "copilot-study",
        &[
            "copilot-runtime",
            "copilot-uds",
            "copilot-conformance",
            "copilot-cli",
        ],
    );
}

#[test]
fn the_core_uses_no_ipc() {
    let m = normal_deps();
    let mut banned: Vec<&str> = ORCHESTRATOR[1..].to_vec();
    banned.extend(MODELS);
    forbid(&m, "copilot-core", &banned);
    // Directly: the core names no transport. (It still reaches copilot-ipc through the
    // environment's library, whose role process lives beside the grid; docs/DESIGN.md says so.)
    let direct = &m["copilot-core"];
    for t in ["copilot-ipc", "iceoryx2", "libc"] {
        assert!(!direct.contains(t), "copilot-core must not depend on {t}");
    }
}

#[test]
fn roles_use_no_orchestrator_and_no_other_role() {
    let m = normal_deps();
    for role in [
        "copilot-env",
        "copilot-human",
        "copilot-td3",
        "copilot-blocker",
    ] {
        let mut banned: Vec<&str> = ORCHESTRATOR.to_vec();
        // TD3 and the blocker may use the environment's library, to train.
        banned.extend(MODELS.iter().filter(|r| **r != role));
        if role == "copilot-env" || role == "copilot-human" {
            banned.push("copilot-env");
        }
        banned.retain(|b| *b != role);
        forbid(&m, role, &banned);
    }
}

#[test]
fn shared_uses_no_role_and_no_orchestrator() {
    let m = normal_deps();
    let mut banned: Vec<&str> = ORCHESTRATOR.to_vec();
    banned.extend(MODELS);
    banned.push("copilot-env");
    for shared in ["copilot-protocol", "copilot-ipc", "copilot-nn"] {
        forbid(&m, shared, &banned);
    }
    // The protocol is plain data and checks: no IPC helpers, no networks.
    forbid(
        &m,
        "copilot-protocol",
        &["copilot-ipc", "copilot-nn", "libc", "tracing"],
    );
    // The MLP toolkit stands alone.
    forbid(
        &m,
        "copilot-nn",
        &["copilot-protocol", "copilot-ipc", "iceoryx2"],
    );
}

#[test]
fn reach_follows_workspace_crates_only() {
    let mut m = BTreeMap::new();
    m.insert(
        "a".to_string(),
        BTreeSet::from(["b".to_string(), "x".to_string()]),
    );
    m.insert("b".to_string(), BTreeSet::from(["c".to_string()]));
    m.insert("c".to_string(), BTreeSet::new());
    let r = reach(&m, "a");
    assert_eq!(r, BTreeSet::from(["b".into(), "c".into(), "x".into()]));
    assert!(reach(&m, "c").is_empty());
}
