//! Records to and from Parquet through polars. A record type's serde form (an object of
//! numbers, strings, booleans and nulls) is the schema: each field becomes a column whose type
//! follows the Rust type (f64 -> Float64, integers -> Int64, String -> String, Option -> nulls),
//! so no column list is kept by hand.

use std::fs::File;
use std::path::Path;

use polars::prelude::*;
use serde::de::DeserializeOwned;
use serde::Serialize;
use serde_json::{Map, Value};

use crate::experiment::ExperimentError;

fn err(path: &Path, e: impl std::fmt::Display) -> ExperimentError {
    ExperimentError::Results(format!("{}: {e}", path.display()))
}

/// The records as a data frame, one row each.
pub fn to_frame<T: Serialize>(records: &[T]) -> PolarsResult<DataFrame> {
    let rows: Vec<Map<String, Value>> = records
        .iter()
        .map(|r| match serde_json::to_value(r) {
            Ok(Value::Object(m)) => Ok(m),
            _ => Err(PolarsError::ComputeError("a record must serialise to an object".into())),
        })
        .collect::<PolarsResult<_>>()?;
    let mut names: Vec<&String> = Vec::new();
    for row in &rows {
        for k in row.keys() {
            if !names.contains(&k) {
                names.push(k);
            }
        }
    }
    let columns = names
        .iter()
        .map(|name| {
            let values: Vec<&Value> = rows.iter().map(|r| r.get(*name).unwrap_or(&Value::Null)).collect();
            column(name, &values)
        })
        .collect();
    DataFrame::new(rows.len(), columns)
}

fn column(name: &str, values: &[&Value]) -> Column {
    let name = PlSmallStr::from(name);
    let all = |f: fn(&Value) -> bool| values.iter().all(|v| v.is_null() || f(v));
    if values.iter().all(|v| v.is_null()) {
        Column::new(name, values.iter().map(|_| None::<f64>).collect::<Vec<_>>())
    } else if all(|v| v.is_i64() || v.is_u64()) {
        Column::new(name, values.iter().map(|v| v.as_i64()).collect::<Vec<_>>())
    } else if all(Value::is_number) {
        Column::new(name, values.iter().map(|v| v.as_f64()).collect::<Vec<_>>())
    } else if all(Value::is_boolean) {
        Column::new(name, values.iter().map(|v| v.as_bool()).collect::<Vec<_>>())
    } else {
        let text = |v: &Value| match v {
            Value::Null => None,
            Value::String(s) => Some(s.clone()),
            other => Some(other.to_string()),
        };
        Column::new(name, values.iter().map(|v| text(v)).collect::<Vec<_>>())
    }
}

/// The rows of a data frame as records (null cells are left out, so `Option` fields read
/// `None` and a column a record type lacks is ignored).
pub fn from_frame<T: DeserializeOwned>(df: &DataFrame) -> Result<Vec<T>, String> {
    (0..df.height())
        .map(|i| {
            let mut row = Map::new();
            for c in df.columns() {
                let v = match c.get(i).map_err(|e| e.to_string())? {
                    AnyValue::Null => continue,
                    AnyValue::Boolean(b) => Value::from(b),
                    AnyValue::Int64(x) => Value::from(x),
                    AnyValue::Int32(x) => Value::from(x),
                    AnyValue::UInt64(x) => Value::from(x),
                    AnyValue::UInt32(x) => Value::from(x),
                    AnyValue::Float64(x) => Value::from(x),
                    AnyValue::Float32(x) => Value::from(x),
                    AnyValue::String(s) => Value::from(s),
                    AnyValue::StringOwned(s) => Value::from(s.as_str()),
                    other => Value::from(other.to_string()),
                };
                row.insert(c.name().to_string(), v);
            }
            serde_json::from_value(Value::Object(row)).map_err(|e| format!("row {i}: {e}"))
        })
        .collect()
}

/// Reads a Parquet file into a data frame.
pub fn read_frame(path: &Path) -> Result<DataFrame, ExperimentError> {
    let file = File::open(path).map_err(|e| err(path, e))?;
    ParquetReader::new(file).finish().map_err(|e| err(path, e))
}

/// Reads the records of a Parquet file.
pub fn read<T: DeserializeOwned>(path: &Path) -> Result<Vec<T>, ExperimentError> {
    from_frame(&read_frame(path)?).map_err(|e| err(path, e))
}

/// Writes the records (replacing the file atomically: a crash leaves the old or the new one).
pub fn write<T: Serialize>(path: &Path, records: &[T]) -> Result<(), ExperimentError> {
    let mut df = to_frame(records).map_err(|e| err(path, e))?;
    let tmp = path.with_extension("parquet.tmp");
    let file = File::create(&tmp).map_err(|e| err(&tmp, e))?;
    ParquetWriter::new(file).finish(&mut df).map_err(|e| err(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| err(path, e))
}
