//! Small flat parquet tables (per-frame scores and weights) for outputs that
//! users load with pandas/pyarrow beside their dataset.

use std::fs::File;
use std::path::Path;
use std::sync::Arc;

use arrow_array::{ArrayRef, BooleanArray, Float32Array, Int64Array, RecordBatch, StringArray};
use arrow_schema::{DataType, Field, Schema};
use parquet::arrow::ArrowWriter;
use parquet::basic::Compression;
use parquet::file::properties::WriterProperties;

use crate::error::{DataError, Result};

/// One column of a flat table.
pub enum Column {
    /// 64-bit integers.
    Int64(Vec<i64>),
    /// 32-bit floats.
    Float32(Vec<f32>),
    /// Strings.
    Utf8(Vec<String>),
    /// Booleans.
    Bool(Vec<bool>),
}

/// Write `columns` (all the same length) to a snappy parquet file at `path`.
pub fn write_parquet(path: &Path, columns: Vec<(&str, Column)>) -> Result<()> {
    write_parquet_with_metadata(path, columns, &[])
}

/// [`write_parquet`] with file key-value metadata (pyarrow shows it as the
/// schema's `metadata`).
pub fn write_parquet_with_metadata(
    path: &Path,
    columns: Vec<(&str, Column)>,
    metadata: &[(&str, String)],
) -> Result<()> {
    let mut fields = Vec::new();
    let mut arrays: Vec<ArrayRef> = Vec::new();
    for (name, col) in columns {
        let (dt, a): (DataType, ArrayRef) = match col {
            Column::Int64(v) => (DataType::Int64, Arc::new(Int64Array::from(v))),
            Column::Float32(v) => (DataType::Float32, Arc::new(Float32Array::from(v))),
            Column::Utf8(v) => (DataType::Utf8, Arc::new(StringArray::from(v))),
            Column::Bool(v) => (DataType::Boolean, Arc::new(BooleanArray::from(v))),
        };
        fields.push(Field::new(name, dt, false));
        arrays.push(a);
    }
    let ctx = || format!("writing {}", path.display());
    let schema = Schema::new(fields).with_metadata(
        metadata
            .iter()
            .map(|(k, v)| (k.to_string(), v.clone()))
            .collect::<std::collections::HashMap<String, String>>(),
    );
    let batch =
        RecordBatch::try_new(Arc::new(schema), arrays).map_err(|e| DataError::runtime(ctx(), e))?;
    let f = File::create(path).map_err(|e| DataError::io(ctx(), e))?;
    let props = WriterProperties::builder()
        .set_compression(Compression::SNAPPY)
        .build();
    let mut w = ArrowWriter::try_new(f, batch.schema(), Some(props))
        .map_err(|e| DataError::runtime(ctx(), e))?;
    w.write(&batch).map_err(|e| DataError::runtime(ctx(), e))?;
    w.close().map_err(|e| DataError::runtime(ctx(), e))?;
    Ok(())
}
