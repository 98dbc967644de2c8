//! Writes the fuzz seed corpus: small valid files of every format, made by the project's test
//! writers. `cargo run --manifest-path fuzz/Cargo.toml --example make_seeds -- fuzz`
use copilot_core::{decide, Metrics, Scheme, StepInputs, StepRecord, TreeConfig};
use copilot_decoder::Trials;
use copilot_eeg_files::edf::Annotation;
use copilot_eeg_files::edf_writer::{self, EdfSignal};
use copilot_eeg_files::gdf_writer::{self, GdfSpec, Samples, WChannel, WEvent};
use copilot_eeg_files::mat5_writer::{self, MatValue};
use copilot_protocol::agent::{BlockerOutput, HumanOutput, MachineOutput};
use copilot_protocol::frames::Role;
use copilot_protocol::geometry::Move;
use copilot_runfile::recorder::{
    ClockAnchor, EventKind, Recorder, RunEvent, RunHeader, RunMode, RunSummary, StepRow, StepTimes,
};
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
    edf_with(&[(0.0, "T0"), (1.0, "T1"), (2.0, "T2")])
}

fn edf_with(annotations: &[(f64, &str)]) -> Vec<u8> {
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
    let ann: Vec<Annotation> = annotations
        .iter()
        .map(|&(onset, t)| Annotation {
            onset,
            duration: Some(1.0),
            text: t.into(),
        })
        .collect();
    let mut bytes = edf_writer::write(8, &signals, &ann);
    // The writer signs every onset "+": a negative one comes out "+-0.5", which EDF+ spells
    // "-0.5" (here "-00.5", the same length).
    while let Some(i) = bytes.windows(2).position(|w| w == b"+-") {
        bytes[i..i + 2].copy_from_slice(b"-0");
    }
    bytes
}

/// A run file written by the recorder: `steps` steps of the grid (the human answering every
/// other step, the blocker missing its deadline every fifth), events, and, when `finish`, the
/// summary (else the file is left as an unfinished run's `.partial`).
fn run_file(dir: &Path, mode: RunMode, steps: u64, finish: bool) -> Vec<u8> {
    use copilot_env::{EnvConfig, EnvVariant, GridEnv, OraclePolicy};
    let env_cfg = EnvConfig::new(EnvVariant::Visible);
    let header = RunHeader {
        run: "seed".into(),
        scheme: Scheme::CoNb,
        env: env_cfg.clone(),
        steps,
        seed: 3,
        subject: 1,
        tree: TreeConfig::default(),
        mode,
        wait: "event".into(),
        commands: vec![("env".into(), vec!["copilot-env".into(), "--seed".into()])],
        started_unix_ms: 1_700_000_000_000,
        provenance: Default::default(),
        clock: ClockAnchor {
            monotonic_ns: 5_000,
            unix_ns: 1_700_000_000_000_000_000,
            uncertainty_ns: 20,
        },
    };
    let path = dir.join("seed.run");
    let Ok(mut rec) = Recorder::create(&path, header) else {
        return Vec::new();
    };
    let Ok(mut env) = GridEnv::new(env_cfg, 3) else {
        return Vec::new();
    };
    let mut metrics = Metrics::default();
    for step in 0..steps {
        let state = env.full_state();
        let oracle = OraclePolicy::decide(&state.obs);
        let human = (step % 2 == 0).then_some(HumanOutput {
            a_fc: oracle,
            a_bp: Move::Up,
            p_fc: [0.7, 0.1, 0.1, 0.1],
            p_bp: [0.25; 4],
            gives_input: state.invisible.is_some(),
            intent: oracle,
        });
        let blocker = (step % 5 != 4).then(BlockerOutput::none);
        let inputs = StepInputs {
            human,
            td3: Some(MachineOutput {
                action: oracle,
                proto: [0.1, 0.2, 0.3, 0.4],
            }),
            blocker,
        };
        let decision = decide(Scheme::CoNb, &TreeConfig::default(), &inputs);
        let info = env.step_action(decision.executed);
        metrics.add(&decision, &info);
        let t = 1_000_000 * (step + 1);
        let row = StepRow {
            record: StepRecord {
                step,
                state,
                inputs,
                decision,
                info,
            },
            times: StepTimes {
                state_sent: t,
                state_in: t + 10,
                agent_recv: [t + 20; 3],
                agent_sent: [t + 500; 3],
                agent_input_sent: [t; 3],
                agent_in: [t + 510; 3],
                decide_ns: 300,
                action_sent: t + 900,
                env_recv: t + 910,
                next_state_sent: t + 990,
                scheduled: if matches!(mode, RunMode::Lockstep) {
                    0
                } else {
                    t
                },
                human_source_ns: 0,
            },
            missed: if blocker.is_none() { 0b100 } else { 0 },
            malformed: 0,
        };
        if rec.step(row).is_err() {
            return Vec::new();
        }
        if blocker.is_none() {
            let _ = rec.event(RunEvent {
                t_ns: t + 2_000,
                step,
                role: Some(Role::Blocker),
                kind: EventKind::DeadlineMiss,
                detail: "no answer within 1 ms".into(),
            });
        }
    }
    let _ = rec.event(RunEvent {
        t_ns: 1_000_000 * (steps + 1),
        step: steps,
        role: None,
        kind: EventKind::Finished,
        detail: String::new(),
    });
    let out = if finish {
        rec.finish(RunSummary {
            steps_run: steps,
            metrics,
            misses: [0, 0, steps / 5],
            malformed: [0; 3],
            late: [0; 3],
            interrupted: false,
            degraded_steps: steps / 5,
            lost_steps: 0,
            duplicated_steps: 0,
            restarts: [0; 4],
            clock_end: Default::default(),
        })
    } else {
        rec.abandon()
    };
    let bytes = out
        .ok()
        .and_then(|p| std::fs::read(&p).ok())
        .unwrap_or_default();
    let _ = std::fs::remove_file(dir.join("seed.run"));
    let _ = std::fs::remove_file(dir.join("seed.run.partial"));
    bytes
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
    write(&c.join("eegmmidb"), "run.edf", &edf());
    write(
        &c.join("eegmmidb"),
        "run_negative_onset.edf",
        &edf_with(&[(-0.5, "T1"), (2.0, "T2")]),
    );
    let t = Trials {
        fs: 5.0,
        channels: vec!["C3".into(), "C4".into()],
        n_samples: 3,
        data: vec![0.5; 12],
        labels: vec![0, 3],
    };
    let art = copilot_protocol::artifact::encode(*b"TRLS", 1, &t).unwrap_or_default();
    write(&c.join("artifact"), "trials.bin", &art);
    let tmp = root.join("target").join("make_seeds");
    let _ = std::fs::create_dir_all(&tmp);
    let r = c.join("runfile");
    write(
        &r,
        "lockstep.run",
        &run_file(&tmp, RunMode::Lockstep, 40, true),
    );
    let paced = RunMode::Paced {
        rate_hz: 1000.0,
        deadlines_ns: [800_000; 3],
    };
    write(&r, "paced_partial.run", &run_file(&tmp, paced, 12, false));
    check_seeds(&c);
}

/// The new targets' seeds must be valid inputs, or the fuzzer starts from rejections.
fn check_seeds(corpus: &Path) {
    use copilot_eeg_files::eegmmidb;
    use copilot_runfile::recorder;
    let read = |t: &str, n: &str| {
        std::fs::read(corpus.join(t).join(n)).unwrap_or_else(|e| panic!("{t}/{n}: {e}"))
    };
    for n in ["run.edf", "run_negative_onset.edf"] {
        let opts = eegmmidb::Options {
            window: copilot_eeg_files::Window {
                offset_s: 0.0,
                length_s: 1.0,
            },
            channels: None,
        };
        let t = eegmmidb::run_from_bytes(&read("eegmmidb", n), false, &opts, Path::new(n))
            .unwrap_or_else(|e| panic!("eegmmidb seed {n}: {e}"));
        assert!(t.n_trials() > 0, "eegmmidb seed {n}: no trials");
    }
    for (n, finished) in [("lockstep.run", true), ("paced_partial.run", false)] {
        let f = recorder::read_all_from_bytes(read("runfile", n), Path::new(n))
            .unwrap_or_else(|e| panic!("runfile seed {n}: {e}"));
        assert!(
            !f.steps.is_empty() && f.damaged.is_none() && f.summary.is_some() == finished,
            "runfile seed {n}: {} steps, damaged {:?}, summary {:?}",
            f.steps.len(),
            f.damaged,
            f.summary.is_some()
        );
    }
}
