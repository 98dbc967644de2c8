//! Writes the fuzz seed corpus: small valid files of every format, made by the project's test
//! writers. `cargo run --manifest-path fuzz/Cargo.toml --example make_seeds -- fuzz`
use copilot_human::io::edf::Annotation;
use copilot_human::io::edf_writer::{self, EdfSignal};
use copilot_human::io::gdf_writer::{self, GdfSpec, Samples, WChannel, WEvent};
use copilot_human::io::mat5_writer::{self, MatValue};
use copilot_human::Trials;
use std::path::Path;

fn gdf(v1: bool, eval: bool) -> Vec<u8> {
    let fs = 4u32;
    let len = 4 * 20;
    let channels = (0..25)
        .map(|c| WChannel {
            label: if c < 22 {
                format!("EEG-{c}")
            } else {
                format!("EOG-{c}")
            },
            unit: "uV".into(),
            phys_min: -100.0,
            phys_max: 100.0,
            dig_min: -32768.0,
            dig_max: 32767.0,
            samples: Samples::I16((0..len).map(|s| (c * 31 + s * 17) as i16).collect()),
        })
        .collect();
    let mut events = vec![WEvent {
        pos: 0,
        typ: 32766,
        chn: 0,
        dur: 1,
    }];
    for t in 0..2u32 {
        events.push(WEvent {
            pos: 4 + 32 * t,
            typ: 768,
            chn: 0,
            dur: 8,
        });
        let typ = if eval { 783 } else { 769 + t as u16 };
        events.push(WEvent {
            pos: 12 + 32 * t,
            typ,
            chn: 0,
            dur: 5,
        });
    }
    events.push(WEvent {
        pos: 36,
        typ: 1023,
        chn: 0,
        dur: 8,
    });
    gdf_writer::write(&GdfSpec {
        v1,
        fs,
        spr: 2,
        channels,
        events,
    })
    .unwrap_or_default()
}

fn kaya(compress: bool) -> Vec<u8> {
    let names = [
        "Fp1", "Fp2", "F3", "F4", "C3", "C4", "P3", "P4", "O1", "O2", "A1", "A2", "F7", "F8", "T3",
        "T4", "T5", "T6", "Fz", "Cz", "Pz", "X5",
    ];
    let ns = 30;
    let mut marker = vec![0u8; ns];
    marker[2..7].iter_mut().for_each(|m| *m = 1);
    marker[12..17].iter_mut().for_each(|m| *m = 6);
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
                data: vec![5.0],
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
                data: (0..ns * 22).map(|i| i as f64).collect(),
            },
        ),
        (
            "chnames".into(),
            MatValue::Cell(names.iter().map(|n| MatValue::Str(n.to_string())).collect()),
        ),
    ]);
    mat5_writer::write(&[("o", o)], compress)
}

fn edf() -> Vec<u8> {
    let signals: Vec<EdfSignal> = ["C3..", "Cz.."]
        .iter()
        .enumerate()
        .map(|(c, l)| EdfSignal {
            label: l.to_string(),
            unit: "uV".into(),
            phys_min: -8092.0,
            phys_max: 8092.0,
            dig_min: -8092,
            dig_max: 8092,
            samples: (0..8 * 4).map(|s| (c * 100 + s) as i16).collect(),
        })
        .collect();
    let ann = [(0.0, "T0"), (1.0, "T1"), (2.0, "T2")].map(|(onset, t)| Annotation {
        onset,
        duration: Some(1.0),
        text: t.into(),
    });
    edf_writer::write(8, &signals, &ann)
}

fn write(dir: &Path, name: &str, bytes: &[u8]) {
    std::fs::create_dir_all(dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    std::fs::write(dir.join(name), bytes).unwrap_or_else(|e| panic!("{name}: {e}"));
}

fn main() {
    let root = std::env::args().nth(1).unwrap_or_else(|| "fuzz".into());
    let root = Path::new(&root);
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
    write(&root.join("seeds"), "classlabel.mat", &labels);
    let c = root.join("corpus");
    write(&c.join("gdf"), "v2_train.gdf", &gdf(false, false));
    write(&c.join("gdf"), "v1_eval.gdf", &gdf(true, true));
    write(&c.join("mat_kaya"), "kaya.mat", &kaya(false));
    write(&c.join("mat_kaya"), "kaya_z.mat", &kaya(true));
    write(&c.join("mat_kaya"), "classlabel.mat", &labels);
    write(&c.join("edf"), "run.edf", &edf());
    let t = Trials {
        fs: 5.0,
        channels: vec!["C3".into(), "C4".into()],
        n_samples: 3,
        data: vec![0.5; 12],
        labels: vec![0, 3],
    };
    let art = copilot_shared::artifact::encode(*b"TRLS", 1, &t).unwrap_or_default();
    write(&c.join("artifact"), "trials.bin", &art);
}
