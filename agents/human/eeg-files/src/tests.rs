//! Unit and property tests of the readers, on files made by the test writers.

use super::bci2a::{self, Session};
use super::edf::{self, Annotation};
use super::edf_writer::{self, EdfSignal};
use super::gdf;
use super::gdf_writer::{self, GdfSpec, Samples, WChannel, WEvent};
use super::mat5::{self, MatArray};
use super::mat5_writer::{self, MatValue};
use super::{eegmmidb, kaya, IoError, Window};
use proptest::prelude::*;
use std::path::Path;

const KAYA_NAMES: [&str; 22] = [
    "Fp1", "Fp2", "F3", "F4", "C3", "C4", "P3", "P4", "O1", "O2", "A1", "A2", "F7", "F8", "T3",
    "T4", "T5", "T6", "Fz", "Cz", "Pz", "X5",
];

fn src() -> &'static Path {
    Path::new("test.bin")
}

// ---------------------------------------------------------------- MAT level 5

#[test]
fn mat5_roundtrip_all_kinds_plain_and_compressed() {
    for compress in [false, true] {
        let vars = vec![
            (
                "m",
                MatValue::Double {
                    dims: [2, 3],
                    data: vec![1.0, 2.0, 3.0, 4.0, 5.5, -6.0],
                },
            ),
            ("s", MatValue::Str("Cz µV".into())),
            (
                "c",
                MatValue::Cell(vec![MatValue::Str("a".into()), MatValue::Str("bc".into())]),
            ),
            (
                "st",
                MatValue::Struct(vec![
                    (
                        "x".into(),
                        MatValue::U8 {
                            dims: [1, 2],
                            data: vec![7, 250],
                        },
                    ),
                    (
                        "yy".into(),
                        MatValue::DoubleAsU8 {
                            dims: [1, 1],
                            data: vec![9],
                        },
                    ),
                ]),
            ),
        ];
        let bytes = mat5_writer::write(&vars, compress);
        let parsed = mat5::parse(&bytes, src()).unwrap();
        assert_eq!(parsed.len(), 4);
        let MatArray::Numeric(m) = mat5::find(&parsed, "m").unwrap() else {
            panic!()
        };
        assert_eq!(m.dims, vec![2, 3]);
        assert_eq!(
            (0..6).map(|i| m.get(i).unwrap()).collect::<Vec<_>>(),
            vec![1.0, 2.0, 3.0, 4.0, 5.5, -6.0]
        );
        assert_eq!(m.get(6), None);
        assert_eq!(
            mat5::find(&parsed, "s").unwrap().as_text().unwrap(),
            "Cz µV"
        );
        let MatArray::Cell { items, .. } = mat5::find(&parsed, "c").unwrap() else {
            panic!()
        };
        assert_eq!(items[1].as_text().unwrap(), "bc");
        let st = mat5::find(&parsed, "st").unwrap();
        let MatArray::Numeric(x) = st.field("x").unwrap() else {
            panic!()
        };
        assert_eq!(x.get(1), Some(250.0));
        let MatArray::Numeric(y) = st.field("yy").unwrap() else {
            panic!()
        };
        assert_eq!(y.class, mat5::MX_DOUBLE);
        assert_eq!(y.scalar(), Some(9.0));
        assert!(st.field("nope").is_none());
    }
}

#[test]
fn mat5_header_errors_are_clear() {
    let good = mat5_writer::write(&[("a", MatValue::Str("x".into()))], false);
    assert!(matches!(
        mat5::parse(&good[..100], src()),
        Err(IoError::Truncated { .. })
    ));
    let mut v73 = good.clone();
    v73[..19].copy_from_slice(b"MATLAB 7.3 MAT-file");
    let e = mat5::parse(&v73, src()).unwrap_err();
    assert!(matches!(e, IoError::Version { .. }), "{e}");
    assert!(e.to_string().contains("-v7"), "{e}");
    let mut other = good.clone();
    other[..6].copy_from_slice(b"HELLO!");
    assert!(matches!(
        mat5::parse(&other, src()),
        Err(IoError::Format { .. })
    ));
    let mut endian = good.clone();
    endian[126..128].copy_from_slice(b"XX");
    assert!(matches!(
        mat5::parse(&endian, src()),
        Err(IoError::Format { .. })
    ));
    let cut = &good[..good.len() - 3];
    let e = mat5::parse(cut, src()).unwrap_err();
    assert!(e.to_string().contains("test.bin"), "{e}");
}

#[test]
fn mat5_char_dims_larger_than_the_text_are_refused() {
    // Regression (found by cargo-fuzz, mat_kaya): a char array claiming 2^30 rows made
    // `as_text` build a 2^30-entry list.
    let mut bytes = mat5_writer::write(&[("s", MatValue::Str("ab".into()))], false);
    bytes[160..164].copy_from_slice(&(1i32 << 30).to_le_bytes());
    assert!(mat5::parse(&bytes, src()).is_ok());
    let vars = mat5::parse(&bytes, src()).unwrap();
    assert_eq!(mat5::find(&vars, "s").unwrap().as_text().unwrap(), "ab");
    bytes[160..164].copy_from_slice(&0i32.to_le_bytes());
    let e = mat5::parse(&bytes, src()).unwrap_err();
    assert!(e.to_string().contains("holds 2 characters"), "{e}");
    let oom = include_bytes!("testdata/fuzz-mat-kaya-oom-5568927e.mat");
    let _ = kaya::from_bytes(oom, src());
}

// ---------------------------------------------------------------- Kaya

/// A Kaya-layout file: `marker` per sample, channel c's sample s = c * 1000 + s.
fn kaya_file(marker: &[u8], fs: f64, compress: bool, names: &[&str]) -> Vec<u8> {
    let ns = marker.len();
    let nch = names.len();
    let mut data = Vec::with_capacity(ns * nch);
    for c in 0..nch {
        for s in 0..ns {
            data.push(c as f64 * 1000.0 + s as f64);
        }
    }
    let o = MatValue::Struct(vec![
        ("id".into(), MatValue::Str("subj".into())),
        (
            "nS".into(),
            MatValue::Double {
                dims: [1, 1],
                data: vec![ns as f64],
            },
        ),
        (
            "sampFreq".into(),
            MatValue::Double {
                dims: [1, 1],
                data: vec![fs],
            },
        ),
        (
            "marker".into(),
            MatValue::DoubleAsU8 {
                dims: [ns, 1],
                data: marker.to_vec(),
            },
        ),
        (
            "data".into(),
            MatValue::Double {
                dims: [ns, nch],
                data,
            },
        ),
        (
            "chnames".into(),
            MatValue::Cell(names.iter().map(|n| MatValue::Str(n.to_string())).collect()),
        ),
        (
            "binsuV".into(),
            MatValue::Double {
                dims: [1, 1],
                data: vec![1.0],
            },
        ),
    ]);
    mat5_writer::write(&[("o", o)], compress)
}

fn kaya_markers() -> Vec<u8> {
    // fs = 10: trials of 10 samples. Onsets at 2 (1), 12 (2, follows 1 directly),
    // 30 (4), 50 (3: passive, ignored), 60 (6), 75 (5: tongue, ignored), 95 (1, cut off).
    let mut m = vec![0u8; 100];
    for (start, code) in [(2, 1), (12, 2), (30, 4), (50, 3), (60, 6), (75, 5), (95, 1)] {
        for x in m.iter_mut().skip(start).take(10) {
            *x = code;
        }
    }
    m
}

#[test]
fn kaya_epochs_by_marker_change_in_paper_channel_order() {
    for compress in [false, true] {
        let bytes = kaya_file(&kaya_markers(), 10.0, compress, &KAYA_NAMES);
        let t = kaya::from_bytes(&bytes, src()).unwrap();
        assert_eq!(t.fs, 10.0);
        assert_eq!(t.n_samples, 10);
        assert_eq!(t.channels, kaya::CHANNELS.to_vec());
        assert_eq!(t.labels, vec![0, 1, 2, 3]);
        let onsets = [2usize, 12, 30, 60];
        for (ti, &on) in onsets.iter().enumerate() {
            for (k, name) in kaya::CHANNELS.iter().enumerate() {
                let col = KAYA_NAMES.iter().position(|n| n == name).unwrap();
                let ch = t.channel(ti, k);
                assert_eq!(ch[0], (col * 1000 + on) as f32);
                assert_eq!(ch[9], (col * 1000 + on + 9) as f32);
            }
        }
    }
}

#[test]
fn kaya_streaming_file_reader_agrees_with_in_memory_parse() {
    let dir = tempfile::tempdir().unwrap();
    for compress in [false, true] {
        let bytes = kaya_file(&kaya_markers(), 10.0, compress, &KAYA_NAMES);
        let path = dir.path().join("k.mat");
        std::fs::write(&path, &bytes).unwrap();
        assert_eq!(
            kaya::read_file(&path).unwrap(),
            kaya::from_bytes(&bytes, src()).unwrap()
        );
        for cut in (0..bytes.len()).step_by(97) {
            std::fs::write(&path, &bytes[..cut]).unwrap();
            let a = kaya::read_file(&path);
            let b = kaya::from_bytes(&bytes[..cut], src());
            assert_eq!(a.is_ok(), b.is_ok(), "cut at {cut}: {a:?} vs {b:?}");
            if let Err(e) = a {
                assert!(e.to_string().contains("k.mat"), "{e}");
            }
        }
    }
}

#[test]
fn kaya_bad_inputs_name_the_problem() {
    let mut names = KAYA_NAMES.to_vec();
    names[4] = "CC3";
    let e = kaya::from_bytes(&kaya_file(&kaya_markers(), 10.0, false, &names), src()).unwrap_err();
    assert!(
        matches!(e, IoError::Channels { .. }) && e.to_string().contains("C3"),
        "{e}"
    );

    let e = kaya::from_bytes(&kaya_file(&[0u8; 50], 10.0, false, &KAYA_NAMES), src()).unwrap_err();
    assert!(e.to_string().contains("no trial"), "{e}");

    let e =
        kaya::from_bytes(&kaya_file(&kaya_markers(), 0.0, false, &KAYA_NAMES), src()).unwrap_err();
    assert!(e.to_string().contains("sampFreq"), "{e}");

    let no_o = mat5_writer::write(&[("x", MatValue::Str("y".into()))], false);
    let e = kaya::from_bytes(&no_o, src()).unwrap_err();
    assert!(e.to_string().contains("no variable 'o'"), "{e}");

    // nS disagreeing with the data.
    let o = MatValue::Struct(vec![
        (
            "nS".into(),
            MatValue::Double {
                dims: [1, 1],
                data: vec![7.0],
            },
        ),
        (
            "sampFreq".into(),
            MatValue::Double {
                dims: [1, 1],
                data: vec![10.0],
            },
        ),
        (
            "marker".into(),
            MatValue::U8 {
                dims: [4, 1],
                data: vec![0, 1, 1, 1],
            },
        ),
        (
            "data".into(),
            MatValue::Double {
                dims: [4, 1],
                data: vec![0.0; 4],
            },
        ),
        (
            "chnames".into(),
            MatValue::Cell(vec![MatValue::Str("C3".into())]),
        ),
    ]);
    let e = kaya::from_bytes(&mat5_writer::write(&[("o", o)], false), src()).unwrap_err();
    assert!(matches!(e, IoError::Inconsistent { .. }), "{e}");

    let e = kaya::read_file(Path::new("/nonexistent/kaya.mat")).unwrap_err();
    assert!(matches!(e, IoError::Open { .. }) && e.to_string().contains("/nonexistent/kaya.mat"));
}

#[test]
fn kaya_nan_sample_in_a_trial_is_an_error() {
    let marker = kaya_markers();
    let ns = marker.len();
    let mut data = vec![1.0; ns * 22];
    data[4 * ns + 13] = f64::NAN; // C3 (column 4), inside the trial at 12
    let o = MatValue::Struct(vec![
        (
            "nS".into(),
            MatValue::Double {
                dims: [1, 1],
                data: vec![ns as f64],
            },
        ),
        (
            "sampFreq".into(),
            MatValue::Double {
                dims: [1, 1],
                data: vec![10.0],
            },
        ),
        (
            "marker".into(),
            MatValue::U8 {
                dims: [ns, 1],
                data: marker,
            },
        ),
        (
            "data".into(),
            MatValue::Double {
                dims: [ns, 22],
                data,
            },
        ),
        (
            "chnames".into(),
            MatValue::Cell(
                KAYA_NAMES
                    .iter()
                    .map(|n| MatValue::Str(n.to_string()))
                    .collect(),
            ),
        ),
    ]);
    let e = kaya::from_bytes(&mat5_writer::write(&[("o", o)], false), src()).unwrap_err();
    match e {
        IoError::NonFinite {
            channel, sample, ..
        } => {
            assert_eq!((channel.as_str(), sample), ("C3", 13))
        }
        other => panic!("{other}"),
    }
}

// ---------------------------------------------------------------- GDF

fn digital(c: usize, s: usize) -> i16 {
    ((c * 7919 + s * 104_729) % 65_536) as i64 as i16
}

/// A BCI-IV-2a-like spec: 22 EEG + 3 EOG channels, `n_trials` trials of 8 s.
fn spec_2a(v1: bool, fs: u32, spr: u32, n_trials: usize, eval: bool) -> GdfSpec {
    let len = (n_trials * 8 + 2) * fs as usize;
    let len = len.div_ceil(spr as usize) * spr as usize;
    let mut labels: Vec<String> = [
        "EEG-Fz", "EEG-0", "EEG-1", "EEG-2", "EEG-3", "EEG-4", "EEG-5", "EEG-C3", "EEG-6",
        "EEG-Cz", "EEG-7", "EEG-C4", "EEG-8", "EEG-9", "EEG-10", "EEG-11", "EEG-12", "EEG-13",
        "EEG-14", "EEG-Pz", "EEG-15", "EEG-16",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    labels.extend(["EOG-left", "EOG-central", "EOG-right"].map(String::from));
    let channels = labels
        .into_iter()
        .enumerate()
        .map(|(c, label)| WChannel {
            label,
            unit: "uV".into(),
            phys_min: -100.0,
            phys_max: 100.0,
            dig_min: -32768.0,
            dig_max: 32767.0,
            samples: Samples::I16((0..len).map(|s| digital(c, s)).collect()),
        })
        .collect();
    let mut events = vec![WEvent {
        pos: 0,
        typ: bci2a::EV_NEW_RUN,
        chn: 0,
        dur: 1,
    }];
    for t in 0..n_trials {
        let start = (fs as usize * (1 + 8 * t)) as u32;
        events.push(WEvent {
            pos: start,
            typ: bci2a::EV_TRIAL_START,
            chn: 0,
            dur: 2 * fs,
        });
        if t == 1 {
            events.push(WEvent {
                pos: start,
                typ: bci2a::EV_REJECTED,
                chn: 0,
                dur: 2 * fs,
            });
        }
        let typ = if eval {
            bci2a::EV_UNKNOWN_CUE
        } else {
            [769, 770, 771, 772][t % 4]
        };
        events.push(WEvent {
            pos: start + 2 * fs,
            typ,
            chn: 0,
            dur: fs * 5 / 4,
        });
    }
    GdfSpec {
        v1,
        fs,
        spr,
        channels,
        events,
    }
}

fn cal(d: i16) -> f64 {
    (d as f64 + 32768.0) * 200.0 / 65535.0 - 100.0
}

#[test]
fn gdf_roundtrip_both_versions_and_record_sizes() {
    for (v1, spr) in [(false, 1), (false, 25), (true, 1), (true, 10)] {
        let spec = spec_2a(v1, 50, spr, 3, false);
        let bytes = gdf_writer::write(&spec).unwrap();
        let g = gdf::parse(&bytes, src()).unwrap();
        assert_eq!(g.channels.len(), 25);
        assert_eq!(g.fs(0), Some(50.0));
        assert_eq!(g.n_samples(3), spec.channels[3].samples.len());
        assert_eq!(g.channels[24].label, "EOG-right");
        for &(c, s) in &[(0usize, 0usize), (7, 77), (24, 1299)] {
            assert_eq!(g.digital(c, s), Some(digital(c, s) as f64));
            let p = g.physical(c, s).unwrap();
            assert!((p - cal(digital(c, s))).abs() < 1e-9);
        }
        assert_eq!(g.events.len(), spec.events.len());
        for (e, w) in g.events.iter().zip(&spec.events) {
            assert_eq!(
                (e.pos, e.typ, e.chn, e.dur),
                (w.pos as u64, w.typ, w.chn, w.dur)
            );
        }
        assert_eq!(g.event_rate, 50.0);
    }
}

#[test]
fn gdf_rejects_bad_versions_and_truncation() {
    let bytes = gdf_writer::write(&spec_2a(false, 50, 1, 2, false)).unwrap();
    let mut v3 = bytes.clone();
    v3[4..8].copy_from_slice(b"3.00");
    assert!(matches!(
        gdf::parse(&v3, src()),
        Err(IoError::Version { .. })
    ));
    let mut junk = bytes.clone();
    junk[..3].copy_from_slice(b"EDF");
    assert!(matches!(
        gdf::parse(&junk, src()),
        Err(IoError::Format { .. })
    ));
    let e = gdf::parse(&bytes[..bytes.len() / 2], src()).unwrap_err();
    assert!(matches!(e, IoError::Truncated { .. }), "{e}");
    let e = gdf::parse(&bytes[..bytes.len() - 5], src()).unwrap_err();
    assert!(e.to_string().contains("event table"), "{e}");
    // Without an event table the file still parses (no events).
    let spec = spec_2a(false, 50, 1, 2, false);
    let data_end = 256 * 26 + spec.channels[0].samples.len() * 25 * 2;
    let g = gdf::parse(&bytes[..data_end], src()).unwrap();
    assert!(g.events.is_empty());
}

#[test]
fn bci2a_training_trials_window_and_mapping() {
    let spec = spec_2a(false, 50, 5, 4, false);
    let bytes = gdf_writer::write(&spec).unwrap();
    let t = bci2a::from_bytes(
        &bytes,
        None,
        Session::Training,
        bci2a::DEFAULT_WINDOW,
        src(),
    )
    .unwrap();
    assert_eq!(t.channels, bci2a::CHANNELS.to_vec());
    assert_eq!(t.fs, 50.0);
    assert_eq!(t.n_samples, 150);
    // Cues 769, 770, 771, 772 -> Left, Right, Down, Up.
    assert_eq!(t.labels, vec![0, 1, 3, 2]);
    for trial in 0..4 {
        let cue = 50 * (1 + 8 * trial) + 100;
        for c in [0usize, 7, 21] {
            let ch = t.channel(trial, c);
            assert!((ch[0] as f64 - cal(digital(c, cue + 50))).abs() < 1e-4);
            assert!((ch[149] as f64 - cal(digital(c, cue + 199))).abs() < 1e-4);
        }
    }
    let w = Window {
        offset_s: -0.5,
        length_s: 1.0,
    };
    let t2 = bci2a::from_bytes(&bytes, None, Session::Training, w, src()).unwrap();
    assert_eq!(t2.n_samples, 50);
    assert!((t2.channel(0, 0)[0] as f64 - cal(digital(0, 150 - 25))).abs() < 1e-4);
}

#[test]
fn bci2a_evaluation_labels_from_mat() {
    let bytes = gdf_writer::write(&spec_2a(true, 50, 1, 4, true)).unwrap();
    let labels = mat5_writer::write(
        &[(
            "classlabel",
            MatValue::DoubleAsU8 {
                dims: [4, 1],
                data: vec![4, 3, 2, 1],
            },
        )],
        true,
    );
    let t = bci2a::from_bytes(
        &bytes,
        Some(&labels),
        Session::Evaluation,
        bci2a::DEFAULT_WINDOW,
        src(),
    )
    .unwrap();
    assert_eq!(t.labels, vec![2, 3, 1, 0]);
    let e = bci2a::from_bytes(
        &bytes,
        None,
        Session::Evaluation,
        bci2a::DEFAULT_WINDOW,
        src(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("A0sE.mat"), "{e}");
    let short = mat5_writer::write(
        &[(
            "classlabel",
            MatValue::Double {
                dims: [3, 1],
                data: vec![1.0, 2.0, 3.0],
            },
        )],
        false,
    );
    let e = bci2a::from_bytes(
        &bytes,
        Some(&short),
        Session::Evaluation,
        bci2a::DEFAULT_WINDOW,
        src(),
    )
    .unwrap_err();
    assert!(matches!(e, IoError::Inconsistent { .. }), "{e}");
    let bad = mat5_writer::write(
        &[(
            "classlabel",
            MatValue::Double {
                dims: [4, 1],
                data: vec![1.0, 2.0, 5.0, 1.0],
            },
        )],
        false,
    );
    let e = bci2a::from_bytes(
        &bytes,
        Some(&bad),
        Session::Evaluation,
        bci2a::DEFAULT_WINDOW,
        src(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("classlabel(3) = 5"), "{e}");
    // A training read of an evaluation file says what to do.
    let e = bci2a::from_bytes(
        &bytes,
        None,
        Session::Training,
        bci2a::DEFAULT_WINDOW,
        src(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("Session::Evaluation"), "{e}");
}

#[test]
fn bci2a_nan_in_float_channel_and_wrong_channel_count() {
    let mut spec = spec_2a(false, 50, 1, 2, false);
    let n = spec.channels[0].samples.len();
    let mut f: Vec<f32> = vec![0.5; n];
    f[50 + 100 + 60] = f32::INFINITY; // trial 0, cue at 150, window from 200: sample 210
    spec.channels[3].samples = Samples::F32(f);
    let bytes = gdf_writer::write(&spec).unwrap();
    let e = bci2a::from_bytes(
        &bytes,
        None,
        Session::Training,
        bci2a::DEFAULT_WINDOW,
        src(),
    )
    .unwrap_err();
    match e {
        IoError::NonFinite {
            channel, sample, ..
        } => assert_eq!((channel.as_str(), sample), ("EEG-2", 210)),
        other => panic!("{other}"),
    }
    let mut spec = spec_2a(false, 50, 1, 2, false);
    spec.channels.remove(5);
    let bytes = gdf_writer::write(&spec).unwrap();
    let e = bci2a::from_bytes(
        &bytes,
        None,
        Session::Training,
        bci2a::DEFAULT_WINDOW,
        src(),
    )
    .unwrap_err();
    assert!(
        matches!(e, IoError::Channels { .. }) && e.to_string().contains("21 non-EOG"),
        "{e}"
    );
}

#[test]
fn bci2a_files_on_disk() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("A03T.gdf"),
        gdf_writer::write(&spec_2a(false, 50, 1, 4, false)).unwrap(),
    )
    .unwrap();
    std::fs::write(
        dir.path().join("A03E.gdf"),
        gdf_writer::write(&spec_2a(false, 50, 1, 4, true)).unwrap(),
    )
    .unwrap();
    let t = bci2a::read_subject(dir.path(), Session::Training, bci2a::DEFAULT_WINDOW).unwrap();
    assert_eq!(t.n_trials(), 4);
    let e =
        bci2a::read_subject(dir.path(), Session::Evaluation, bci2a::DEFAULT_WINDOW).unwrap_err();
    assert!(e.to_string().contains("true_labels"), "{e}");
    std::fs::create_dir(dir.path().join("true_labels")).unwrap();
    std::fs::write(
        dir.path().join("true_labels/A03E.mat"),
        mat5_writer::write(
            &[(
                "classlabel",
                MatValue::U8 {
                    dims: [4, 1],
                    data: vec![1, 1, 2, 2],
                },
            )],
            false,
        ),
    )
    .unwrap();
    let t =
        bci2a::read_subject_n(dir.path(), 3, Session::Evaluation, bci2a::DEFAULT_WINDOW).unwrap();
    assert_eq!(t.labels, vec![0, 0, 1, 1]);
    let e =
        bci2a::read_subject_n(dir.path(), 4, Session::Training, bci2a::DEFAULT_WINDOW).unwrap_err();
    assert!(
        matches!(e, IoError::Open { .. }) && e.to_string().contains("A04T.gdf"),
        "{e}"
    );
}

#[test]
fn bci2a_overlapping_windows_from_corrupt_events_are_refused() {
    let mut spec = spec_2a(false, 50, 1, 1, false);
    for _ in 0..500 {
        spec.events.push(WEvent {
            pos: 150,
            typ: 769,
            chn: 0,
            dur: 1,
        });
    }
    let bytes = gdf_writer::write(&spec).unwrap();
    let e = bci2a::from_bytes(
        &bytes,
        None,
        Session::Training,
        bci2a::DEFAULT_WINDOW,
        src(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("overlap"), "{e}");
}

// ---------------------------------------------------------------- EDF+

fn edf_run(fs: usize, n_records: usize, ann: &[(f64, &str)]) -> Vec<u8> {
    let signals: Vec<EdfSignal> = ["Fc5.", "C3..", "Cz.."]
        .iter()
        .enumerate()
        .map(|(c, l)| EdfSignal {
            label: l.to_string(),
            unit: "uV".into(),
            phys_min: -8092.0,
            phys_max: 8092.0,
            dig_min: -8092,
            dig_max: 8092,
            samples: (0..fs * n_records).map(|s| (c * 1000 + s) as i16).collect(),
        })
        .collect();
    let anns: Vec<Annotation> = ann
        .iter()
        .map(|&(onset, text)| Annotation {
            onset,
            duration: Some(4.1),
            text: text.into(),
        })
        .collect();
    edf_writer::write(fs, &signals, &anns)
}

#[test]
fn edf_roundtrip_and_tal() {
    let bytes = edf_run(16, 6, &[(0.0, "T0"), (1.0, "T1"), (2.5, "T2")]);
    let f = edf::parse(&bytes, src()).unwrap();
    assert_eq!(f.kind, "EDF+C");
    assert_eq!(f.signals.len(), 4);
    assert!(f.signals[3].annotation);
    assert_eq!(f.fs(1), Some(16.0));
    assert_eq!(f.physical(1, 17), Some(1017.0));
    let texts: Vec<_> = f
        .annotations
        .iter()
        .map(|a| (a.onset, a.text.as_str(), a.duration))
        .collect();
    assert_eq!(
        texts,
        vec![
            (0.0, "T0", Some(4.1)),
            (1.0, "T1", Some(4.1)),
            (2.5, "T2", Some(4.1))
        ]
    );
}

#[test]
fn eegmmidb_run_classes_window_and_channels() {
    let bytes = edf_run(16, 8, &[(0.0, "T0"), (1.0, "T1"), (2.5, "T2"), (6.0, "T1")]);
    let opts = eegmmidb::Options {
        window: Window {
            offset_s: 0.0,
            length_s: 1.0,
        },
        channels: None,
    };
    let t = eegmmidb::run_from_bytes(&bytes, false, &opts, src()).unwrap();
    assert_eq!(t.channels, vec!["Fc5", "C3", "Cz"]);
    assert_eq!(t.labels, vec![0, 1, 0]);
    assert_eq!(t.channel(1, 1)[0], 1040.0); // onset 2.5 s = sample 40
    let t = eegmmidb::run_from_bytes(&bytes, true, &opts, src()).unwrap();
    assert_eq!(t.labels, vec![2, 3, 2]);
    // The last trial's 4-s window leaves the 8-s recording and is dropped.
    let t = eegmmidb::run_from_bytes(&bytes, true, &eegmmidb::Options::default(), src()).unwrap();
    assert_eq!(t.labels, vec![2, 3]);
    let sub = eegmmidb::Options {
        window: opts.window,
        channels: Some(vec!["cz".into(), "FC5".into()]),
    };
    let t = eegmmidb::run_from_bytes(&bytes, false, &sub, src()).unwrap();
    assert_eq!(t.channels, vec!["Cz", "Fc5"]);
    assert_eq!(t.channel(0, 0)[0], 2016.0);
    let bad = eegmmidb::Options {
        window: opts.window,
        channels: Some(vec!["O9".into()]),
    };
    let e = eegmmidb::run_from_bytes(&bytes, false, &bad, src()).unwrap_err();
    assert!(
        matches!(e, IoError::Channels { .. }) && e.to_string().contains("O9"),
        "{e}"
    );
    let neg = eegmmidb::Options {
        window: Window {
            offset_s: 0.0,
            length_s: -1.0,
        },
        channels: None,
    };
    assert!(matches!(
        eegmmidb::run_from_bytes(&bytes, false, &neg, src()),
        Err(IoError::Config { .. })
    ));
}

#[test]
fn a_file_that_is_not_edf_is_said_to_be_so() {
    for junk in [
        &b"hello, this is a text file"[..],
        b"PK\x03\x04zip",
        b"",
        b"\xffBIOSEMI",
    ] {
        let e = edf::parse(junk, src()).unwrap_err();
        assert!(
            matches!(e, IoError::Format { .. }) && e.to_string().contains("not an EDF file"),
            "{junk:?}: {e}"
        );
        assert!(!e.to_string().contains("download it again"), "{e}");
    }
    // A real EDF cut short is still truncated.
    let bytes = edf_run(16, 2, &[(0.0, "T1")]);
    assert!(matches!(
        edf::parse(&bytes[..100], src()),
        Err(IoError::Truncated { .. })
    ));
}

#[test]
fn edf_bad_headers() {
    let bytes = edf_run(16, 2, &[(0.0, "T1")]);
    let mut v = bytes.clone();
    v[0] = b'1';
    assert!(matches!(
        edf::parse(&v, src()),
        Err(IoError::Version { .. })
    ));
    let mut d = bytes.clone();
    d[192..197].copy_from_slice(b"EDF+D");
    assert!(edf::parse(&d, src())
        .unwrap_err()
        .to_string()
        .contains("EDF+D"));
    let mut n = bytes.clone();
    n[252..256].copy_from_slice(b"x   ");
    assert!(edf::parse(&n, src())
        .unwrap_err()
        .to_string()
        .contains("number of signals"));
    assert!(matches!(
        edf::parse(&bytes[..bytes.len() - 1], src()),
        Err(IoError::Truncated { .. })
    ));
    let dir = tempfile::tempdir().unwrap();
    let e = eegmmidb::read_subject(dir.path()).unwrap_err();
    assert!(e.to_string().contains("R04.edf"), "{e}");
}

// ---------------------------------------------------------------- crafted-input regressions

/// The trial shape every reader promises, so no consumer can index out of range
/// (`Trials::channel`) or chunk by zero samples.
fn assert_well_formed(t: &crate::Trials) {
    assert!(
        t.n_samples > 0 && t.n_channels() > 0 && t.n_trials() > 0,
        "{t:?}"
    );
    assert_eq!(t.data.len(), t.n_trials() * t.n_channels() * t.n_samples);
    assert!(t.labels.iter().all(|&l| (l as usize) < crate::N_CLASSES));
}

#[test]
fn bci2a_cue_position_overflow_regression() {
    // Found by `gdf_and_bci2a_never_panic` ("attempt to add with overflow" at bci2a.rs:341,
    // `fits`), minimal input: v1 = false, eval = false, one byte flip to 0 at offset
    // 2458360456435816311 % 10336 = 10263, the top byte of the GDF 2 event table's f32 rate
    // (4.0 = 0x40800000 -> 0x00800000 = 1.2e-38 Hz). Every cue then sits at sample
    // pos * 4 Hz / 1.2e-38 Hz ~ 1e39, which saturated to i64::MAX in `round() as i64` and
    // overflowed when the window offset was added. Byte values 0..=35 all crashed, in both
    // sessions; the evaluation-shaped file has the same layout.
    let labels = mat5_writer::write(
        &[(
            "classlabel",
            MatValue::U8 {
                dims: [2, 1],
                data: vec![1, 2],
            },
        )],
        false,
    );
    for (eval, session) in [(false, Session::Training), (true, Session::Evaluation)] {
        let base = gdf_writer::write(&spec_2a(false, 4, 2, 2, eval)).unwrap();
        assert_eq!(2458360456435816311usize % base.len(), 10263);
        assert_eq!(base[10263], 0x40);
        let bytes = mutate(&base, &Mutation::Flip(vec![(2458360456435816311, 0)]));
        let g = gdf::parse(&bytes, src()).unwrap();
        assert!(
            g.event_rate > 0.0 && g.event_rate < 1e-37,
            "{}",
            g.event_rate
        );
        for window in [
            bci2a::DEFAULT_WINDOW,
            Window {
                offset_s: -1.0,
                length_s: 1.0,
            },
        ] {
            // Every cue window is far past the recording: all trials dropped, a clear error.
            let e = bci2a::from_bytes(&bytes, Some(&labels), session, window, src()).unwrap_err();
            assert!(
                matches!(e, IoError::NotFound { .. })
                    && e.to_string().contains("no trial window fits"),
                "{e}"
            );
        }
        // Every other value of that byte: never a panic, and well-formed trials when it reads.
        for b in 0..=255u8 {
            let bytes = mutate(&base, &Mutation::Flip(vec![(10263, b)]));
            let r = bci2a::from_bytes(&bytes, Some(&labels), session, bci2a::DEFAULT_WINDOW, src());
            if let Ok(t) = r {
                assert_well_formed(&t);
            }
        }
    }
}

#[test]
fn window_start_rejects_positions_no_recording_has() {
    use super::window_start;
    assert_eq!(window_start(10.0, 5, 3, 100), Some(15));
    assert_eq!(window_start(10.4, -10, 90, 100), Some(0));
    assert_eq!(window_start(10.0, -11, 3, 100), None);
    assert_eq!(window_start(10.0, 0, 91, 100), None);
    for at in [
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NAN,
        1e300,
        -1e300,
        9.3e18,
        -9.3e18,
    ] {
        for off in [i64::MIN, -1_000_000_000_000, 0, 1_000_000_000_000, i64::MAX] {
            assert_eq!(window_start(at, off, 750, usize::MAX), None, "{at} {off}");
        }
    }
    assert_eq!(
        window_start(0.0, i64::MAX, 1, usize::MAX),
        Some(i64::MAX as usize)
    );
    assert_eq!(window_start(1.0, i64::MAX, 1, usize::MAX), None);
    assert_eq!(window_start(0.0, 0, usize::MAX, usize::MAX), Some(0));
    assert_eq!(window_start(1.0, 0, usize::MAX, usize::MAX), None);
}

#[test]
fn eegmmidb_onset_overflow_regression() {
    // An annotation at +1e300 s (any finite TAL onset parses) put the window start at
    // `(1e300 * fs).round() as i64` = i64::MAX, and adding a positive window offset
    // overflowed; -1e300 with a negative offset overflowed the other way.
    for (onset, offset_s) in [(1e300, 0.5), (-1e300, -0.5), (1e18, 0.5), (-1e18, -0.5)] {
        let mut bytes = edf_run(16, 6, &[(1.0, "T0"), (onset, "T1")]);
        // The writer signs every onset "+": make "+-1000..." the TAL onset "-01000...".
        if let Some(i) = bytes.windows(2).position(|w| w == b"+-") {
            bytes[i..i + 2].copy_from_slice(b"-0");
        }
        assert_eq!(
            edf::parse(&bytes, src()).unwrap().annotations[1].onset,
            onset
        );
        let opts = eegmmidb::Options {
            window: Window {
                offset_s,
                length_s: 1.0,
            },
            channels: None,
        };
        let e = eegmmidb::run_from_bytes(&bytes, false, &opts, src()).unwrap_err();
        assert!(e.to_string().contains("no T1/T2 trial"), "{onset}: {e}");
    }
}

#[test]
fn kaya_sampling_rate_below_half_hertz_is_refused() {
    // sampFreq 0.4 Hz made 1-s trials of round(0.4) = 0 samples: the reader returned trials
    // with `n_samples == 0`, which the feature code then chunks by.
    let e =
        kaya::from_bytes(&kaya_file(&kaya_markers(), 0.4, false, &KAYA_NAMES), src()).unwrap_err();
    assert!(e.to_string().contains("sampFreq = 0.4"), "{e}");
    let t = kaya::from_bytes(&kaya_file(&kaya_markers(), 0.5, false, &KAYA_NAMES), src()).unwrap();
    assert_well_formed(&t);
    assert_eq!(t.n_samples, 1);
}

#[test]
fn edf_zero_sample_records_are_not_walked() {
    // Every signal at 0 samples per record and 99,999,999 records: zero data bytes, so the
    // header is consistent, and the annotation loop used to visit all 10^8 empty records.
    let mut bytes = edf_run(16, 1, &[(0.0, "T1")]);
    let ns = 4;
    bytes[236..244].copy_from_slice(b"99999999");
    for s in 0..ns {
        let at = 256 + 216 * ns + 8 * s;
        bytes[at..at + 8].copy_from_slice(b"0       ");
    }
    bytes.truncate(256 * (ns + 1));
    let t0 = std::time::Instant::now();
    let f = edf::parse(&bytes, src()).unwrap();
    assert!(
        t0.elapsed() < std::time::Duration::from_millis(500),
        "{:?}",
        t0.elapsed()
    );
    assert_eq!(f.n_records, 99_999_999);
    assert!(f.annotations.is_empty());
    assert_eq!(f.n_samples(0), 0);
    let e =
        eegmmidb::run_from_bytes(&bytes, false, &eegmmidb::Options::default(), src()).unwrap_err();
    assert!(matches!(e, IoError::Inconsistent { .. }), "{e}");
}

// ---------------------------------------------------------------- never panic

#[derive(Debug, Clone)]
enum Mutation {
    Truncate(usize),
    Flip(Vec<(usize, u8)>),
    /// Flips counted from the end of the file (`0` is the last byte).
    TailFlip(Vec<(usize, u8)>),
    Splice(usize, Vec<u8>),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        any::<usize>().prop_map(Mutation::Truncate),
        prop::collection::vec((any::<usize>(), any::<u8>()), 1..16).prop_map(Mutation::Flip),
        (any::<usize>(), prop::collection::vec(any::<u8>(), 0..64))
            .prop_map(|(a, b)| Mutation::Splice(a, b)),
    ]
}

fn mutate(base: &[u8], m: &Mutation) -> Vec<u8> {
    let mut v = base.to_vec();
    match m {
        Mutation::Truncate(n) => v.truncate(n % (base.len() + 1)),
        Mutation::Flip(f) => {
            for &(i, b) in f {
                let i = i % v.len();
                v[i] = b;
            }
        }
        Mutation::TailFlip(f) => {
            for &(i, b) in f {
                let n = v.len();
                v[n - 1 - i % n] = b;
            }
        }
        Mutation::Splice(at, bytes) => {
            let at = at % (v.len() + 1);
            v.splice(at..at, bytes.iter().copied());
        }
    }
    v
}

/// Header-heavy mutations: flips concentrated in the first `n` bytes, where the structure is.
fn header_flips(n: usize) -> impl Strategy<Value = Mutation> {
    prop::collection::vec((0..n, any::<u8>()), 1..8).prop_map(Mutation::Flip)
}

/// Flips concentrated in the last `n` bytes (a GDF file's event table).
fn tail_flips(n: usize) -> impl Strategy<Value = Mutation> {
    prop::collection::vec((0..n, any::<u8>()), 1..8).prop_map(Mutation::TailFlip)
}

fn small_kaya() -> Vec<u8> {
    let mut m = vec![0u8; 40];
    m[3..13].iter_mut().for_each(|x| *x = 1);
    m[20..30].iter_mut().for_each(|x| *x = 6);
    kaya_file(&m, 10.0, false, &KAYA_NAMES)
}

/// `cases` unless `PROPTEST_CASES` says otherwise. (`ProptestConfig::default()` reads that
/// variable, but an explicit `cases: 400` overrode it, so raising it had no effect.)
fn cases(default: u32) -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

proptest! {
    // Failures persist to agents/human/proptest-regressions/io/tests.txt (the default
    // `FileFailurePersistence::SourceParallel`), replayed first on every run.
    #![proptest_config(ProptestConfig { cases: cases(400), ..ProptestConfig::default() })]

    #[test]
    fn mat_and_kaya_never_panic(m in mutation(), compress in any::<bool>()) {
        let base = if compress {
            let mut mk = vec![0u8; 30];
            mk[3..13].iter_mut().for_each(|x| *x = 2);
            kaya_file(&mk, 10.0, true, &KAYA_NAMES)
        } else {
            small_kaya()
        };
        let bytes = mutate(&base, &m);
        let _ = mat5::parse(&bytes, src());
        if let Ok(t) = kaya::from_bytes(&bytes, src()) {
            assert_well_formed(&t);
        }
        let _ = bci2a::labels_from_bytes(&bytes, src());
    }

    #[test]
    fn kaya_header_mutations_never_panic(m in header_flips(400)) {
        let bytes = mutate(&small_kaya(), &m);
        if let Ok(t) = kaya::from_bytes(&bytes, src()) {
            assert_well_formed(&t);
        }
    }

    #[test]
    fn gdf_and_bci2a_never_panic(m in mutation(), v1 in any::<bool>(), eval in any::<bool>()) {
        let base = gdf_writer::write(&spec_2a(v1, 4, 2, 2, eval)).unwrap();
        let bytes = mutate(&base, &m);
        if let Ok(g) = gdf::parse(&bytes, src()) {
            for c in 0..g.channels.len().min(30) {
                let _ = g.physical(c, g.n_samples(c).saturating_sub(1));
            }
        }
        let labels = mat5_writer::write(&[("classlabel", MatValue::U8 { dims: [2, 1], data: vec![1, 2] })], false);
        let session = if eval { Session::Evaluation } else { Session::Training };
        if let Ok(t) = bci2a::from_bytes(&bytes, Some(&labels), session, bci2a::DEFAULT_WINDOW, src()) {
            assert_well_formed(&t);
        }
        // A window before the cue: negative offsets take the other side of every check.
        let before = Window { offset_s: -1.5, length_s: 1.0 };
        if let Ok(t) = bci2a::from_bytes(&bytes, Some(&labels), session, before, src()) {
            assert_well_formed(&t);
        }
    }

    #[test]
    fn gdf_header_mutations_never_panic(m in header_flips(256 * 26)) {
        let base = gdf_writer::write(&spec_2a(false, 4, 2, 2, false)).unwrap();
        let bytes = mutate(&base, &m);
        if let Ok(t) = bci2a::from_bytes(&bytes, None, Session::Training, bci2a::DEFAULT_WINDOW, src()) {
            assert_well_formed(&t);
        }
    }

    #[test]
    fn gdf_event_table_mutations_never_panic(m in tail_flips(8 + 6 * 12), v1 in any::<bool>(), eval in any::<bool>()) {
        // The event table (rate, count, positions, types) of a 2-trial file is its last
        // 80 bytes: where `bci2a_cue_position_overflow_regression` came from.
        let base = gdf_writer::write(&spec_2a(v1, 4, 2, 2, eval)).unwrap();
        let bytes = mutate(&base, &m);
        let labels = mat5_writer::write(&[("classlabel", MatValue::U8 { dims: [2, 1], data: vec![1, 2] })], false);
        let session = if eval { Session::Evaluation } else { Session::Training };
        for window in [bci2a::DEFAULT_WINDOW, Window { offset_s: -1.5, length_s: 1.0 }] {
            if let Ok(t) = bci2a::from_bytes(&bytes, Some(&labels), session, window, src()) {
                assert_well_formed(&t);
            }
        }
    }

    #[test]
    fn edf_and_eegmmidb_never_panic(m in prop_oneof![mutation(), header_flips(1024)], ff in any::<bool>()) {
        let base = edf_run(16, 6, &[(0.0, "T0"), (1.0, "T1"), (2.5, "T2")]);
        let bytes = mutate(&base, &m);
        let _ = edf::parse(&bytes, src());
        if let Ok(f) = edf::parse(&bytes, src()) {
            for s in 0..f.signals.len().min(64) {
                let _ = f.physical(s, f.n_samples(s).saturating_sub(1));
                let _ = f.physical(s, f.n_samples(s));
            }
        }
        for offset_s in [0.0, 0.5, -0.5] {
            let opts = eegmmidb::Options { window: Window { offset_s, length_s: 1.0 }, channels: None };
            if let Ok(t) = eegmmidb::run_from_bytes(&bytes, ff, &opts, src()) {
                assert_well_formed(&t);
            }
        }
    }

    #[test]
    fn arbitrary_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..2048)) {
        let _ = kaya::from_bytes(&bytes, src());
        let _ = gdf::parse(&bytes, src());
        let _ = edf::parse(&bytes, src());
    }
}

#[test]
fn bci2a_origins_count_the_run_markers_up_to_each_cue() {
    let dir = tempfile::tempdir().unwrap();
    let mut spec = spec_2a(false, 50, 5, 4, false);
    // A second run starts with trial 2 (at 50 * (1 + 16) samples).
    spec.events.push(WEvent {
        pos: 850,
        typ: bci2a::EV_NEW_RUN,
        chn: 0,
        dur: 1,
    });
    let f = dir.path().join("A01T.gdf");
    std::fs::write(&f, gdf_writer::write(&spec).unwrap()).unwrap();
    let (t, o) =
        bci2a::read_subject_with_origins(&f, Session::Training, bci2a::DEFAULT_WINDOW).unwrap();
    assert_eq!(o.len(), t.n_trials());
    assert_eq!(o.iter().map(|o| o.run).collect::<Vec<_>>(), [1, 1, 2, 2]);
    for (trial, o) in o.iter().enumerate() {
        let cue = 50 * (1 + 8 * trial as i64) + 100;
        assert_eq!(o.onset_sample, cue);
        assert_eq!(o.onset_s, cue as f64 / 50.0);
    }
    // No run marker at all: the file is one run.
    spec.events.retain(|e| e.typ != bci2a::EV_NEW_RUN);
    std::fs::write(&f, gdf_writer::write(&spec).unwrap()).unwrap();
    let (_, o) =
        bci2a::read_subject_with_origins(&f, Session::Training, bci2a::DEFAULT_WINDOW).unwrap();
    assert!(o.iter().all(|o| o.run == 1), "{o:?}");
}

#[test]
fn eegmmidb_origins_are_the_run_files_and_their_annotations() {
    let dir = tempfile::tempdir().unwrap();
    for (run, _) in eegmmidb::RUNS {
        let bytes = edf_run(16, 8, &[(0.0, "T0"), (1.0, "T1"), (2.5, "T2"), (6.0, "T1")]);
        std::fs::write(dir.path().join(format!("S009R{run:02}.edf")), bytes).unwrap();
    }
    let opts = eegmmidb::Options {
        window: Window {
            offset_s: 0.0,
            length_s: 1.0,
        },
        channels: None,
    };
    let (t, o) = eegmmidb::read_subject_with_origins(dir.path(), &opts).unwrap();
    assert_eq!(t.n_trials(), 18);
    assert_eq!(o.len(), 18);
    for (k, (run, _)) in eegmmidb::RUNS.iter().enumerate() {
        let of_run = &o[3 * k..3 * k + 3];
        assert!(
            of_run.iter().all(|o| o.run == u32::from(*run)),
            "{of_run:?}"
        );
        let onsets: Vec<(i64, f64)> = of_run.iter().map(|o| (o.onset_sample, o.onset_s)).collect();
        assert_eq!(onsets, [(16, 1.0), (40, 2.5), (96, 6.0)]);
    }
    assert_eq!(t, eegmmidb::read_subject_with(dir.path(), &opts).unwrap());
}

#[test]
fn kaya_origins_are_one_run_and_the_marker_changes() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("s.mat");
    std::fs::write(&f, kaya_file(&kaya_markers(), 10.0, false, &KAYA_NAMES)).unwrap();
    let (t, o) = kaya::read_file_with_origins(&f).unwrap();
    assert_eq!(t, kaya::read_file(&f).unwrap());
    let got: Vec<(u32, i64, f64)> = o
        .iter()
        .map(|o| (o.run, o.onset_sample, o.onset_s))
        .collect();
    assert_eq!(got, [(1, 2, 0.2), (1, 12, 1.2), (1, 30, 3.0), (1, 60, 6.0)]);
}

// ---------------------------------------------------------------- messages name the field

#[test]
fn eegmmidb_a_flipped_channel_label_is_named() {
    // Six runs of one subject; run 8's second channel is labelled C4 instead of C3.
    let dir = tempfile::tempdir().unwrap();
    for run in [4, 6, 8, 10, 12, 14] {
        let mut bytes = edf_run(16, 8, &[(0.0, "T0"), (1.0, "T1"), (2.5, "T2")]);
        if run == 8 {
            bytes[256 + 16..256 + 20].copy_from_slice(b"C4..");
        }
        std::fs::write(dir.path().join(format!("S001R{run:02}.edf")), bytes).unwrap();
    }
    let e = eegmmidb::read_subject(dir.path()).unwrap_err();
    assert!(matches!(e, IoError::Inconsistent { .. }), "{e}");
    let m = e.to_string();
    assert!(
        m.contains("S001R08.edf")
            && m.contains("channel 2 is labelled \"C4\", the earlier runs' channel 2 \"C3\""),
        "{m}"
    );
    assert!(!m.contains("channels/rate"), "{m}");
    // The same six runs unflipped read.
    std::fs::write(
        dir.path().join("S001R08.edf"),
        edf_run(16, 8, &[(0.0, "T0"), (1.0, "T1"), (2.5, "T2")]),
    )
    .unwrap();
    assert!(eegmmidb::read_subject(dir.path()).is_ok());
}

#[test]
fn edf_a_corrupt_samples_per_record_is_named_not_called_truncated() {
    // Signal 2's samples per record (16, like every other signal) edited to 99 (records then
    // claim more than the file holds) or 8 (less): the field is named, not "download it again".
    let bytes = edf_run(16, 6, &[(0.0, "T0"), (1.0, "T1")]);
    let ns = 4;
    let at = 256 + 216 * ns + 8;
    for (value, shown) in [(b"99      ", "99"), (b"8       ", "8")] {
        let mut b = bytes.clone();
        b[at..at + 8].copy_from_slice(value);
        let e = edf::parse(&b, src()).unwrap_err();
        let m = e.to_string();
        assert!(matches!(e, IoError::Format { .. }), "{m}");
        assert!(
            m.contains(&format!(
                "signal 2 (C3..) samples per record is {shown}, every other signal's 16"
            )) && m.contains("samples-per-record field is corrupt"),
            "{m}"
        );
        assert!(!m.contains("download it again"), "{m}");
    }
    // A file really cut short (a whole record missing) is still truncated.
    let cut = &bytes[..bytes.len() - 16 * 2 * 3];
    assert!(matches!(
        edf::parse(cut, src()),
        Err(IoError::Truncated { .. })
    ));
}

#[test]
fn gdf_a_corrupt_samples_per_record_is_named_not_called_truncated() {
    // Channel 3's samples per record (1, like every other channel) edited to 7 (the records
    // then overrun the file) or 0 (they end inside the data, where no event table starts).
    for v1 in [false, true] {
        let bytes = gdf_writer::write(&spec_2a(v1, 50, 1, 2, false)).unwrap();
        let at = 256 + 216 * 25 + 4 * 2;
        for value in [7u32, 0] {
            let mut b = bytes.clone();
            b[at..at + 4].copy_from_slice(&value.to_le_bytes());
            let e = gdf::parse(&b, src()).unwrap_err();
            let m = e.to_string();
            assert!(matches!(e, IoError::Format { .. }), "v1 {v1}, {value}: {m}");
            assert!(
                m.contains(&format!(
                    "channel 3 (EEG-1) samples per record is {value}, every other channel's 1"
                )) && m.contains("samples-per-record field is corrupt"),
                "v1 {v1}: {m}"
            );
            assert!(!m.contains("download it again"), "{m}");
        }
        // Cut short, it is still truncated.
        let e = gdf::parse(&bytes[..bytes.len() / 2], src()).unwrap_err();
        assert!(matches!(e, IoError::Truncated { .. }), "{e}");
    }
}
