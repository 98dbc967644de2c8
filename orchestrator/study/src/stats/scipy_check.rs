//! Cross-check against SciPy itself: test vectors (ties, zero differences, every method branch)
//! go through scripts/stats_check.py in the Python venv and our results must agree to 1e-9.
//!
//! The venv is `$COPILOT_VENV` (default `$HOME/.cache/copilot/venv`, created by
//! scripts/test.sh from scripts/requirements.txt). Without it the test fails, unless
//! `COPILOT_SKIP_PY=1`.

use super::{pearsonr, wilcoxon};
use rand::Rng;
use serde_json::{json, Value};
use std::path::PathBuf;
use std::process::Command;

fn python() -> Option<PathBuf> {
    if copilot_testkit::skipped("the SciPy cross-check of Wilcoxon and Pearson") {
        return None;
    }
    let py = copilot_testkit::python_path();
    assert!(
        py.exists(),
        "{} not found: run scripts/test.sh (it creates the venv from scripts/requirements.txt), \
         or point COPILOT_VENV at a venv with the pinned SciPy, or set COPILOT_SKIP_PY=1 to skip",
        py.display()
    );
    Some(py)
}

fn close(ours: f64, theirs: &Value, what: &str) {
    match theirs.as_f64() {
        None => assert!(ours.is_nan(), "{what}: SciPy gives NaN, we give {ours}"),
        Some(t) => assert!(
            (ours - t).abs() <= 1e-9 * t.abs() + 1e-15,
            "{what}: ours {ours:e}, SciPy {t:e}"
        ),
    }
}

fn wilcoxon_cases() -> Vec<(Vec<f64>, Vec<f64>)> {
    let mut cases: Vec<(Vec<f64>, Vec<f64>)> = vec![
        // Exact branch.
        (vec![1.0, 2.0, 3.5, 4.0, 6.0], vec![0.5, 0.0, 0.0, 5.0, 1.0]),
        // Ties, no zeros, n <= 13: permutation.
        (vec![1.0, 2.0, 2.0, 3.0, 5.0, 5.0], vec![0.0; 6]),
        // Zeros, n <= 13.
        (vec![0.0, 0.0, 1.0, -2.0, 3.0, 4.0, 4.0], vec![0.0; 7]),
        // All zeros.
        (vec![3.0, 3.0, 3.0], vec![3.0, 3.0, 3.0]),
        (vec![0.0; 20], vec![0.0; 20]),
        // A single non-zero pair.
        (vec![1.0], vec![0.0]),
        // Ties and zeros, 13 < n <= 50: asymptotic with tie correction.
        (
            (0..30).map(|i| f64::from(i % 7) - 2.0).collect(),
            vec![0.0; 30],
        ),
        // Large n, no ties: asymptotic.
        ((1..=60).map(f64::from).collect(), vec![0.5; 60]),
        // Very small p from the exact and the asymptotic branch.
        ((1..=50).map(f64::from).collect(), vec![0.0; 50]),
        ((1..=51).map(f64::from).collect(), vec![0.0; 51]),
    ];
    let mut rng = copilot_protocol::seed::rng(20_261_212);
    for k in 0..400 {
        let n = [1usize, 2, 3, 5, 9, 12, 13, 14, 20, 35, 50, 51, 80][k % 13];
        let discrete = k % 3 != 0;
        let shift: f64 = rng.random_range(-1.0..1.5);
        let draw = |rng: &mut copilot_protocol::seed::ChaCha8Rng| {
            if discrete {
                f64::from(rng.random_range(0..6i32))
            } else {
                rng.random_range(0.0..10.0f64)
            }
        };
        let x: Vec<f64> = (0..n).map(|_| draw(&mut rng) + shift.round()).collect();
        let y: Vec<f64> = (0..n).map(|_| draw(&mut rng)).collect();
        cases.push((x, y));
    }
    cases
}

fn pearson_cases() -> Vec<(Vec<f64>, Vec<f64>)> {
    let mut cases: Vec<(Vec<f64>, Vec<f64>)> = vec![
        (vec![1.0, 2.0, 3.0], vec![1.0, 2.0, 3.5]),
        (vec![1.0, 2.0], vec![2.0, 1.0]),
        (vec![1.0, 1.0, 1.0], vec![1.0, 2.0, 3.0]),
        (vec![0.1, 0.2, 0.3, 0.4], vec![0.4, 0.1, 0.3, 0.2]),
    ];
    let mut rng = copilot_protocol::seed::rng(7);
    for k in 0..200 {
        let n = 3 + k % 25;
        let slope = rng.random_range(-2.0..2.0f64);
        let x: Vec<f64> = (0..n).map(|_| rng.random_range(0.0..1.0f64)).collect();
        let y: Vec<f64> = x
            .iter()
            .map(|v| slope * v + rng.random_range(-1.0..1.0f64))
            .collect();
        cases.push((x, y));
    }
    cases
}

#[test]
fn wilcoxon_and_pearson_match_scipy() {
    let Some(py) = python() else {
        eprintln!("COPILOT_SKIP_PY=1: SciPy cross-check skipped");
        return;
    };
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../scripts/stats_check.py");
    let w = wilcoxon_cases();
    let p = pearson_cases();
    let doc = json!({
        "wilcoxon": w.iter().map(|(x, y)| json!({"x": x, "y": y})).collect::<Vec<_>>(),
        "pearson": p.iter().map(|(x, y)| json!({"x": x, "y": y})).collect::<Vec<_>>(),
    });
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("cases.json");
    let out = dir.path().join("scipy.json");
    std::fs::write(&input, doc.to_string()).unwrap();
    let status = Command::new(&py)
        .arg(&script)
        .arg("--input")
        .arg(&input)
        .arg("--out")
        .arg(&out)
        .status()
        .unwrap();
    assert!(
        status.success(),
        "{} failed: is SciPy installed in the venv?",
        script.display()
    );
    let res: Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!(
        res["scipy"], "1.17.1",
        "the pinned SciPy (scripts/requirements.txt)"
    );
    let mut branches = std::collections::BTreeMap::new();
    for (i, ((x, y), r)) in w
        .iter()
        .zip(res["wilcoxon"].as_array().unwrap())
        .enumerate()
    {
        let ours = wilcoxon(x, y);
        if r.get("error").is_some() {
            assert!(
                ours.is_err(),
                "case {i}: SciPy refuses ({}), we accept",
                r["error"]
            );
            continue;
        }
        let ours = ours.unwrap_or_else(|e| panic!("case {i}: {e}"));
        *branches.entry(format!("{:?}", ours.method)).or_insert(0) += 1;
        close(
            ours.statistic,
            &r["statistic"],
            &format!("wilcoxon case {i} statistic"),
        );
        close(
            ours.pvalue,
            &r["pvalue"],
            &format!("wilcoxon case {i} p ({:?}, x {x:?}, y {y:?})", ours.method),
        );
    }
    // Every branch was exercised.
    for b in ["Exact", "Permutation", "Asymptotic"] {
        assert!(branches.get(b).copied().unwrap_or(0) > 5, "{branches:?}");
    }
    for (i, ((x, y), r)) in p.iter().zip(res["pearson"].as_array().unwrap()).enumerate() {
        let ours = pearsonr(x, y).unwrap();
        close(ours.r, &r["r"], &format!("pearson case {i} r"));
        close(ours.pvalue, &r["pvalue"], &format!("pearson case {i} p"));
    }
}
