//! `copilot-export` (what `copilot export` runs): a recorded run as tables for pandas, polars,
//! R, DuckDB or a spreadsheet: one row per step and the run's events (schema in docs/DESIGN.md,
//! "Exported runs"; `scripts/examples/analyse_run.py` reads them). `--tables` types the study's
//! CSV tables as Parquet beside them (`copilot reproduce` runs it for `runs.csv` and
//! `summary.csv`). A binary of its own because Arrow and Parquet would double the build of
//! `copilot` (docs/BENCHMARKS.md).

use anyhow::{bail, Context, Result};
use clap::{Parser, ValueEnum};
use copilot_export::Format;
use copilot_runfile::json::write_json;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum FormatArg {
    Parquet,
    Csv,
    Jsonl,
}

impl From<FormatArg> for Format {
    fn from(f: FormatArg) -> Format {
        match f {
            FormatArg::Parquet => Format::Parquet,
            FormatArg::Csv => Format::Csv,
            FormatArg::Jsonl => Format::Jsonl,
        }
    }
}

/// Export a recorded run as tables (Parquet, CSV, JSON Lines): steps and events.
#[derive(Debug, Parser)]
#[command(name = "copilot export", version)]
struct ExportArgs {
    /// The run file written by `copilot run`, or a run name recorded in the runs folder
    /// (`copilot runs` lists them).
    #[arg(required_unless_present = "tables")]
    run: Option<PathBuf>,
    /// The format (default: from the extension of --out: .parquet, .csv or .jsonl).
    #[arg(long, value_enum, conflicts_with = "tables")]
    format: Option<FormatArg>,
    /// The steps file. Parquet and CSV write the events beside it with `.events` before the
    /// extension (run.parquet -> run.events.parquet); JSON Lines writes both into this file.
    #[arg(long, required_unless_present = "tables", conflicts_with = "tables")]
    out: Option<PathBuf>,
    /// Export the steps that could be recovered from a damaged run file instead of failing.
    #[arg(long, conflicts_with = "tables")]
    allow_damaged: bool,
    /// Instead of a run: write each of these CSV tables (a header line, unquoted cells) as a
    /// typed Parquet table beside it (runs.csv -> runs.parquet).
    #[arg(long, num_args = 1.., value_name = "CSV", conflicts_with = "run")]
    tables: Vec<PathBuf>,
    /// Also write the figures (rows, events, files) as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
}

fn main() -> std::process::ExitCode {
    copilot_ipc::init_logging();
    let a = ExportArgs::parse();
    let result = if a.tables.is_empty() {
        export_run(&a)
    } else {
        export_tables(&a.tables, a.json.as_deref())
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn export_run(a: &ExportArgs) -> Result<()> {
    let (Some(run), Some(out)) = (&a.run, &a.out) else {
        bail!("give the run to export and --out FILE (or --tables CSV...)");
    };
    let path = copilot_runfile::folder::resolve(run)?;
    let format = match (a.format, Format::from_path(out)) {
        (Some(f), Some(by_name)) if Format::from(f) != by_name => bail!(
            "--format {} but --out {} names {} by its extension: give --out a .{} name or drop --format",
            Format::from(f).name(),
            out.display(),
            by_name.name(),
            Format::from(f).name()
        ),
        (Some(f), _) => Format::from(f),
        (None, Some(f)) => f,
        (None, None) => bail!(
            "{}: cannot tell the format from the extension: pass --format parquet, csv or jsonl",
            out.display()
        ),
    };
    let e = copilot_export::export(&path, format, out, a.allow_damaged)?;
    if let Some(d) = &e.damaged {
        println!(
            "run file {} damaged after {} steps ({d}): exported the steps recovered",
            e.source.display(),
            e.steps
        );
    }
    println!(
        "exported run {} ({}) as {}: {} steps, {} events{}",
        e.run,
        e.source.display(),
        e.format,
        e.steps,
        e.events,
        if e.partial_run {
            " (the run did not finish: no summary)"
        } else {
            ""
        }
    );
    let labels: &[&str] = if e.files.len() == 1 {
        &["steps+events"]
    } else {
        &["steps", "events"]
    };
    for (l, f) in labels.iter().zip(&e.files) {
        println!("  {l:<12}  {}", f.display());
    }
    if let Some(j) = &a.json {
        write_json(j, &e)?;
    }
    Ok(())
}

/// One CSV table written as Parquet.
#[derive(Debug, serde::Serialize)]
struct TableWritten {
    csv: PathBuf,
    parquet: PathBuf,
    rows: usize,
    columns: usize,
}

fn export_tables(csvs: &[PathBuf], json: Option<&Path>) -> Result<()> {
    let mut done = Vec::with_capacity(csvs.len());
    for csv in csvs {
        let text = std::fs::read_to_string(csv)
            .with_context(|| format!("reading the CSV table {}", csv.display()))?;
        let batch = copilot_export::csv_text_to_batch(&text)
            .with_context(|| format!("{}: not a table this command can type", csv.display()))?;
        let parquet = csv.with_extension("parquet");
        if parquet == *csv {
            bail!(
                "{}: the table would overwrite itself: name the CSV *.csv",
                csv.display()
            );
        }
        let software = format!("copilot {}", env!("CARGO_PKG_VERSION"));
        copilot_export::write_parquet(&parquet, &batch, &[("copilot.software", software)])?;
        println!(
            "wrote {} ({} rows, {} columns)",
            parquet.display(),
            batch.num_rows(),
            batch.num_columns()
        );
        done.push(TableWritten {
            csv: csv.clone(),
            parquet,
            rows: batch.num_rows(),
            columns: batch.num_columns(),
        });
    }
    if let Some(j) = json {
        write_json(j, &done)?;
    }
    Ok(())
}
