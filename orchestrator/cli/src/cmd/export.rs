//! `copilot export RUN --format parquet|csv|jsonl --out FILE`: a recorded run as tables for
//! pandas, polars, R or a spreadsheet: one row per step and the run's events (schema in
//! docs/DESIGN.md, "Exported runs"; `scripts/examples/analyse_run.py` reads them).

use super::output::write_json;
use anyhow::{bail, Result};
use clap::{Args, ValueEnum};
use copilot_export::Format;
use std::path::PathBuf;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum FormatArg {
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

#[derive(Debug, Args)]
pub struct ExportArgs {
    /// The run file written by `copilot run`, or a run name recorded in the runs folder
    /// (`copilot runs` lists them).
    pub run: PathBuf,
    /// The format (default: from the extension of --out: .parquet, .csv or .jsonl).
    #[arg(long, value_enum)]
    pub format: Option<FormatArg>,
    /// The steps file. Parquet and CSV write the events beside it with `.events` before the
    /// extension (run.parquet -> run.events.parquet); JSON Lines writes both into this file.
    #[arg(long)]
    pub out: PathBuf,
    /// Export the steps that could be recovered from a damaged run file instead of failing.
    #[arg(long)]
    pub allow_damaged: bool,
    /// Also write the figures (rows, events, files) as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

pub fn run(a: ExportArgs) -> Result<()> {
    let path = super::runs::resolve(&a.run)?;
    let format = match (a.format, Format::from_path(&a.out)) {
        (Some(f), _) => Format::from(f),
        (None, Some(f)) => f,
        (None, None) => bail!(
            "{}: cannot tell the format from the extension: pass --format parquet, csv or jsonl",
            a.out.display()
        ),
    };
    let e = copilot_export::export(&path, format, &a.out, a.allow_damaged)?;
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
