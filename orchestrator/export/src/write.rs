//! The three writers, each fed record batches as the run file is read: Parquet (one row group
//! per batch), CSV (RFC 4180) and JSON Lines. Every output is written as `FILE.partial` and
//! renamed to `FILE` once complete, so no half-written export ever sits under its final name.

use crate::schema::V;
use crate::table::cell;
use crate::ExportError;
use arrow_array::RecordBatch;
use parquet::arrow::ArrowWriter;
use parquet::basic::Compression;
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// An output file being written: its final path and the `.partial` beside it.
pub(crate) struct Output {
    pub(crate) path: PathBuf,
    partial: PathBuf,
}

pub(crate) fn partial_of(path: &Path) -> PathBuf {
    let mut p = path.as_os_str().to_owned();
    p.push(".partial");
    PathBuf::from(p)
}

fn out_err(path: &Path, detail: impl std::fmt::Display) -> ExportError {
    ExportError::Output {
        path: path.to_path_buf(),
        detail: detail.to_string(),
    }
}

impl Output {
    /// Checks that `path` can be written (its folder exists; it is not a folder, not
    /// read-only) and creates `path.partial`.
    pub(crate) fn create(path: &Path) -> Result<(Output, File), ExportError> {
        let dir = match path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
            _ => PathBuf::from("."),
        };
        if !dir.is_dir() {
            return Err(out_err(
                path,
                format!(
                    "the folder {} does not exist: create it first or choose another --out",
                    dir.display()
                ),
            ));
        }
        if let Ok(m) = std::fs::metadata(path) {
            if m.is_dir() {
                return Err(out_err(
                    path,
                    "is a folder: give a file name (e.g. run.parquet) as --out",
                ));
            }
            if m.permissions().readonly() {
                return Err(out_err(
                    path,
                    "exists and is read-only: make it writable (chmod u+w), remove it, or choose another --out",
                ));
            }
        }
        let partial = partial_of(path);
        let f = File::create(&partial).map_err(|e| {
            out_err(
                &partial,
                format!("cannot be created ({e}): check the folder's permissions or choose another --out"),
            )
        })?;
        Ok((
            Output {
                path: path.to_path_buf(),
                partial,
            },
            f,
        ))
    }

    /// Renames the finished `.partial` to the final name.
    pub(crate) fn commit(&self) -> Result<(), ExportError> {
        std::fs::rename(&self.partial, &self.path).map_err(|e| {
            out_err(
                &self.path,
                format!("cannot rename {} to it: {e}", self.partial.display()),
            )
        })
    }

    /// Removes the `.partial` (after an error).
    pub(crate) fn abort(&self) {
        let _ = std::fs::remove_file(&self.partial);
    }
}

/// A table being written in one of the three formats.
pub(crate) enum TableWriter {
    Parquet(Box<ArrowWriter<BufWriter<File>>>),
    Csv {
        w: BufWriter<File>,
        header_done: bool,
    },
    /// JSON Lines: every line an object whose `table` field names its table.
    Jsonl {
        w: BufWriter<File>,
    },
}

/// The key-value metadata every Parquet export carries.
pub(crate) fn kv(key: &str, value: String) -> KeyValue {
    KeyValue::new(key.to_string(), value)
}

impl TableWriter {
    pub(crate) fn parquet(
        f: File,
        schema: arrow_schema::SchemaRef,
        metadata: Vec<KeyValue>,
        path: &Path,
    ) -> Result<TableWriter, ExportError> {
        let props = WriterProperties::builder()
            .set_compression(Compression::SNAPPY)
            .set_created_by(format!("copilot {}", env!("CARGO_PKG_VERSION")))
            .set_key_value_metadata(Some(metadata))
            .build();
        ArrowWriter::try_new(BufWriter::new(f), schema, Some(props))
            .map(|w| TableWriter::Parquet(Box::new(w)))
            .map_err(|e| out_err(path, format!("starting the Parquet writer: {e}")))
    }

    pub(crate) fn csv(f: File) -> TableWriter {
        TableWriter::Csv {
            w: BufWriter::new(f),
            header_done: false,
        }
    }

    pub(crate) fn jsonl(f: File) -> TableWriter {
        TableWriter::Jsonl {
            w: BufWriter::new(f),
        }
    }

    /// Writes one line of JSON (the JSON Lines writer's run and summary lines).
    pub(crate) fn json_line(
        &mut self,
        v: &serde_json::Value,
        path: &Path,
    ) -> Result<(), ExportError> {
        if let TableWriter::Jsonl { w } = self {
            let text = serde_json::to_string(v)
                .map_err(|e| ExportError::Internal(format!("encoding JSON: {e}")))?;
            writeln!(w, "{text}").map_err(|e| out_err(path, e))?;
        }
        Ok(())
    }

    /// Writes the rows of `batch`; `table` names them in JSON Lines.
    pub(crate) fn write(
        &mut self,
        batch: &RecordBatch,
        table: &str,
        path: &Path,
    ) -> Result<(), ExportError> {
        match self {
            TableWriter::Parquet(w) => w
                .write(batch)
                .map_err(|e| out_err(path, format!("writing Parquet: {e}"))),
            TableWriter::Csv { w, header_done } => {
                if !*header_done {
                    let names: Vec<String> = batch
                        .schema()
                        .fields()
                        .iter()
                        .map(|f| csv_field(f.name()))
                        .collect();
                    writeln!(w, "{}", names.join(",")).map_err(|e| out_err(path, e))?;
                    *header_done = true;
                }
                let mut line = String::new();
                for row in 0..batch.num_rows() {
                    line.clear();
                    for (i, col) in batch.columns().iter().enumerate() {
                        if i > 0 {
                            line.push(',');
                        }
                        let v = cell(col.as_ref(), row).ok_or_else(|| {
                            ExportError::Internal(format!("column {i} of an unexpected type"))
                        })?;
                        csv_cell(&mut line, v);
                    }
                    line.push('\n');
                    w.write_all(line.as_bytes()).map_err(|e| out_err(path, e))?;
                }
                Ok(())
            }
            TableWriter::Jsonl { w } => {
                let schema = batch.schema();
                let mut line = String::new();
                for row in 0..batch.num_rows() {
                    line.clear();
                    line.push_str("{\"table\":");
                    line.push_str(&json_str(table));
                    for (f, col) in schema.fields().iter().zip(batch.columns()) {
                        line.push(',');
                        line.push_str(&json_str(f.name()));
                        line.push(':');
                        let v = cell(col.as_ref(), row).ok_or_else(|| {
                            ExportError::Internal(format!(
                                "column {} of an unexpected type",
                                f.name()
                            ))
                        })?;
                        json_cell(&mut line, v);
                    }
                    line.push_str("}\n");
                    w.write_all(line.as_bytes()).map_err(|e| out_err(path, e))?;
                }
                Ok(())
            }
        }
    }

    /// Finishes the file (the Parquet footer with `more` metadata, the buffers flushed, synced).
    pub(crate) fn finish(self, more: Vec<KeyValue>, path: &Path) -> Result<(), ExportError> {
        let file = match self {
            TableWriter::Parquet(mut w) => {
                for m in more {
                    w.append_key_value_metadata(m);
                }
                let mut buf = w
                    .into_inner()
                    .map_err(|e| out_err(path, format!("finishing the Parquet file: {e}")))?;
                buf.flush().map_err(|e| out_err(path, e))?;
                buf.into_inner().map_err(|e| out_err(path, e.error()))?
            }
            TableWriter::Csv { w, .. } | TableWriter::Jsonl { w } => {
                w.into_inner().map_err(|e| out_err(path, e.error()))?
            }
        };
        file.sync_all().map_err(|e| out_err(path, e))
    }
}

/// A CSV field, quoted when it holds a comma, a quote, a line break, or is empty (an empty
/// unquoted field is null).
fn csv_field(s: &str) -> String {
    if s.is_empty() || s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// Appends a cell as CSV: null is the empty field, floats in Rust's shortest round-trip form.
fn csv_cell(out: &mut String, v: V<'_>) {
    use std::fmt::Write as _;
    let _ = match v {
        V::U64(Some(x)) => write!(out, "{x}"),
        V::I64(Some(x)) => write!(out, "{x}"),
        V::U8(Some(x)) => write!(out, "{x}"),
        V::I32(Some(x)) => write!(out, "{x}"),
        V::F32(Some(x)) => write!(out, "{x}"),
        V::Bool(Some(x)) => write!(out, "{x}"),
        V::Str(Some(s)) => {
            out.push_str(&csv_field(s));
            Ok(())
        }
        _ => Ok(()),
    };
}

fn json_str(s: &str) -> String {
    serde_json::Value::String(s.to_string()).to_string()
}

/// Appends a cell as JSON: null for null and for a non-finite float (JSON has no NaN).
fn json_cell(out: &mut String, v: V<'_>) {
    use std::fmt::Write as _;
    let _ = match v {
        V::U64(Some(x)) => write!(out, "{x}"),
        V::I64(Some(x)) => write!(out, "{x}"),
        V::U8(Some(x)) => write!(out, "{x}"),
        V::I32(Some(x)) => write!(out, "{x}"),
        // serde_json writes an f32 in its own shortest form (0.1, not 0.10000000149011612).
        V::F32(Some(x)) if x.is_finite() => {
            out.push_str(&serde_json::to_string(&x).unwrap_or_else(|_| "null".into()));
            Ok(())
        }
        V::Bool(Some(x)) => write!(out, "{x}"),
        V::Str(Some(s)) => {
            out.push_str(&json_str(s));
            Ok(())
        }
        _ => {
            out.push_str("null");
            Ok(())
        }
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_fields_are_quoted_only_when_needed() {
        assert_eq!(csv_field("plain"), "plain");
        assert_eq!(csv_field(""), "\"\"");
        assert_eq!(csv_field("a,b"), "\"a,b\"");
        assert_eq!(csv_field("say \"hi\"\n"), "\"say \"\"hi\"\"\n\"");
    }

    #[test]
    fn cells_render_null_and_floats_the_same_way_in_csv_and_json() {
        let mut c = String::new();
        csv_cell(&mut c, V::F32(Some(0.1)));
        c.push('|');
        csv_cell(&mut c, V::F32(None));
        assert_eq!(c, "0.1|");
        let mut j = String::new();
        json_cell(&mut j, V::F32(Some(0.1)));
        j.push('|');
        json_cell(&mut j, V::F32(Some(f32::NAN)));
        j.push('|');
        json_cell(&mut j, V::Str(None));
        assert_eq!(j, "0.1|null|null");
    }
}
