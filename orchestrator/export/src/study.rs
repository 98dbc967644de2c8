//! The study's tables as Parquet (`runs.parquet`, `summary.parquet` beside `runs.csv` and
//! `summary.csv`): the CSV text the study writes, typed column by column, so the two files hold
//! the same table.

use crate::write::{kv, Output, TableWriter};
use crate::ExportError;
use arrow_array::builder::{BooleanBuilder, Float64Builder, Int64Builder, StringBuilder};
use arrow_array::{ArrayRef, RecordBatch};
use arrow_schema::{DataType, Field, Schema};
use std::path::Path;
use std::sync::Arc;

/// A CSV table (a header line, then rows; no quoting: the study's CSVs have none) as a record
/// batch. A column's type is the narrowest of int64, float64, bool and string that every
/// non-empty cell parses as; empty cells are null.
pub fn csv_text_to_batch(text: &str) -> Result<RecordBatch, ExportError> {
    let bad = |detail: String| ExportError::BadTable {
        table: "csv",
        detail,
    };
    let mut lines = text.lines().filter(|l| !l.is_empty());
    let head: Vec<&str> = lines
        .next()
        .ok_or_else(|| bad("no header line".into()))?
        .split(',')
        .collect();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    for (i, r) in rows.iter().enumerate() {
        if r.len() != head.len() {
            return Err(bad(format!(
                "row {}: {} fields, the header has {}",
                i + 1,
                r.len(),
                head.len()
            )));
        }
    }
    let mut fields = Vec::with_capacity(head.len());
    let mut arrays: Vec<ArrayRef> = Vec::with_capacity(head.len());
    for (c, name) in head.iter().enumerate() {
        let cells: Vec<Option<&str>> = rows
            .iter()
            .map(|r| Some(r[c]).filter(|s| !s.is_empty()))
            .collect();
        let all = |f: &dyn Fn(&str) -> bool| cells.iter().flatten().all(|s| f(s));
        let (ty, array): (DataType, ArrayRef) = if all(&|s| s.parse::<i64>().is_ok()) {
            let mut b = Int64Builder::with_capacity(cells.len());
            cells
                .iter()
                .for_each(|s| b.append_option(s.and_then(|s| s.parse().ok())));
            (DataType::Int64, Arc::new(b.finish()))
        } else if all(&|s| s.parse::<f64>().is_ok()) {
            let mut b = Float64Builder::with_capacity(cells.len());
            cells
                .iter()
                .for_each(|s| b.append_option(s.and_then(|s| s.parse().ok())));
            (DataType::Float64, Arc::new(b.finish()))
        } else if all(&|s| s.parse::<bool>().is_ok()) {
            let mut b = BooleanBuilder::with_capacity(cells.len());
            cells
                .iter()
                .for_each(|s| b.append_option(s.and_then(|s| s.parse().ok())));
            (DataType::Boolean, Arc::new(b.finish()))
        } else {
            let mut b = StringBuilder::with_capacity(cells.len(), cells.len() * 8);
            cells.iter().for_each(|s| b.append_option(*s));
            (DataType::Utf8, Arc::new(b.finish()))
        };
        fields.push(Field::new(*name, ty, true));
        arrays.push(array);
    }
    RecordBatch::try_new(Arc::new(Schema::new(fields)), arrays)
        .map_err(|e| bad(format!("building the table: {e}")))
}

/// Writes `batch` as a Parquet file at `path` (through `path.partial`), with `metadata` as
/// key-value metadata.
pub fn write_parquet(
    path: &Path,
    batch: &RecordBatch,
    metadata: &[(&str, String)],
) -> Result<(), ExportError> {
    let (out, f) = Output::create(path)?;
    let result = write_batch(path, f, batch, metadata).and_then(|()| out.commit());
    if result.is_err() {
        out.abort();
    }
    result
}

fn write_batch(
    path: &Path,
    f: std::fs::File,
    batch: &RecordBatch,
    metadata: &[(&str, String)],
) -> Result<(), ExportError> {
    let meta = metadata.iter().map(|(k, v)| kv(k, v.clone())).collect();
    let mut w = TableWriter::parquet(f, batch.schema(), meta, path)?;
    w.write(batch, "table", path)?;
    w.finish(Vec::new(), path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use arrow_array::{Array, Float64Array, Int64Array, StringArray};

    #[test]
    fn csv_columns_get_the_narrowest_type_and_empty_cells_are_null() {
        let b = csv_text_to_batch("n,x,s,e\n1,0.5,a,\n2,3,b,\n").unwrap();
        let s = b.schema();
        let types: Vec<_> = s.fields().iter().map(|f| f.data_type().clone()).collect();
        assert_eq!(
            types,
            [
                DataType::Int64,
                DataType::Float64,
                DataType::Utf8,
                DataType::Int64
            ]
        );
        let x = b.column(1).as_any().downcast_ref::<Float64Array>().unwrap();
        assert_eq!(x.value(1), 3.0);
        let n = b.column(0).as_any().downcast_ref::<Int64Array>().unwrap();
        assert_eq!(n.value(1), 2);
        let st = b.column(2).as_any().downcast_ref::<StringArray>().unwrap();
        assert_eq!(st.value(0), "a");
        assert_eq!(b.column(3).null_count(), 2);
        assert!(csv_text_to_batch("a,b\n1\n").is_err());
    }

    #[test]
    fn a_parquet_table_reads_back_equal() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.parquet");
        let b = csv_text_to_batch("n,x,s\n1,0.5,a\n2,NaN,b\n").unwrap();
        write_parquet(&p, &b, &[("k", "v".into())]).unwrap();
        assert!(!crate::write::partial_of(&p).exists());
        let f = std::fs::File::open(&p).unwrap();
        let r = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(f)
            .unwrap()
            .build()
            .unwrap();
        let back: Vec<RecordBatch> = r.collect::<Result<_, _>>().unwrap();
        assert_eq!(back.len(), 1);
        assert_eq!(back[0].schema().fields(), b.schema().fields());
        assert_eq!(back[0].column(0).as_ref(), b.column(0).as_ref());
        assert_eq!(back[0].column(2).as_ref(), b.column(2).as_ref());
    }
}
