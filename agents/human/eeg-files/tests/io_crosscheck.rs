//! The dataset readers against independent implementations: scipy-written Kaya files (and
//! numpy's epoching of them, and the `matrw` crate's parse), MNE-Python's GDF reader, and the
//! real EEGMMIDB S001 recordings (SHA-256 checked, and the `edfplus` crate's parse).
//!
//! The Python checks use the venv at $COPILOT_VENV (default ~/.cache/copilot/venv, made by
//! scripts/setup_venv.sh). Without it they fail, unless COPILOT_SKIP_PY=1.

use copilot_eeg_files::bci2a::{self, Session};
use copilot_eeg_files::gdf;
use copilot_eeg_files::gdf_writer::{self, GdfSpec, Samples, WChannel, WEvent};
use copilot_eeg_files::mat5::{self, MatArray};
use copilot_eeg_files::{edf, eegmmidb, kaya};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};
use std::process::Command;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../..")
}

fn python() -> Option<PathBuf> {
    copilot_testkit::cross_check_python("Python cross-check")
}

fn run(py: &Path, args: &[&str]) {
    let out = Command::new(py).args(args).output().expect("run python");
    assert!(
        out.status.success(),
        "{:?} failed: {}",
        args,
        String::from_utf8_lossy(&out.stderr)
    );
}

fn read_f32(p: &Path) -> Vec<f32> {
    std::fs::read(p)
        .unwrap()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

fn read_f64(p: &Path) -> Vec<f64> {
    std::fs::read(p)
        .unwrap()
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

#[test]
fn kaya_scipy_fixture_matches_numpy_epoching_and_matrw() {
    let Some(py) = python() else { return };
    for compress in [false, true] {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().to_str().unwrap();
        let script = repo().join("scripts/make_kaya_fixture.py");
        let mut args = vec![script.to_str().unwrap(), "--out", out];
        if compress {
            args.push("--compress");
        }
        run(&py, &args);
        let mat = dir.path().join("kaya.mat");
        let t = kaya::read_file(&mat).unwrap();
        let meta: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(dir.path().join("expected.json")).unwrap(),
        )
        .unwrap();
        let labels: Vec<u8> = meta["labels"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap() as u8)
            .collect();
        assert!(labels.len() > 10);
        assert_eq!(t.labels, labels, "compress={compress}");
        assert_eq!(t.fs, 200.0);
        assert_eq!(t.n_samples, 200);
        let names: Vec<String> = meta["channels"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap().to_string())
            .collect();
        assert_eq!(t.channels, names);
        let x = read_f32(&dir.path().join("expected_X.f32"));
        assert_eq!(t.data.len(), x.len());
        assert!(
            t.data.iter().zip(&x).all(|(a, b)| a == b),
            "samples differ from numpy's epoching"
        );

        // matrw as a second, independent parser of the same bytes. It requires the header to
        // read "MATLAB 5.0 MAT-file, " (scipy writes no comma), so give it that header.
        let mut bytes = std::fs::read(&mat).unwrap();
        let mut text = b"MATLAB 5.0 MAT-file, Platform: posix".to_vec();
        text.resize(116, b' ');
        bytes[..116].copy_from_slice(&text);
        let m = matrw::load_matfile_from_u8(&bytes).expect("matrw parses the fixture");
        let theirs = match m["o"]["data"].numeric_type() {
            Some(matrw::MatlabType::F64(v)) => v.clone(),
            other => panic!("matrw sees o.data as {other:?}"),
        };
        let vars = mat5::parse(&bytes, &mat).unwrap();
        let o = mat5::find(&vars, "o").unwrap();
        let Some(MatArray::Numeric(ours)) = o.field("data") else {
            panic!()
        };
        assert_eq!(ours.len(), theirs.len());
        assert!((0..theirs.len()).all(|i| ours.get(i) == Some(theirs[i])));
        let their_marker = match m["o"]["marker"].numeric_type() {
            Some(matrw::MatlabType::U8(v)) => v.clone(),
            other => panic!("matrw sees o.marker as {other:?}"),
        };
        let Some(MatArray::Numeric(our_marker)) = o.field("marker") else {
            panic!()
        };
        assert!((0..their_marker.len()).all(|i| our_marker.get(i) == Some(their_marker[i] as f64)));
    }
}

fn mne_spec(v1: bool, spr: u32) -> GdfSpec {
    let fs = 250u32;
    let len = 250 * 20;
    let mut channels: Vec<WChannel> = (0..25)
        .map(|c| WChannel {
            label: if c < 22 {
                format!("EEG-{c}")
            } else {
                format!("EOG-{}", c - 22)
            },
            unit: "uV".into(),
            phys_min: -100.0 - c as f64,
            phys_max: 100.0 + 2.0 * c as f64,
            dig_min: -32768.0,
            dig_max: 32767.0,
            samples: Samples::I16(
                (0..len)
                    .map(|s| ((c * 7919 + s * 104_729) % 65_536) as i64 as i16)
                    .collect(),
            ),
        })
        .collect();
    // One channel with a narrower digital range, as amplifiers often declare.
    channels[3].dig_min = -2048.0;
    channels[3].dig_max = 2047.0;
    if let Samples::I16(v) = &mut channels[3].samples {
        v.iter_mut().for_each(|x| *x = (*x as i32 % 2048) as i16);
    }
    let mut events = vec![WEvent {
        pos: 0,
        typ: 32766,
        chn: 0,
        dur: 1,
    }];
    for t in 0..2u32 {
        let start = 250 + t * 2000;
        events.push(WEvent {
            pos: start,
            typ: 768,
            chn: 0,
            dur: 500,
        });
        events.push(WEvent {
            pos: start + 500,
            typ: 769 + t as u16,
            chn: 0,
            dur: 313,
        });
    }
    events.push(WEvent {
        pos: 4250,
        typ: 1023,
        chn: 0,
        dur: 7,
    });
    GdfSpec {
        v1,
        fs,
        spr,
        channels,
        events,
    }
}

#[test]
fn gdf_reader_matches_mne() {
    let Some(py) = python() else { return };
    for (v1, spr) in [(false, 1), (false, 50), (true, 1), (true, 25)] {
        let spec = mne_spec(v1, spr);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("test.gdf");
        let bytes = gdf_writer::write(&spec).unwrap();
        std::fs::write(&path, &bytes).unwrap();
        let out = dir.path().join("mne");
        let script = repo().join("scripts/gdf_mne_check.py");
        run(
            &py,
            &[
                script.to_str().unwrap(),
                "--gdf",
                path.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ],
        );
        let meta: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("meta.json")).unwrap()).unwrap();
        let g = gdf::parse(&bytes, &path).unwrap();
        let names: Vec<&str> = meta["ch_names"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap())
            .collect();
        let ours: Vec<&str> = g.channels.iter().map(|c| c.label.as_str()).collect();
        assert_eq!(names, ours, "v1={v1}");
        assert_eq!(meta["sfreq"].as_f64().unwrap(), g.fs(0).unwrap());
        let n = meta["n_times"].as_u64().unwrap() as usize;
        assert_eq!(n, g.n_samples(0));
        let theirs = read_f64(&out.join("data.f64"));
        assert_eq!(theirs.len(), 25 * n);
        let mut worst = 0f64;
        for c in 0..25 {
            let scale = g.channels[c].to_microvolts().unwrap();
            for s in 0..n {
                let d = (g.physical(c, s).unwrap() * scale - theirs[c * n + s]).abs();
                worst = worst.max(d);
            }
        }
        assert!(
            worst < 1e-9,
            "v1={v1} spr={spr}: samples differ from MNE by {worst} uV"
        );
        let ann = meta["annotations"].as_array().unwrap();
        assert_eq!(ann.len(), g.events.len());
        let fs = g.fs(0).unwrap();
        for (a, e) in ann.iter().zip(&g.events) {
            assert_eq!((a["onset"].as_f64().unwrap() * fs).round() as u64, e.pos);
            assert_eq!((a["duration"].as_f64().unwrap() * fs).round() as u32, e.dur);
            assert_eq!(a["description"].as_str().unwrap(), e.typ.to_string());
        }
        // And the 2a epoching on top of it.
        let t = bci2a::from_bytes(
            &bytes,
            None,
            Session::Training,
            bci2a::DEFAULT_WINDOW,
            &path,
        )
        .unwrap();
        assert_eq!(t.labels, vec![0, 1]);
        assert_eq!(t.n_samples, 750);
        let cue = 750;
        assert!((t.channel(0, 5)[0] as f64 - theirs[5 * n + cue + 250]).abs() < 1e-4);
    }
}

fn s001() -> PathBuf {
    // In the tree (tests/data/eegmmidb/S001, ODC-By; see its README): a fresh clone has it.
    let d = repo().join("tests/data/eegmmidb/S001");
    assert!(
        d.join("SHA256SUMS").exists(),
        "{}: EEGMMIDB S001 not found; it is tracked in the repository (git checkout tests/data)",
        d.display()
    );
    d
}

#[test]
fn eegmmidb_s001_checksums() {
    let d = s001();
    let sums = std::fs::read_to_string(d.join("SHA256SUMS")).unwrap();
    let mut n = 0;
    for line in sums.lines().filter(|l| !l.trim().is_empty()) {
        let (hash, name) = line.split_once("  ").unwrap();
        let digest = Sha256::digest(std::fs::read(d.join(name.trim())).unwrap());
        let hex: String = digest.iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(hex, hash, "{name}");
        n += 1;
    }
    assert_eq!(n, 12);
}

#[test]
fn eegmmidb_s001_ninety_trials() {
    let t = eegmmidb::read_subject(&s001()).unwrap();
    assert_eq!(t.n_trials(), 90);
    let counts: Vec<usize> = (0..4)
        .map(|k| t.labels.iter().filter(|&&l| l == k).count())
        .collect();
    assert_eq!(counts, vec![23, 22, 21, 24]);
    assert_eq!(t.fs, 160.0);
    assert_eq!(t.n_samples, 640);
    assert_eq!(t.n_channels(), 64);
    assert!(t
        .channels
        .iter()
        .all(|c| !c.ends_with('.') && !c.is_empty()));
    for c in ["C3", "Cz", "C4", "Fc5", "Iz"] {
        assert!(t.channels.iter().any(|x| x == c), "{c} in {:?}", t.channels);
    }
    assert!(t.data.iter().all(|v| v.is_finite()));
    // Amplitudes are microvolts: EEG has a spread of tens of uV, not 1e-5 (volts) or 1e4.
    let sd = (t.data.iter().map(|v| (*v as f64).powi(2)).sum::<f64>() / t.data.len() as f64).sqrt();
    assert!((5.0..500.0).contains(&sd), "rms {sd}");
    let sub = eegmmidb::Options {
        channels: Some(vec!["C3".into(), "Cz".into(), "C4".into()]),
        ..Default::default()
    };
    let s = eegmmidb::read_subject_with(&s001(), &sub).unwrap();
    assert_eq!(s.channels, vec!["C3", "Cz", "C4"]);
    let c3 = t.channels.iter().position(|c| c == "C3").unwrap();
    assert_eq!(s.channel(17, 0), t.channel(17, c3));
}

#[test]
fn eegmmidb_edf_matches_edfplus_crate() {
    let path = s001().join("S001R04.edf");
    let bytes = std::fs::read(&path).unwrap();
    let ours = edf::parse(&bytes, &path).unwrap();
    let mut theirs = edfplus::EdfReader::open(&path).unwrap();
    let their_ann: Vec<(i64, String)> = theirs
        .annotations()
        .iter()
        .map(|a| (a.onset, a.description.clone()))
        .collect();
    let our_ann: Vec<(i64, String)> = ours
        .annotations
        .iter()
        .map(|a| ((a.onset * 1e7).round() as i64, a.text.clone()))
        .collect();
    assert_eq!(our_ann, their_ann);
    assert_eq!(our_ann.len(), 30);
    let eeg: Vec<usize> = (0..ours.signals.len())
        .filter(|&s| !ours.signals[s].annotation)
        .collect();
    assert_eq!(eeg.len(), 64);
    assert_eq!(theirs.header().signals.len(), 64);
    for (k, &s) in eeg.iter().enumerate().step_by(9) {
        let n = ours.n_samples(s);
        let v = theirs.read_physical_samples(k, n).unwrap();
        assert_eq!(v.len(), n);
        let worst = (0..n)
            .map(|i| (ours.physical(s, i).unwrap() - v[i]).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-9, "signal {k}: {worst}");
    }
}

fn vm_hwm_kib() -> u64 {
    let s = std::fs::read_to_string("/proc/self/status").unwrap();
    s.lines()
        .find(|l| l.starts_with("VmHWM:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|v| v.parse().ok())
        .unwrap()
}

/// A Kaya-size recording (625 000 samples x 22 channels of doubles, 110 MB uncompressed) is
/// read with a peak below twice that size, stored plain (as the published files are) or
/// zlib-compressed. Heavy (writes 2 x 110 MB), so run on demand:
/// `cargo test -p copilot-human --release --test io_crosscheck -- --ignored kaya_full_size --nocapture`
#[test]
#[ignore]
fn kaya_full_size_peak_memory() {
    let Some(py) = python() else { return };
    let raw = 625_000u64 * 22 * 8;
    for compress in [false, true] {
        let dir = tempfile::tempdir().unwrap();
        let script = repo().join("scripts/make_kaya_fixture.py");
        let mut args = vec![
            script.to_str().unwrap(),
            "--out",
            dir.path().to_str().unwrap(),
            "--seconds",
            "3125",
        ];
        if compress {
            args.push("--compress");
        }
        run(&py, &args);
        let mat = dir.path().join("kaya.mat");
        let size = std::fs::metadata(&mat).unwrap().len();
        let before = vm_hwm_kib() * 1024;
        let t = kaya::read_file(&mat).unwrap();
        let peak = vm_hwm_kib() * 1024;
        eprintln!(
            "kaya (compressed: {compress}): file {:.1} MB, {} trials, peak RSS {:.1} MB (baseline {:.1} MB) = {:.2}x the file, {:.2}x the raw data",
            size as f64 / 1e6,
            t.n_trials(),
            peak as f64 / 1e6,
            before as f64 / 1e6,
            peak as f64 / size as f64,
            peak as f64 / raw as f64
        );
        assert!(
            peak < 2 * raw.max(size),
            "peak {peak} bytes for a {size}-byte file"
        );
    }
}
