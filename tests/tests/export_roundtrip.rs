//! `copilot export` through the real binaries: a short recorded run exported to Parquet, CSV and
//! JSON Lines reads back equal to the run file, every field of every step and event (Parquet
//! through the parquet crate's Arrow reader); `scripts/examples/analyse_run.py` reads all three
//! with pandas and finds the same rows; absent times are null, and pandas, polars and DuckDB
//! subtract them alike; bad inputs and outputs fail with what to do.
//!
//! The Python part needs the pinned virtual environment (scripts/test.sh creates it at
//! ${COPILOT_VENV:-$HOME/.cache/copilot/venv}); COPILOT_SKIP_PY=1 skips it.

use crate::common;

use copilot_export::{run_events, step_rows, Format};
use copilot_runfile::recorder::read_all;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use std::path::{Path, PathBuf};
use std::process::Output;

const STEPS: u64 = 300;

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn record(dir: &Path) -> PathBuf {
    let path = dir.join("r.run");
    let out = common::copilot()
        .args(["run", "--agents", "stand-in", "--scheme", "co-fb"])
        .args(["--steps", &STEPS.to_string()])
        .args(["--run", &common::run_name("export")])
        .arg("--record")
        .arg(&path)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    path
}

fn export(args: &[&str]) -> Output {
    common::copilot().arg("export").args(args).output().unwrap()
}

fn parquet_batches(path: &Path) -> (Vec<arrow_array::RecordBatch>, Option<String>) {
    let f = std::fs::File::open(path).unwrap();
    let b = ParquetRecordBatchReaderBuilder::try_new(f).unwrap();
    let header = b
        .metadata()
        .file_metadata()
        .key_value_metadata()
        .and_then(|kv| kv.iter().find(|k| k.key == "copilot.header"))
        .and_then(|k| k.value.clone());
    let batches = b.build().unwrap().collect::<Result<Vec<_>, _>>().unwrap();
    (batches, header)
}

#[test]
fn an_export_in_every_format_equals_the_run_file_and_pandas_reads_them_all() {
    let dir = tempfile::tempdir().unwrap();
    let run = record(dir.path());
    let file = read_all(&run).unwrap();
    assert_eq!(file.steps.len() as u64, STEPS);
    assert!(file.damaged.is_none() && file.summary.is_some());
    assert!(!file.events.is_empty());
    let ds = |p: &Path| p.display().to_string();

    let mut outs = Vec::new();
    for f in Format::ALL {
        let out = dir.path().join(format!("run.{}", f.name()));
        let json = dir.path().join(format!("{}.json", f.name()));
        let o = export(&[
            &ds(&run),
            "--format",
            f.name(),
            "--out",
            &ds(&out),
            "--json",
            &ds(&json),
        ]);
        let stdout = text(&o.stdout);
        assert!(o.status.success(), "{f:?}: {}", text(&o.stderr));
        assert!(
            stdout.contains(&format!("{STEPS} steps, {} events", file.events.len())),
            "{stdout}"
        );
        assert!(stdout.contains(&ds(&out)), "{stdout}");
        let j: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        assert_eq!(j["steps"], STEPS);
        assert_eq!(j["events"], file.events.len() as u64);
        assert_eq!(j["format"], f.name());
        assert_eq!(
            j["files"].as_array().map(Vec::len),
            Some(if f == Format::Jsonl { 1 } else { 2 })
        );
        outs.push((f, out));
    }

    // Parquet, read with the parquet crate's Arrow reader: every field of every row.
    let pq = dir.path().join("run.parquet");
    let (steps, header) = parquet_batches(&pq);
    let rows: Vec<_> = steps.iter().flat_map(|b| step_rows(b).unwrap()).collect();
    assert_eq!(rows, file.steps);
    let header: serde_json::Value = serde_json::from_str(&header.expect("copilot.header")).unwrap();
    assert_eq!(header, copilot_runfile::view::header_json(&file.header));
    let (events, _) = parquet_batches(&dir.path().join("run.events.parquet"));
    let evs: Vec<_> = events.iter().flat_map(|b| run_events(b).unwrap()).collect();
    assert_eq!(evs, file.events);

    // CSV and JSON Lines, parsed back against the schema.
    for (f, out) in &outs {
        let t = copilot_export::read(out, *f).unwrap();
        let rows: Vec<_> = t.steps.iter().flat_map(|b| step_rows(b).unwrap()).collect();
        let evs: Vec<_> = t
            .events
            .iter()
            .flat_map(|b| run_events(b).unwrap())
            .collect();
        assert_eq!(rows, file.steps, "{f:?}");
        assert_eq!(evs, file.events, "{f:?}");
    }
    // The same column names in the same order in every format.
    let csv_head = std::fs::read_to_string(dir.path().join("run.csv")).unwrap();
    let csv_cols: Vec<&str> = csv_head.lines().next().unwrap().split(',').collect();
    let pq_cols: Vec<String> = steps[0]
        .schema()
        .fields()
        .iter()
        .map(|f| f.name().clone())
        .collect();
    assert_eq!(csv_cols, pq_cols);
    let jsonl = std::fs::read_to_string(dir.path().join("run.jsonl")).unwrap();
    let step_line: serde_json::Value = jsonl
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .find(|v| v["table"] == "steps")
        .unwrap();
    assert_eq!(step_line.as_object().unwrap().len(), pq_cols.len() + 1);

    // The example script, through the pinned venv.
    let Some(py) = copilot_testkit::cross_check_python("analyse_run.py") else {
        return;
    };
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/examples/analyse_run.py");
    let png = dir.path().join("run.png");
    let o = std::process::Command::new(&py)
        .arg(&script)
        .args(outs.iter().map(|(_, p)| ds(p)))
        .arg("--plot")
        .arg(&png)
        .arg("--json")
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{} (the venv needs scripts/requirements.txt: run scripts/setup_venv.sh)",
        text(&o.stderr)
    );
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["agree"], true, "{j}");
    assert_eq!(j["run"], file.header.run.as_str());
    for (_, p) in &outs {
        let f = &j["files"][ds(p)];
        assert_eq!(f["steps"], STEPS, "{j}");
        assert_eq!(f["events"], file.events.len() as u64, "{j}");
    }
    for stage in ["state->td3", "compute.blocker", "decision", "end-to-end"] {
        assert!(
            j["latency_us"][stage]["n"].as_u64().unwrap_or(0) > 0,
            "{stage}: {j}"
        );
    }
    assert_eq!(
        j["path"]["moves"].as_u64().unwrap() + j["path"]["holds"].as_u64().unwrap(),
        STEPS
    );
    let png_bytes = std::fs::read(&png).unwrap();
    assert!(png_bytes.starts_with(b"\x89PNG"), "not a PNG");
}

/// The recorded run `run` again, with the human's answer missing every third step (its times
/// 0 in the run file, as the loop records a dead or late agent).
fn with_human_gaps(run: &Path, out: &Path) -> Vec<f64> {
    use copilot_runfile::recorder::Recorder;
    let f = read_all(run).unwrap();
    let mut rec = Recorder::create(out, f.header.clone()).unwrap();
    let mut latencies = Vec::new();
    for (i, mut r) in f.steps.into_iter().enumerate() {
        if i % 3 == 1 {
            r.record.inputs.human = None;
            r.times.agent_recv[0] = 0;
            r.times.agent_sent[0] = 0;
            r.times.agent_input_sent[0] = 0;
            r.times.agent_in[0] = 0;
            r.missed |= 1;
        } else {
            latencies.push(r.times.agent_in[0] as f64 - r.times.state_sent as f64);
        }
        rec.step(r).unwrap();
    }
    rec.finish(f.summary.unwrap()).unwrap();
    latencies
}

#[test]
fn absent_times_are_null_and_pandas_polars_and_duckdb_subtract_them_alike() {
    let dir = tempfile::tempdir().unwrap();
    let ds = |p: &Path| p.display().to_string();
    let gaps = dir.path().join("gaps.run");
    let mut lat = with_human_gaps(&record(dir.path()), &gaps);
    lat.sort_by(f64::total_cmp);
    let n = lat.len();
    let median = if n % 2 == 1 {
        lat[n / 2]
    } else {
        (lat[n / 2 - 1] + lat[n / 2]) / 2.0
    };
    let mut outs = Vec::new();
    for f in ["parquet", "csv"] {
        let out = dir.path().join(format!("gaps.{f}"));
        let o = export(&[&ds(&gaps), "--out", &ds(&out)]);
        assert!(o.status.success(), "{}", text(&o.stderr));
        outs.push(out);
    }
    // Null in the file, not 0: read through Arrow.
    let (batches, _) = parquet_batches(&outs[0]);
    let col = batches[0].column_by_name("t_human_in").unwrap();
    assert_eq!(col.null_count(), STEPS as usize / 3);
    let rel = batches[0].column_by_name("t_human_in_rel_ns").unwrap();
    assert_eq!(format!("{:?}", rel.data_type()), "Int64");
    assert_eq!(rel.null_count(), STEPS as usize / 3);

    let Some(py) = copilot_testkit::cross_check_python("analyse_run.py --engines") else {
        return;
    };
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/examples/analyse_run.py");
    let o = std::process::Command::new(&py)
        .arg(&script)
        .args(outs.iter().map(|p| ds(p)))
        .args(["--engines", "--json"])
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{} (the venv needs scripts/requirements.txt: run scripts/setup_venv.sh)",
        text(&o.stderr)
    );
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for p in &outs {
        for engine in ["pandas", "polars", "duckdb"] {
            let v = j["engines"][ds(p)][engine].as_f64().unwrap_or(f64::NAN);
            assert!(
                (v - median).abs() < 0.51,
                "{engine} on {}: {v} vs {median}: {j}",
                ds(p)
            );
        }
    }
    // The header's clock anchor puts the run on the wall clock.
    let first = j["clock"]["first_state_unix_ns"].as_f64().unwrap_or(0.0);
    assert!(first > 1.6e18, "{j}");
}

#[test]
fn bad_runs_and_outputs_fail_with_what_to_do_and_leave_nothing_behind() {
    let dir = tempfile::tempdir().unwrap();
    let ds = |p: &Path| p.display().to_string();
    let out = dir.path().join("o.parquet");
    let o = export(&["no-such-run-anywhere", "--out", &ds(&out)]);
    assert!(!o.status.success());
    let e = text(&o.stderr);
    assert!(
        e.starts_with("error: ") && e.contains("copilot runs"),
        "{e}"
    );
    let junk = dir.path().join("junk.run");
    std::fs::write(&junk, b"definitely not a run").unwrap();
    let o = export(&[&ds(&junk), "--out", &ds(&out)]);
    assert!(
        text(&o.stderr).contains("not a copilot run file"),
        "{}",
        text(&o.stderr)
    );
    assert!(!out.exists());

    let run = record(dir.path());
    let o = export(&[&ds(&run), "--out", &ds(&dir.path().join("o.txt"))]);
    assert!(text(&o.stderr).contains("--format"), "{}", text(&o.stderr));
    let ro = dir.path().join("ro.csv");
    std::fs::write(&ro, "keep").unwrap();
    let mut perm = std::fs::metadata(&ro).unwrap().permissions();
    perm.set_readonly(true);
    std::fs::set_permissions(&ro, perm).unwrap();
    let o = export(&[&ds(&run), "--out", &ds(&ro)]);
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains("read-only"), "{}", text(&o.stderr));
    assert_eq!(std::fs::read_to_string(&ro).unwrap(), "keep");
    let o = export(&[&ds(&run), "--out", &ds(&dir.path().join("missing/o.csv"))]);
    assert!(
        text(&o.stderr).contains("does not exist"),
        "{}",
        text(&o.stderr)
    );
    // A truncated run is refused unless asked for.
    let bytes = std::fs::read(&run).unwrap();
    let cut = dir.path().join("cut.run");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let o = export(&[&ds(&cut), "--out", &ds(&out)]);
    assert!(
        text(&o.stderr).contains("--allow-damaged"),
        "{}",
        text(&o.stderr)
    );
    assert!(!out.exists() && !dir.path().join("o.parquet.partial").exists());
    let o = export(&[&ds(&cut), "--out", &ds(&out), "--allow-damaged"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        text(&o.stdout).starts_with("run file"),
        "{}",
        text(&o.stdout)
    );
}
