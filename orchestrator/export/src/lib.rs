//! Recorded runs as tables for people's tools (pandas, polars, R, DuckDB, a spreadsheet): a run
//! file -> Arrow record batches ([`steps_batch`], [`events_batch`]) -> Parquet, CSV or JSON
//! Lines ([`export`]); and back ([`read`], [`step_rows`], [`run_events`]) for the round trip.
//!
//! Two tables: the steps (one row per recorded step) and the events. Parquet and CSV write the
//! steps to `FILE` and the events to the sibling [`events_path`] (`run.parquet` ->
//! `run.events.parquet`); JSON Lines writes both into `FILE`, every line naming its `table`.
//! The columns, types and units are [`schema`]'s, the same in every format, and documented in
//! docs/DESIGN.md ("Exported runs"). The step loop does not use this crate: it reads finished
//! (or partial) run files only.

use copilot_runfile::recorder::{Entry, RecorderError, RunReader};
use std::path::{Path, PathBuf};
use thiserror::Error;

mod read;
pub mod schema;
mod study;
mod table;
mod write;

pub use read::{files_of, read, Tables};
pub use study::{csv_text_to_batch, write_parquet};
pub use table::{cell, events_batch, run_events, step_rows, steps_batch};

/// Parquet key-value metadata (and JSON Lines lines) holding the run header / summary as JSON.
pub const META_HEADER: &str = "copilot.header";
pub const META_SUMMARY: &str = "copilot.summary";
pub const META_SCHEMA_VERSION: &str = "copilot.schema_version";
/// Steps per record batch (and Parquet row group) while exporting.
pub const BATCH_ROWS: usize = 65_536;

#[derive(Debug, Error)]
pub enum ExportError {
    #[error("{0} (a run name? `copilot runs` lists the recorded runs)")]
    Run(#[from] RecorderError),
    #[error("{path}: damaged after {steps} complete steps ({detail}); nothing was written: pass --allow-damaged to export the {steps} steps that could be recovered")]
    Damaged {
        path: PathBuf,
        steps: u64,
        detail: String,
    },
    #[error("{path}: {detail}")]
    Output { path: PathBuf, detail: String },
    #[error(
        "{path}: the output would overwrite the run file it is exported from: choose another --out"
    )]
    OverwritesRun { path: PathBuf },
    #[error("reading the export {path}: {detail}")]
    Read { path: PathBuf, detail: String },
    #[error("the {table} table: {detail}")]
    BadTable { table: &'static str, detail: String },
    #[error("internal error (a bug): {0}")]
    Internal(String),
}

/// An export format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Parquet,
    Csv,
    Jsonl,
}

impl Format {
    pub const ALL: [Format; 3] = [Format::Parquet, Format::Csv, Format::Jsonl];

    pub fn name(self) -> &'static str {
        match self {
            Format::Parquet => "parquet",
            Format::Csv => "csv",
            Format::Jsonl => "jsonl",
        }
    }

    pub fn from_name(s: &str) -> Option<Format> {
        Format::ALL.into_iter().find(|f| f.name() == s)
    }

    /// The format an output name asks for by its extension (`.parquet`, `.csv`, `.jsonl`).
    pub fn from_path(p: &Path) -> Option<Format> {
        p.extension()
            .and_then(|e| e.to_str())
            .and_then(|e| Format::from_name(&e.to_ascii_lowercase()))
    }
}

/// The events file beside the steps file `path` (Parquet and CSV): `.events` before the
/// extension (`run.parquet` -> `run.events.parquet`, `run` -> `run.events`). JSON Lines keeps
/// both tables in `path`.
pub fn events_path(path: &Path, format: Format) -> PathBuf {
    if format == Format::Jsonl {
        return path.to_path_buf();
    }
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let name = match path.extension() {
        Some(ext) => format!("{stem}.events.{}", ext.to_string_lossy()),
        None => format!("{stem}.events"),
    };
    path.with_file_name(name)
}

/// What [`export`] wrote.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Exported {
    /// The run's name (from its header) and the run file read.
    pub run: String,
    pub source: PathBuf,
    pub format: &'static str,
    pub steps: u64,
    pub events: u64,
    /// The steps file first, then the events file (one file for JSON Lines).
    pub files: Vec<PathBuf>,
    /// The run file has no summary (a run that did not finish).
    pub partial_run: bool,
    /// Set when the run file was damaged and `allow_damaged` exported what could be recovered.
    pub damaged: Option<String>,
}

fn same_file(a: &Path, b: &Path) -> bool {
    match (std::fs::canonicalize(a), std::fs::canonicalize(b)) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    }
}

/// Exports the run file `run` as `format` to `out` (and its events file), streaming the steps
/// in batches of [`BATCH_ROWS`]. A damaged run file is an error unless `allow_damaged`; on any
/// error nothing is left under the output names (a previous export there is kept).
pub fn export(
    run: &Path,
    format: Format,
    out: &Path,
    allow_damaged: bool,
) -> Result<Exported, ExportError> {
    let (header, mut reader) = RunReader::open(run)?;
    let source = reader.path().to_path_buf();
    let files = files_of(out, format);
    for f in &files {
        if same_file(f, &source) {
            return Err(ExportError::OverwritesRun { path: f.clone() });
        }
    }
    let header_json = copilot_runfile::view::header_json(&header);
    let meta = vec![
        write::kv(META_SCHEMA_VERSION, schema::SCHEMA_VERSION.to_string()),
        write::kv(META_HEADER, header_json.to_string()),
    ];
    let (steps_out, steps_file) = write::Output::create(out)?;
    let mut outputs = vec![steps_out];
    let job = Job {
        format,
        out,
        allow_damaged,
        header: &header,
        header_json,
        source: &source,
        files,
    };
    let result = write_tables(&job, &mut reader, steps_file, meta, &mut outputs);
    if result.is_err() {
        for o in &outputs {
            o.abort();
        }
    }
    result
}

/// What [`export`] is doing, for [`write_tables`].
struct Job<'a> {
    format: Format,
    out: &'a Path,
    allow_damaged: bool,
    header: &'a copilot_runfile::recorder::RunHeader,
    header_json: serde_json::Value,
    source: &'a Path,
    files: Vec<PathBuf>,
}

/// Streams the run into the outputs (`outputs[0]` already created for the steps) and renames
/// them into place; the caller removes the `.partial` files on error.
fn write_tables(
    job: &Job<'_>,
    reader: &mut RunReader,
    steps_file: std::fs::File,
    mut meta: Vec<parquet::file::metadata::KeyValue>,
    outputs: &mut Vec<write::Output>,
) -> Result<Exported, ExportError> {
    let (format, out) = (job.format, job.out);
    let mut w = match format {
        Format::Parquet => write::TableWriter::parquet(
            steps_file,
            schema::arrow_schema(&schema::step_columns(0)),
            meta.clone(),
            out,
        )?,
        Format::Csv => write::TableWriter::csv(steps_file),
        Format::Jsonl => write::TableWriter::jsonl(steps_file),
    };
    w.json_line(
        &serde_json::json!({"table": "run", "schema_version": schema::SCHEMA_VERSION, "header": job.header_json}),
        out,
    )?;
    let origin = job.header.clock.monotonic_ns;
    let mut rows = Vec::with_capacity(BATCH_ROWS);
    let mut events = Vec::new();
    let mut summary = None;
    let mut steps = 0u64;
    for e in reader.by_ref() {
        match e {
            Entry::Step(r) => {
                rows.push(r);
                if rows.len() == BATCH_ROWS {
                    w.write(&steps_batch(&rows, origin)?, "steps", out)?;
                    steps += rows.len() as u64;
                    rows.clear();
                }
            }
            Entry::Event(ev) => events.push(ev),
            Entry::Summary(s) => summary = Some(s),
            Entry::Header(_) => {}
        }
    }
    if let Some(d) = &reader.damaged {
        if !job.allow_damaged {
            return Err(ExportError::Damaged {
                path: job.source.to_path_buf(),
                steps: steps + rows.len() as u64,
                detail: d.clone(),
            });
        }
    }
    // The header line alone would leave CSV without its column names: always write the
    // last batch, even an empty one.
    w.write(&steps_batch(&rows, origin)?, "steps", out)?;
    steps += rows.len() as u64;
    let summary_json = summary
        .as_ref()
        .map_or(serde_json::Value::Null, copilot_runfile::view::summary_json);
    let events_table = events_batch(&events, origin)?;
    let more = vec![write::kv(META_SUMMARY, summary_json.to_string())];
    meta.extend(more.clone());
    match format {
        Format::Jsonl => {
            w.write(&events_table, "events", out)?;
            w.json_line(
                &serde_json::json!({"table": "summary", "summary": summary_json}),
                out,
            )?;
            w.finish(Vec::new(), out)?;
        }
        _ => {
            w.finish(more, out)?;
            let ev_path = events_path(out, format);
            let (ev_out, ev_file) = write::Output::create(&ev_path)?;
            outputs.push(ev_out);
            let mut ew = match format {
                Format::Parquet => write::TableWriter::parquet(
                    ev_file,
                    events_table.schema(),
                    meta.clone(),
                    &ev_path,
                )?,
                _ => write::TableWriter::csv(ev_file),
            };
            ew.write(&events_table, "events", &ev_path)?;
            ew.finish(Vec::new(), &ev_path)?;
        }
    }
    for o in outputs.iter() {
        o.commit()?;
    }
    Ok(Exported {
        run: job.header.run.clone(),
        source: job.source.to_path_buf(),
        format: format.name(),
        steps,
        events: events.len() as u64,
        files: job.files.clone(),
        partial_run: summary.is_none(),
        damaged: reader.damaged.clone(),
    })
}

#[cfg(test)]
mod tests;
