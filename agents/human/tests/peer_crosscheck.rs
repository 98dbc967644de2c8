//! Numerical cross-check against the project's reference decoder `scripts/peers/eeg_decoder.py`
//! (scikit-learn 1.9.1): same trials, same folds; features to 1e-9 relative, posteriors to
//! 1e-6 max abs, decoded labels equal on every trial.
//!
//! Needs the pinned Python venv (`scripts/test.sh` installs it): `$COPILOT_VENV`, default
//! `$HOME/.cache/copilot/venv`. `COPILOT_SKIP_PY=1` skips with a note.

use copilot_decoder::cv::{decode, DecoderConfig};
use copilot_decoder::features::{bp_features, fc_features, Features};
use copilot_decoder::lda::Solver;
use copilot_decoder::Threads;
use copilot_eeg_files::peer;
use copilot_human::synthetic::{generate, subject_params, Preset};
use std::path::{Path, PathBuf};
use std::process::Command;

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The venv's python, or None when the test should be skipped.
fn python() -> Option<PathBuf> {
    if copilot_testkit::skipped("the scikit-learn cross-check") {
        return None;
    }
    let py = copilot_testkit::python_path();
    let out = Command::new(&py)
        .args([
            "-c",
            "import numpy, scipy, sklearn; print(sklearn.__version__)",
        ])
        .output();
    match out {
        Ok(o) if o.status.success() => {
            let v = String::from_utf8_lossy(&o.stdout).trim().to_string();
            assert_eq!(
                v, "1.9.1",
                "{} has scikit-learn {v}, the cross-check needs 1.9.1: run scripts/test.sh (it installs scripts/requirements.txt)",
                py.display()
            );
            Some(py)
        }
        _ => panic!(
            "no Python venv with numpy/scipy/scikit-learn at {} (set COPILOT_VENV): run scripts/test.sh, which installs scripts/requirements.txt, or set COPILOT_SKIP_PY=1 to skip",
            py.display()
        ),
    }
}

fn peer_script() -> PathBuf {
    let p = repo_root().join("scripts/peers/eeg_decoder.py");
    assert!(
        p.exists(),
        "{} not found: the reference decoder is tracked in the repository (git checkout scripts/peers)",
        p.display()
    );
    p
}

fn run(cmd: &mut Command) {
    let out = cmd.output().expect("cannot start python");
    assert!(
        out.status.success(),
        "{:?} failed:\n{}",
        cmd,
        String::from_utf8_lossy(&out.stderr)
    );
}

fn max_abs(a: &[[f64; 4]], b: &[Vec<f64>]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .flat_map(|(x, y)| x.iter().zip(y).map(|(p, q)| (p - q).abs()))
        .fold(0.0, f64::max)
}

fn argmax(p: &[f64]) -> usize {
    (0..p.len()).fold(0, |b, k| if p[k] > p[b] { k } else { b })
}

fn check_features(ours: &Features, path: &Path) {
    let theirs = peer::read_f64_matrix(path, ours.n_cols).unwrap();
    assert_eq!(theirs.len(), ours.n_rows);
    let mut worst = 0.0f64;
    for (r, row) in theirs.iter().enumerate() {
        for (c, v) in row.iter().enumerate() {
            let e = (ours.row(r)[c] - v).abs() / (1e-300 + v.abs().max(1e-3));
            worst = worst.max(e);
        }
    }
    assert!(
        worst < 1e-9,
        "{}: relative feature error {worst:e}",
        path.display()
    );
}

#[test]
fn posteriors_match_scikit_learn() {
    let Some(py) = python() else { return };
    let peer_py = peer_script();
    // A mid-quality Kaya-like subject: posteriors far from saturation, FC 171 features
    // against 540 training trials (well conditioned).
    let seed = 5;
    let subject = (1..=12)
        .min_by(|&a, &b| {
            let d = |s| (subject_params(Preset::Kaya, s, seed).quality - 0.6).abs();
            d(a).total_cmp(&d(b))
        })
        .unwrap();
    let trials = generate(Preset::Kaya, subject, seed);
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in");
    for (solver, flag) in [(Solver::Svd, "svd"), (Solver::LsqrLedoitWolf, "lsqr-auto")] {
        let cfg = DecoderConfig {
            solver,
            ..DecoderConfig::default()
        };
        let ours = decode(&trials, &cfg, seed, Threads::available()).unwrap();
        peer::export(&trials, Some(&ours.fold), &input).unwrap();
        let out = dir.path().join(format!("out-{flag}"));
        run(Command::new(&py)
            .env("OPENBLAS_NUM_THREADS", "1")
            .env("OMP_NUM_THREADS", "1")
            .arg(&peer_py)
            .arg("--input")
            .arg(&input)
            .arg("--out")
            .arg(&out)
            .args(["--lda", flag]));
        let pfc = peer::read_f64_matrix(&out.join("Pfc.f64"), 4).unwrap();
        let pbp = peer::read_f64_matrix(&out.join("Pbp.f64"), 4).unwrap();
        let (efc, ebp) = (max_abs(&ours.p_fc, &pfc), max_abs(&ours.p_bp, &pbp));
        eprintln!("{flag}: max |dP| FC {efc:e}, BP {ebp:e}");
        assert!(efc < 1e-6 && ebp < 1e-6, "{flag}: FC {efc:e} BP {ebp:e}");
        for i in 0..trials.n_trials() {
            assert_eq!(
                argmax(&ours.p_fc[i]),
                argmax(&pfc[i]),
                "{flag} FC label, trial {i}"
            );
            assert_eq!(
                argmax(&ours.p_bp[i]),
                argmax(&pbp[i]),
                "{flag} BP label, trial {i}"
            );
            let fused: Vec<f64> = (0..4).map(|k| 0.5 * (pfc[i][k] + pbp[i][k])).collect();
            let ofu: Vec<f64> = (0..4)
                .map(|k| 0.5 * (ours.p_fc[i][k] + ours.p_bp[i][k]))
                .collect();
            assert_eq!(
                argmax(&ofu),
                argmax(&fused),
                "{flag} fused label, trial {i}"
            );
        }
    }
    let fdir = dir.path().join("features");
    run(Command::new(&py)
        .arg(repo_root().join("scripts/eeg_crosscheck.py"))
        .arg("--peer")
        .arg(&peer_py)
        .arg("--input")
        .arg(&input)
        .arg("--out")
        .arg(&fdir));
    check_features(&fc_features(&trials, Threads::ONE), &fdir.join("Ffc.f64"));
    check_features(&bp_features(&trials, Threads::ONE), &fdir.join("Fbp.f64"));
}

#[test]
fn band_edges_match_scipy_for_other_lengths() {
    // Odd lengths and EEGMMIDB's 160 Hz exercise the one-sided doubling and the edge bins.
    let Some(py) = python() else { return };
    let peer_py = peer_script();
    let mut t = generate(Preset::Bci2a, 2, 1);
    t.labels.truncate(24);
    for (fs, s) in [(160.0, 641), (250.0, 750)] {
        let n_ch = t.n_channels();
        let data: Vec<f32> = (0..24)
            .flat_map(|tr| {
                let base = tr * n_ch * 750;
                (0..n_ch).flat_map(move |c| (0..s).map(move |i| base + c * 750 + i % 750))
            })
            .map(|i| t.data[i])
            .collect();
        let tt = copilot_decoder::Trials {
            fs,
            channels: t.channels.clone(),
            n_samples: s,
            data,
            labels: t.labels.clone(),
        };
        let dir = tempfile::tempdir().unwrap();
        peer::export(&tt, None, dir.path()).unwrap();
        let fdir = dir.path().join("f");
        run(Command::new(&py)
            .arg(repo_root().join("scripts/eeg_crosscheck.py"))
            .arg("--peer")
            .arg(&peer_py)
            .arg("--input")
            .arg(dir.path())
            .arg("--out")
            .arg(&fdir));
        check_features(
            &bp_features(&tt, Threads::available()),
            &fdir.join("Fbp.f64"),
        );
        check_features(
            &fc_features(&tt, Threads::available()),
            &fdir.join("Ffc.f64"),
        );
    }
}
