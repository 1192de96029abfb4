//! Arrow column ↔ f32 matrix conversion, tolerant of both encodings LeRobot
//! vectors come in: `FixedSizeList` (when the parquet carries the embedded
//! `ARROW:schema`) and plain `List` (when it does not).

use std::path::Path;

use arrow_array::cast::AsArray;
use arrow_array::types::{Float32Type, Int64Type};
use arrow_array::{Array, ArrayRef, RecordBatch};
use arrow_schema::DataType;

use crate::error::{DataError, Location, Result};

/// Flatten a per-frame column into frames × `dims` f32 values.
/// `first_episode` is used only to name the episode in errors.
pub fn column_to_f32(
    col: &dyn Array,
    dims: usize,
    file: &Path,
    field: &str,
    episode_of_row: &dyn Fn(usize) -> i64,
) -> Result<Vec<f32>> {
    let at = |row: usize| {
        Location::file(file)
            .episode(episode_of_row(row))
            .field(field)
    };
    if let Some(row) = first_null(col) {
        return Err(DataError::bad(at(row), format!("null value at row {row}")));
    }
    let (values, expected): (ArrayRef, usize) = match col.data_type() {
        DataType::FixedSizeList(_, n) => {
            let fsl = col.as_fixed_size_list();
            let n = *n as usize;
            if n != dims {
                return Err(DataError::bad(
                    at(0),
                    format!("column holds {n} values per frame but info.json declares {dims}"),
                ));
            }
            let values = fsl.values().slice(fsl.offset() * n, fsl.len() * n);
            (values, col.len() * n)
        }
        DataType::List(_) => {
            let list = col.as_list::<i32>();
            let offsets = list.value_offsets();
            check_list_lengths(offsets.iter().map(|&o| o as i64), dims, &at)?;
            let start = offsets[0] as usize;
            let end = offsets[list.len()] as usize;
            (list.values().slice(start, end - start), list.len() * dims)
        }
        DataType::LargeList(_) => {
            let list = col.as_list::<i64>();
            let offsets = list.value_offsets();
            check_list_lengths(offsets.iter().copied(), dims, &at)?;
            let start = offsets[0] as usize;
            let end = offsets[list.len()] as usize;
            (list.values().slice(start, end - start), list.len() * dims)
        }
        dt if dt.is_primitive() || *dt == DataType::Boolean => {
            if dims != 1 {
                return Err(DataError::bad(
                    at(0),
                    format!("column is a scalar ({dt}) but info.json declares {dims} dims"),
                ));
            }
            (col.slice(0, col.len()), col.len())
        }
        other => {
            return Err(DataError::bad(
                at(0),
                format!("unsupported column type {other} for a numeric feature"),
            ))
        }
    };
    if let Some(row) = first_null(values.as_ref()) {
        return Err(DataError::bad(
            at(row / dims.max(1)),
            format!("null element at frame row {}", row / dims.max(1)),
        ));
    }
    let as_f32 = arrow_select_cast(&values).map_err(|m| DataError::bad(at(0), m))?;
    let out = as_f32.as_primitive::<Float32Type>().values().to_vec();
    debug_assert_eq!(out.len(), expected);
    if let Some(i) = out.iter().position(|v| !v.is_finite()) {
        let row = i / dims.max(1);
        return Err(DataError::bad(
            at(row),
            format!(
                "non-finite value {} at row {row}, dim {}",
                out[i],
                i % dims.max(1)
            ),
        ));
    }
    Ok(out)
}

fn check_list_lengths(
    offsets: impl Iterator<Item = i64>,
    dims: usize,
    at: &dyn Fn(usize) -> Location,
) -> Result<()> {
    let mut prev = None;
    for (i, o) in offsets.enumerate() {
        if let Some(p) = prev {
            let len = (o - p) as usize;
            if len != dims {
                let row = i - 1;
                return Err(DataError::bad(
                    at(row),
                    format!("ragged list: row {row} has {len} values, expected {dims}"),
                ));
            }
        }
        prev = Some(o);
    }
    Ok(())
}

fn first_null(col: &dyn Array) -> Option<usize> {
    let nulls = col.logical_nulls()?;
    (0..col.len()).find(|&i| nulls.is_null(i))
}

fn arrow_select_cast(values: &ArrayRef) -> std::result::Result<ArrayRef, String> {
    if values.data_type() == &DataType::Float32 {
        return Ok(values.clone());
    }
    arrow_cast::cast(values, &DataType::Float32).map_err(|e| format!("cannot convert to f32: {e}"))
}

/// An Int64 column by name, with an error naming the file when it is missing.
pub fn int64_column(batch: &RecordBatch, name: &str, file: &Path) -> Result<Vec<i64>> {
    let col = batch.column_by_name(name).ok_or_else(|| {
        DataError::bad(
            Location::file(file).field(name),
            "required column is missing",
        )
    })?;
    if let Some(row) = first_null(col.as_ref()) {
        return Err(DataError::bad(
            Location::file(file).field(name),
            format!("null value at row {row}"),
        ));
    }
    let cast = arrow_cast::cast(col, &DataType::Int64).map_err(|e| {
        DataError::bad(
            Location::file(file).field(name),
            format!("expected integers: {e}"),
        )
    })?;
    Ok(cast.as_primitive::<Int64Type>().values().to_vec())
}
