//! The allowed arrows between the workspace's crates (docs/DESIGN.md, "Crate map"), read from
//! `cargo metadata`: a dependency that breaks the layering fails here, not in review.

use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::process::Command;

/// A normal (not dev, not build) dependency as a package declares it.
#[derive(Debug, Clone)]
struct Dep {
    name: String,
    optional: bool,
    default_features: bool,
    features: Vec<String>,
}

/// A workspace package: its declared dependencies and its `[features]` table.
#[derive(Debug, Clone, Default)]
struct Package {
    deps: Vec<Dep>,
    features: BTreeMap<String, Vec<String>>,
}

fn packages() -> BTreeMap<String, Package> {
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
    let strings = |v: &Value| -> Vec<String> {
        v.as_array()
            .into_iter()
            .flatten()
            .filter_map(|x| x.as_str().map(String::from))
            .collect()
    };
    let mut m = BTreeMap::new();
    for p in v["packages"].as_array().expect("packages") {
        let name = p["name"].as_str().expect("name").to_string();
        let deps = p["dependencies"]
            .as_array()
            .expect("dependencies")
            .iter()
            .filter(|d| d["kind"].is_null())
            .map(|d| Dep {
                name: d["name"].as_str().expect("dependency name").to_string(),
                optional: d["optional"].as_bool().unwrap_or(false),
                default_features: d["uses_default_features"].as_bool().unwrap_or(true),
                features: strings(&d["features"]),
            })
            .collect();
        let features = p["features"]
            .as_object()
            .into_iter()
            .flatten()
            .map(|(k, v)| (k.clone(), strings(v)))
            .collect();
        m.insert(name, Package { deps, features });
    }
    m
}

/// What `krate` reaches when built with `features` (plus its defaults when `default`): the
/// workspace crates it pulls in, followed with the features each is asked for, and the external
/// crates named on the way. An optional dependency counts only when an enabled feature turns it
/// on (`dep:x`, `x/f` or `x`).
fn reach_with(
    m: &BTreeMap<String, Package>,
    krate: &str,
    features: &[String],
    default: bool,
) -> BTreeSet<String> {
    let mut seen = BTreeSet::new();
    let mut visited = BTreeSet::new();
    let mut todo = vec![(krate.to_string(), features.to_vec(), default)];
    while let Some((k, asked, default)) = todo.pop() {
        let Some(p) = m.get(&k) else { continue };
        // The enabled features, closed under the `[features]` table.
        let mut on: BTreeSet<String> = asked.into_iter().collect();
        if default && p.features.contains_key("default") {
            on.insert("default".into());
        }
        let mut stack: Vec<String> = on.iter().cloned().collect();
        while let Some(f) = stack.pop() {
            for g in p.features.get(&f).into_iter().flatten() {
                if on.insert(g.clone()) {
                    stack.push(g.clone());
                }
            }
        }
        for d in &p.deps {
            let turned_on = on.iter().any(|f| {
                f == &format!("dep:{}", d.name)
                    || f == &d.name
                    || f.split_once('/')
                        .is_some_and(|(x, _)| x.trim_end_matches('?') == d.name)
            });
            if d.optional && !turned_on {
                continue;
            }
            seen.insert(d.name.clone());
            let mut sub = d.features.clone();
            for f in &on {
                if let Some((x, g)) = f.split_once('/') {
                    if x.trim_end_matches('?') == d.name {
                        sub.push(g.to_string());
                    }
                }
            }
            sub.sort();
            let key = format!("{}|{}|{}", d.name, sub.join(","), d.default_features);
            if m.contains_key(&d.name) && visited.insert(key) {
                todo.push((d.name.clone(), sub, d.default_features));
            }
        }
    }
    seen
}

/// What `krate` reaches built as a dependency is (its default features).
fn reach(m: &BTreeMap<String, Package>, krate: &str) -> BTreeSet<String> {
    reach_with(m, krate, &[], true)
}

fn forbid(m: &BTreeMap<String, Package>, krate: &str, banned: &[&str]) {
    assert!(m.contains_key(krate), "{krate} is not a workspace package");
    let r = reach(m, krate);
    let bad: Vec<_> = banned.iter().filter(|b| r.contains(**b)).collect();
    assert!(
        bad.is_empty(),
        "{krate} must not depend on {bad:?} (reaches {r:?})"
    );
}

const MODELS: [&str; 3] = ["copilot-human", "copilot-td3", "copilot-blocker"];
/// The human role's libraries beside `copilot-human` (agents/human/): its files and its decoder.
const HUMAN_LIBS: [&str; 2] = ["copilot-eeg-files", "copilot-decoder"];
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
    let m = packages();
    let mut banned = vec!["copilot-study", "plotters", "indicatif", "copilot-cli"];
    banned.extend(MODELS);
    banned.extend(["copilot-uds", "copilot-conformance"]);
    // Nor the tools beside it: the export, the live view, the bridge.
    banned.extend(["copilot-export", "copilot-top", "copilot-bridge"]);
    forbid(&m, "copilot-runtime", &banned);
}

#[test]
fn the_study_reaches_the_runtime_only_through_copilot_run_and_the_run_file() {
    let m = packages();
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
    let m = packages();
    let mut banned: Vec<&str> = ORCHESTRATOR[1..].to_vec();
    banned.extend(MODELS);
    // The environment's library without its role process: no IPC helpers, no clap.
    banned.extend(["copilot-ipc", "libc", "clap"]);
    forbid(&m, "copilot-core", &banned);
}

#[test]
fn roles_use_no_orchestrator_and_no_other_role() {
    let m = packages();
    for role in [
        "copilot-env",
        "copilot-human",
        "copilot-td3",
        "copilot-blocker",
    ] {
        let mut banned: Vec<&str> = ORCHESTRATOR.to_vec();
        // TD3 and the blocker may use the environment's library, to train.
        banned.extend(MODELS.iter().filter(|r| **r != role));
        if role != "copilot-human" {
            banned.extend(HUMAN_LIBS);
        }
        if role == "copilot-env" || role == "copilot-human" {
            banned.push("copilot-env");
        }
        banned.retain(|b| *b != role);
        forbid(&m, role, &banned);
    }
}

#[test]
fn shared_uses_no_role_and_no_orchestrator() {
    let m = packages();
    let mut banned: Vec<&str> = ORCHESTRATOR.to_vec();
    banned.extend(MODELS);
    banned.push("copilot-env");
    banned.extend(HUMAN_LIBS);
    for shared in [
        "copilot-protocol",
        "copilot-ipc",
        "copilot-nn",
        "copilot-testkit",
    ] {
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
fn the_human_libraries_have_one_job_each() {
    let m = packages();
    let mut banned: Vec<&str> = ORCHESTRATOR.to_vec();
    banned.extend(MODELS);
    // (iceoryx2 they reach through the protocol's frame derive only: DESIGN.md, "Crate map".)
    banned.extend(["copilot-env", "copilot-ipc", "copilot-testkit"]);
    // The decoder takes arrays and a recipe: it reads no dataset file.
    let mut decoder = banned.clone();
    decoder.extend(["copilot-eeg-files", "flate2"]);
    forbid(&m, "copilot-decoder", &decoder);
    // The files know nothing of decoding.
    let mut files = banned;
    files.extend(["copilot-decoder", "nalgebra", "rustfft"]);
    forbid(&m, "copilot-eeg-files", &files);
}

#[test]
fn test_support_is_never_a_normal_dependency() {
    let m = packages();
    for (name, p) in &m {
        assert!(
            p.deps.iter().all(|d| d.name != "copilot-testkit"),
            "{name} depends on copilot-testkit outside [dev-dependencies]"
        );
    }
}

#[test]
fn the_copilot_binary_links_no_arrow_parquet_or_terminal_ui() {
    let m = packages();
    // `copilot export` and `copilot top` run their own binaries (orchestrator/cli/src/cmd/
    // sibling.rs): the README's first command compiles none of these.
    forbid(
        &m,
        "copilot-cli",
        &[
            "copilot-export",
            "copilot-top",
            "parquet",
            "arrow-array",
            "arrow-schema",
            "ratatui",
            "crossterm",
        ],
    );
    // Nor does the study it runs.
    forbid(
        &m,
        "copilot-study",
        &["copilot-export", "parquet", "arrow-array"],
    );
}

#[test]
fn the_bridge_moves_frames_only_and_zenoh_stays_out_of_the_copilot_binary() {
    let m = packages();
    let mut banned: Vec<&str> = ORCHESTRATOR.to_vec();
    banned.extend(MODELS);
    banned.push("copilot-env");
    forbid(&m, "copilot-bridge", &banned);
    // `copilot bridge` runs the bridge's own binary: the README's build never compiles Zenoh.
    forbid(&m, "copilot-cli", &["zenoh", "copilot-bridge"]);
}

fn pkg(deps: &[(&str, bool)], features: &[(&str, &[&str])]) -> Package {
    Package {
        deps: deps
            .iter()
            .map(|(n, optional)| Dep {
                name: n.to_string(),
                optional: *optional,
                default_features: true,
                features: vec![],
            })
            .collect(),
        features: features
            .iter()
            .map(|(k, v)| (k.to_string(), v.iter().map(|s| s.to_string()).collect()))
            .collect(),
    }
}

#[test]
fn reach_follows_workspace_crates_and_the_features_asked_for() {
    let mut m = BTreeMap::new();
    m.insert("a".to_string(), pkg(&[("b", false), ("x", false)], &[]));
    m.insert(
        "b".to_string(),
        pkg(
            &[("c", false), ("ipc", true)],
            &[("default", &["p"]), ("p", &["dep:ipc"])],
        ),
    );
    m.insert("c".to_string(), pkg(&[], &[]));
    let set = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<BTreeSet<_>>();
    assert_eq!(reach(&m, "a"), set(&["b", "c", "ipc", "x"]));
    assert!(reach(&m, "c").is_empty());
    // Without b's defaults its optional dependency stays off.
    if let Some(a) = m.get_mut("a") {
        a.deps[0].default_features = false;
    }
    assert_eq!(reach(&m, "a"), set(&["b", "c", "x"]));
    assert_eq!(
        reach_with(&m, "b", &["p".into()], false),
        set(&["c", "ipc"])
    );
}
