//! Reading an export back into record batches of the export schema: Parquet through the
//! parquet crate's Arrow reader, CSV and JSON Lines parsed against the column list. With
//! [`crate::step_rows`] and [`crate::run_events`] this closes the round trip the tests check.

use crate::schema::{arrow_schema, event_columns, step_columns, Column, Ty, V};
use crate::table::Builder;
use crate::{events_path, ExportError, Format};
use arrow_array::RecordBatch;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// An export read back.
#[derive(Debug, Clone, Default)]
pub struct Tables {
    pub steps: Vec<RecordBatch>,
    pub events: Vec<RecordBatch>,
    /// The run header and summary as JSON (Parquet metadata / the JSON Lines `run` and
    /// `summary` lines; CSV carries neither).
    pub header: Option<serde_json::Value>,
    pub summary: Option<serde_json::Value>,
}

fn read_err(path: &Path, detail: impl std::fmt::Display) -> ExportError {
    ExportError::Read {
        path: path.to_path_buf(),
        detail: detail.to_string(),
    }
}

/// Reads the export whose steps file is `path` (and, for Parquet and CSV, its events file
/// beside it).
pub fn read(path: &Path, format: Format) -> Result<Tables, ExportError> {
    match format {
        Format::Parquet => {
            let (steps, header, summary) = read_parquet(path)?;
            let (events, _, _) = read_parquet(&events_path(path, format))?;
            Ok(Tables {
                steps,
                events,
                header,
                summary,
            })
        }
        Format::Csv => Ok(Tables {
            steps: vec![read_csv(path, &step_columns(0))?],
            events: vec![read_csv(&events_path(path, format), &event_columns(0))?],
            header: None,
            summary: None,
        }),
        Format::Jsonl => read_jsonl(path),
    }
}

type Meta = Option<serde_json::Value>;

fn read_parquet(path: &Path) -> Result<(Vec<RecordBatch>, Meta, Meta), ExportError> {
    let f = std::fs::File::open(path).map_err(|e| read_err(path, e))?;
    let b = ParquetRecordBatchReaderBuilder::try_new(f).map_err(|e| read_err(path, e))?;
    let meta = |key: &str| -> Meta {
        b.metadata()
            .file_metadata()
            .key_value_metadata()
            .and_then(|kv| kv.iter().find(|k| k.key == key))
            .and_then(|k| k.value.as_deref())
            .and_then(|v| serde_json::from_str(v).ok())
    };
    let (header, summary) = (meta(crate::META_HEADER), meta(crate::META_SUMMARY));
    let reader = b.build().map_err(|e| read_err(path, e))?;
    let batches = reader
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| read_err(path, e))?;
    Ok((batches, header, summary))
}

/// One CSV record: its fields, each with whether it was quoted.
type Record = Vec<(String, bool)>;

/// Splits RFC 4180 text into records (quoted fields may hold commas, quotes and line breaks).
fn csv_records(text: &str) -> Result<Vec<Record>, String> {
    let mut records = Vec::new();
    let mut rec: Record = Vec::new();
    let mut field = String::new();
    let (mut quoted, mut in_quotes, mut after_quote) = (false, false, false);
    let mut chars = text.chars().peekable();
    while let Some(c) = chars.next() {
        if in_quotes {
            if c == '"' {
                if chars.peek() == Some(&'"') {
                    chars.next();
                    field.push('"');
                } else {
                    in_quotes = false;
                    after_quote = true;
                }
            } else {
                field.push(c);
            }
            continue;
        }
        match c {
            '"' if field.is_empty() && !quoted => {
                quoted = true;
                in_quotes = true;
            }
            ',' => {
                rec.push((std::mem::take(&mut field), quoted));
                (quoted, after_quote) = (false, false);
            }
            '\r' if chars.peek() == Some(&'\n') => {}
            '\n' => {
                rec.push((std::mem::take(&mut field), quoted));
                records.push(std::mem::take(&mut rec));
                (quoted, after_quote) = (false, false);
            }
            c if after_quote => return Err(format!("text {c:?} after a closing quote")),
            c => field.push(c),
        }
    }
    if in_quotes {
        return Err("the file ends inside a quoted field".into());
    }
    if !field.is_empty() || quoted || !rec.is_empty() {
        rec.push((field, quoted));
        records.push(rec);
    }
    Ok(records)
}

/// Parses one text cell of a column of type `ty`; None when it does not parse.
fn parse_cell<'a>(s: &'a str, null: bool, ty: Ty) -> Option<V<'a>> {
    if null {
        return Some(match ty {
            Ty::U64 => V::U64(None),
            Ty::I64 => V::I64(None),
            Ty::U8 => V::U8(None),
            Ty::I32 => V::I32(None),
            Ty::F32 => V::F32(None),
            Ty::Bool => V::Bool(None),
            Ty::Str => V::Str(None),
        });
    }
    Some(match ty {
        Ty::U64 => V::U64(Some(s.parse().ok()?)),
        Ty::I64 => V::I64(Some(s.parse().ok()?)),
        Ty::U8 => V::U8(Some(s.parse().ok()?)),
        Ty::I32 => V::I32(Some(s.parse().ok()?)),
        Ty::F32 => V::F32(Some(s.parse().ok()?)),
        Ty::Bool => V::Bool(Some(s.parse().ok()?)),
        Ty::Str => V::Str(Some(s)),
    })
}

/// Reads a CSV file of the columns `cols` (any column order; every column must be there).
pub(crate) fn read_csv<T>(path: &Path, cols: &[Column<T>]) -> Result<RecordBatch, ExportError> {
    let text = std::fs::read_to_string(path).map_err(|e| read_err(path, e))?;
    let records = csv_records(&text).map_err(|e| read_err(path, e))?;
    let Some((head, rows)) = records.split_first() else {
        return Err(read_err(path, "empty file: no header line"));
    };
    let at: HashMap<&str, usize> = head
        .iter()
        .enumerate()
        .map(|(i, (n, _))| (n.as_str(), i))
        .collect();
    let mut arrays = Vec::with_capacity(cols.len());
    for c in cols {
        let i = *at
            .get(c.name.as_str())
            .ok_or_else(|| read_err(path, format!("no column {}", c.name)))?;
        let mut b = Builder::new(c.ty, rows.len());
        for (n, r) in rows.iter().enumerate() {
            let (s, quoted) = r
                .get(i)
                .ok_or_else(|| read_err(path, format!("line {}: too few fields", n + 2)))?;
            // An empty unquoted field is null; a non-nullable string column reads it as "".
            let null = s.is_empty() && !quoted && (c.nullable || c.ty != Ty::Str);
            let v = parse_cell(s, null, c.ty).ok_or_else(|| {
                read_err(
                    path,
                    format!(
                        "line {}: column {}: {s:?} is not a {}",
                        n + 2,
                        c.name,
                        c.ty.name()
                    ),
                )
            })?;
            b.append(v, &c.name)?;
        }
        arrays.push(b.finish());
    }
    RecordBatch::try_new(arrow_schema(cols), arrays).map_err(|e| read_err(path, e))
}

fn json_batch<T>(
    path: &Path,
    cols: &[Column<T>],
    rows: &[serde_json::Map<String, serde_json::Value>],
) -> Result<RecordBatch, ExportError> {
    use serde_json::Value as J;
    let mut arrays = Vec::with_capacity(cols.len());
    for c in cols {
        let mut b = Builder::new(c.ty, rows.len());
        for (n, r) in rows.iter().enumerate() {
            let bad = || {
                read_err(
                    path,
                    format!(
                        "{} row {n}: column {} is not a {}",
                        c.name,
                        c.name,
                        c.ty.name()
                    ),
                )
            };
            let j = r.get(&c.name).unwrap_or(&J::Null);
            let v = match (c.ty, j) {
                (Ty::U64, J::Null) => V::U64(None),
                (Ty::I64, J::Null) => V::I64(None),
                (Ty::U8, J::Null) => V::U8(None),
                (Ty::I32, J::Null) => V::I32(None),
                (Ty::F32, J::Null) => V::F32(None),
                (Ty::Bool, J::Null) => V::Bool(None),
                (Ty::Str, J::Null) => V::Str(None),
                (Ty::U64, J::Number(x)) => V::U64(Some(x.as_u64().ok_or_else(bad)?)),
                (Ty::I64, J::Number(x)) => V::I64(Some(x.as_i64().ok_or_else(bad)?)),
                (Ty::U8, J::Number(x)) => V::U8(Some(
                    x.as_u64()
                        .and_then(|x| u8::try_from(x).ok())
                        .ok_or_else(bad)?,
                )),
                (Ty::I32, J::Number(x)) => V::I32(Some(
                    x.as_i64()
                        .and_then(|x| i32::try_from(x).ok())
                        .ok_or_else(bad)?,
                )),
                (Ty::F32, J::Number(x)) => V::F32(Some(x.as_f64().ok_or_else(bad)? as f32)),
                (Ty::Bool, J::Bool(x)) => V::Bool(Some(*x)),
                (Ty::Str, J::String(s)) => V::Str(Some(s.as_str())),
                _ => return Err(bad()),
            };
            b.append(v, &c.name)?;
        }
        arrays.push(b.finish());
    }
    RecordBatch::try_new(arrow_schema(cols), arrays).map_err(|e| read_err(path, e))
}

fn read_jsonl(path: &Path) -> Result<Tables, ExportError> {
    let text = std::fs::read_to_string(path).map_err(|e| read_err(path, e))?;
    let mut steps = Vec::new();
    let mut events = Vec::new();
    let mut t = Tables::default();
    for (n, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let v: serde_json::Value = serde_json::from_str(line)
            .map_err(|e| read_err(path, format!("line {}: {e}", n + 1)))?;
        let serde_json::Value::Object(mut o) = v else {
            return Err(read_err(path, format!("line {}: not a JSON object", n + 1)));
        };
        match o.remove("table").as_ref().and_then(|x| x.as_str()) {
            Some("steps") => steps.push(o),
            Some("events") => events.push(o),
            Some("run") => t.header = o.remove("header"),
            Some("summary") => t.summary = o.remove("summary"),
            other => {
                return Err(read_err(
                    path,
                    format!("line {}: unknown table {other:?}", n + 1),
                ))
            }
        }
    }
    t.steps = vec![json_batch(path, &step_columns(0), &steps)?];
    t.events = vec![json_batch(path, &event_columns(0), &events)?];
    Ok(t)
}

/// The steps and events files of an export whose steps file is `path`.
pub fn files_of(path: &Path, format: Format) -> Vec<PathBuf> {
    match format {
        Format::Jsonl => vec![path.to_path_buf()],
        _ => vec![path.to_path_buf(), events_path(path, format)],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_records_keep_quoted_commas_quotes_line_breaks_and_empty_strings() {
        let r = csv_records("a,b,c\n1,\"x,\"\"y\"\"\nz\",\n2,\"\",q\n").unwrap();
        assert_eq!(r.len(), 3);
        assert_eq!(r[1][1], ("x,\"y\"\nz".to_string(), true));
        assert_eq!(r[1][2], (String::new(), false));
        assert_eq!(r[2][1], (String::new(), true));
        assert!(csv_records("a\n\"open").is_err());
    }
}
