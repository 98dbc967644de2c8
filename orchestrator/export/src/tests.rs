use super::*;
use copilot_core::decision_tree::{decide, StepInputs, TreeConfig};
use copilot_core::evaluator::StepRecord;
use copilot_core::metrics::Metrics;
use copilot_core::scheme::Scheme;
use copilot_env::{EnvConfig, EnvVariant, GridEnv};
use copilot_protocol::agent::{BlockerOutput, HumanOutput, MachineOutput};
use copilot_protocol::frames::Role;
use copilot_protocol::geometry::Move;
use copilot_protocol::validate::Reason;
use copilot_runfile::recorder::{
    read_all, ClockAnchor, EventKind, Recorder, RunEvent, RunHeader, RunMode, RunSummary, StepRow,
    StepTimes,
};

fn header() -> RunHeader {
    RunHeader {
        run: "export-unit".into(),
        scheme: Scheme::CoFb,
        env: EnvConfig::new(EnvVariant::Invisible),
        steps: 300,
        seed: 4,
        subject: 1,
        tree: TreeConfig::default(),
        mode: RunMode::Paced {
            rate_hz: 100.0,
            deadlines_ns: [1, 2, 3],
        },
        wait: "event".into(),
        commands: vec![("env".into(), vec!["copilot-env".into(), "--seed".into()])],
        started_unix_ms: 17,
        provenance: Default::default(),
        clock: ClockAnchor {
            monotonic_ns: 1_000,
            unix_ns: 1_700_000_000_000_000_000,
            uncertainty_ns: 25,
        },
    }
}

/// Rows with every shape a step can take: each agent present or missing, invisible targets,
/// holds, vetoes, deadline bits, the online human's source time.
fn rows(n: u64) -> Vec<StepRow> {
    let mut env = GridEnv::new(EnvConfig::new(EnvVariant::Invisible), 9).unwrap();
    (0..n)
        .map(|step| {
            let state = env.full_state();
            let m = Move::ALL[(step % 4) as usize];
            let p = [0.1, 0.2, 0.3, 0.4];
            let inputs = StepInputs {
                human: (step % 5 != 1).then_some(HumanOutput {
                    a_fc: m,
                    a_bp: Move::ALL[(step % 3) as usize],
                    p_fc: p,
                    p_bp: [0.25, 0.25, 0.125, 0.375],
                    gives_input: step % 2 == 0,
                    intent: Move::Down,
                }),
                td3: (step % 7 != 2).then_some(MachineOutput {
                    action: copilot_env::OraclePolicy::decide(&state.obs),
                    proto: [-0.5, 1.0 / 3.0, 1e-7, 12345.678],
                }),
                blocker: (step % 11 != 3)
                    .then(|| BlockerOutput::from_risk([0.9, 0.01, 0.5, 1.0 / 7.0], 0.5)),
            };
            let decision = decide(Scheme::CoFb, &TreeConfig::default(), &inputs);
            let info = env.step_action(decision.executed);
            let t = 1_000_000_000_000 + step * 1_000_000;
            StepRow {
                record: StepRecord {
                    step,
                    state,
                    inputs,
                    decision,
                    info,
                },
                times: StepTimes {
                    state_sent: t,
                    state_in: t + 1,
                    agent_recv: [t + 2, t + 3, t + 4],
                    agent_sent: [t + 5, t + 6, 0],
                    agent_input_sent: [t, t, t + 1],
                    agent_in: [t + 7, t + 8, t + 9],
                    decide_ns: 321,
                    action_sent: t + 10,
                    env_recv: t + 11,
                    next_state_sent: t + 12,
                    scheduled: t - 3,
                    human_source_ns: step % 3,
                },
                missed: (step % 8) as u8,
                malformed: (step % 3 == 0) as u8 * 4,
            }
        })
        .collect()
}

fn events() -> Vec<RunEvent> {
    let kinds = [
        EventKind::Started,
        EventKind::Malformed {
            reason: Reason::StaleTimestamp,
        },
        EventKind::Fallback {
            missing: 5,
            halted: true,
            unguarded: false,
        },
        EventKind::EnvResumed { same: true },
        EventKind::Reanchored { late_ns: 812_000 },
        EventKind::Skipped {
            late_ns: 2_500_000,
            periods: 3,
        },
        EventKind::Finished,
        EventKind::Rejected {
            reason: Reason::WrongRun,
            sender: 4242,
            frames: 3,
        },
    ];
    kinds
        .into_iter()
        .enumerate()
        .map(|(i, kind)| RunEvent {
            t_ns: 1_000_000_000_000 + i as u64,
            step: i as u64 * 10,
            role: [
                None,
                Some(Role::Td3),
                Some(Role::Blocker),
                Some(Role::Env),
                None,
                None,
                None,
                None,
                Some(Role::Td3),
            ][i],
            kind,
            detail: [
                "",
                "pid 12, \"quoted\"",
                "line\nbreak",
                "a,b",
                "step 4 released 812 us late",
                "3 periods",
                "done",
                "wrong-run: 3 frame(s)",
            ][i]
                .into(),
        })
        .collect()
}

fn summary() -> RunSummary {
    RunSummary {
        steps_run: 300,
        metrics: Metrics::default(),
        misses: [1, 2, 3],
        malformed: [0; 3],
        late: [0; 3],
        interrupted: false,
        degraded_steps: 4,
        lost_steps: 0,
        duplicated_steps: 0,
        restarts: [0, 0, 1, 0],
        clock_end: Default::default(),
    }
}

fn record(dir: &Path, n: u64) -> PathBuf {
    let mut rec = Recorder::create(&dir.join("r.run"), header()).unwrap();
    for r in rows(n) {
        rec.step(r).unwrap();
    }
    for e in events() {
        rec.event(e).unwrap();
    }
    rec.finish(summary()).unwrap()
}

fn ext(f: Format) -> &'static str {
    f.name()
}

#[test]
fn every_format_round_trips_every_field_of_every_step_and_event() {
    let dir = tempfile::tempdir().unwrap();
    let run = record(dir.path(), 300);
    let file = read_all(&run).unwrap();
    for f in Format::ALL {
        let out = dir.path().join(format!("x.{}", ext(f)));
        let e = export(&run, f, &out, false).unwrap();
        assert_eq!((e.steps, e.events), (300, 8));
        assert_eq!(e.files, files_of(&out, f));
        for p in &e.files {
            assert!(p.exists() && !write::partial_of(p).exists(), "{f:?} {p:?}");
        }
        let t = read(&out, f).unwrap();
        let steps: Vec<StepRow> = t.steps.iter().flat_map(|b| step_rows(b).unwrap()).collect();
        let evs: Vec<RunEvent> = t
            .events
            .iter()
            .flat_map(|b| run_events(b).unwrap())
            .collect();
        assert_eq!(steps, file.steps, "{f:?}");
        assert_eq!(evs, file.events, "{f:?}");
        if f != Format::Csv {
            assert_eq!(
                t.header,
                Some(copilot_runfile::view::header_json(&file.header))
            );
            assert_eq!(
                t.summary,
                Some(
                    file.summary
                        .as_ref()
                        .map_or(serde_json::Value::Null, copilot_runfile::view::summary_json)
                )
            );
        }
    }
}

#[test]
fn parquet_spans_several_row_groups_and_keeps_the_order() {
    let dir = tempfile::tempdir().unwrap();
    let n = BATCH_ROWS as u64 + 10;
    let run = record(dir.path(), n);
    let out = dir.path().join("big.parquet");
    assert_eq!(export(&run, Format::Parquet, &out, false).unwrap().steps, n);
    let t = read(&out, Format::Parquet).unwrap();
    let steps: Vec<u64> = t
        .steps
        .iter()
        .flat_map(|b| step_rows(b).unwrap())
        .map(|r| r.record.step)
        .collect();
    assert_eq!(steps, (0..n).collect::<Vec<_>>());
}

#[test]
fn every_getter_returns_its_columns_type_and_names_are_unique() {
    let cols = schema::step_columns(0);
    let r = rows(3);
    for c in &cols {
        for row in &r {
            let v = c.get(row);
            assert_eq!(v.ty(), c.ty, "{}", c.name);
            assert!(c.nullable || !v.is_null(), "{}", c.name);
        }
    }
    let names: std::collections::BTreeSet<_> = cols.iter().map(|c| &c.name).collect();
    assert_eq!(names.len(), cols.len());
    let ev = schema::event_columns(0);
    for c in &ev {
        for e in &events() {
            assert_eq!(c.get(e).ty(), c.ty, "{}", c.name);
        }
    }
}

#[test]
fn the_schema_is_documented_in_design_md() {
    let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/DESIGN.md"))
        .unwrap();
    let section = doc
        .split("\n## Exported runs")
        .nth(1)
        .expect("docs/DESIGN.md has a section \"Exported runs\"");
    let section = section.split("\n## ").next().unwrap_or(section);
    let cols: Vec<(String, schema::Ty)> = schema::step_columns(0)
        .iter()
        .map(|c| (c.name.clone(), c.ty))
        .chain(
            schema::event_columns(0)
                .iter()
                .map(|c| (c.name.clone(), c.ty)),
        )
        .collect();
    for (name, ty) in cols {
        // Per-move and per-agent families are documented as one row with a placeholder.
        let generic = name
            .replace("_left", "_{move}")
            .replace("_right", "_{move}")
            .replace("_up", "_{move}")
            .replace("_down", "_{move}");
        let generic2 = ["human", "td3", "blocker"]
            .iter()
            .fold(name.clone(), |n, a| {
                n.replace(&format!("t_{a}_"), "t_{agent}_")
            });
        let found = [name.clone(), generic, generic2]
            .iter()
            .any(|n| section.contains(&format!("| `{n}` | {} |", ty.name())));
        assert!(
            found,
            "column {name} ({}) is not in the schema table",
            ty.name()
        );
    }
}

#[test]
fn a_damaged_run_is_refused_unless_allowed_and_nothing_is_left_behind() {
    let dir = tempfile::tempdir().unwrap();
    let run = record(dir.path(), 3000);
    let bytes = std::fs::read(&run).unwrap();
    let cut = dir.path().join("cut.run");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let out = dir.path().join("d.csv");
    let err = export(&cut, Format::Csv, &out, false)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("damaged after") && err.contains("--allow-damaged"),
        "{err}"
    );
    assert!(!out.exists() && !write::partial_of(&out).exists());
    let e = export(&cut, Format::Csv, &out, true).unwrap();
    assert!(
        e.damaged.is_some() && e.steps > 0 && e.steps < 3000,
        "{e:?}"
    );
    assert!(e.partial_run);
}

#[test]
fn a_run_with_checksum_valid_nonsense_is_damaged_and_refused() {
    // The recorder writes what it is given: a posterior of 1.5 at step 1500 makes a file whose
    // every checksum is right. The reader's validation stops there; export refuses the file.
    let dir = tempfile::tempdir().unwrap();
    let mut rec = Recorder::create(&dir.path().join("n.run"), header()).unwrap();
    for mut r in rows(3000) {
        if r.record.step == 1500 {
            r.record.inputs.human = r.record.inputs.human.map(|mut h| {
                h.p_fc = [1.5, 0.0, 0.0, 0.0];
                h
            });
            assert!(r.record.inputs.human.is_some());
        }
        rec.step(r).unwrap();
    }
    let run = rec.finish(summary()).unwrap();
    let out = dir.path().join("n.csv");
    let err = export(&run, Format::Csv, &out, false)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("damaged after 1500 complete steps")
            && err.contains("invalid entry: step 1500: inputs.human")
            && err.contains("p_fc [1.5, 0.0, 0.0, 0.0]")
            && err.contains("--allow-damaged"),
        "{err}"
    );
    assert!(!out.exists() && !write::partial_of(&out).exists());
    let e = export(&run, Format::Csv, &out, true).unwrap();
    assert_eq!(e.steps, 1500);
    assert!(e.damaged.is_some());
}

#[test]
fn bad_inputs_and_outputs_say_what_and_how_to_fix() {
    let dir = tempfile::tempdir().unwrap();
    let missing = export(
        &dir.path().join("nope.run"),
        Format::Csv,
        &dir.path().join("o.csv"),
        false,
    )
    .unwrap_err()
    .to_string();
    assert!(
        missing.contains("nope.run") && missing.contains("copilot runs"),
        "{missing}"
    );
    let junk = dir.path().join("junk.run");
    std::fs::write(&junk, b"not a run file at all").unwrap();
    let e = export(&junk, Format::Csv, &dir.path().join("o.csv"), false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("not a copilot run file"), "{e}");
    let run = record(dir.path(), 5);
    let e = export(
        &run,
        Format::Csv,
        &dir.path().join("no/such/dir/o.csv"),
        false,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("does not exist") && e.contains("--out"), "{e}");
    let e = export(&run, Format::Parquet, dir.path(), false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("is a folder"), "{e}");
    let ro = dir.path().join("ro.jsonl");
    std::fs::write(&ro, "old").unwrap();
    let mut perm = std::fs::metadata(&ro).unwrap().permissions();
    perm.set_readonly(true);
    std::fs::set_permissions(&ro, perm).unwrap();
    let e = export(&run, Format::Jsonl, &ro, false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("read-only"), "{e}");
    assert_eq!(std::fs::read_to_string(&ro).unwrap(), "old");
    let e = export(&run, Format::Jsonl, &run, false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("overwrite the run file"), "{e}");
}

#[test]
fn events_files_sit_beside_the_steps_file() {
    assert_eq!(
        events_path(Path::new("a/run.parquet"), Format::Parquet),
        Path::new("a/run.events.parquet")
    );
    assert_eq!(
        events_path(Path::new("run"), Format::Csv),
        Path::new("run.events")
    );
    assert_eq!(
        events_path(Path::new("r.jsonl"), Format::Jsonl),
        Path::new("r.jsonl")
    );
    assert_eq!(
        Format::from_path(Path::new("x.PARQUET")),
        Some(Format::Parquet)
    );
    assert_eq!(Format::from_path(Path::new("x.txt")), None);
}
