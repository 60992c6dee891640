//! The core's episode-record schema: checking a line before it is written, and reading
//! a records file the way the tables do.

use crate::errors::{guarded, IntoPyResult};
use prigo_core::report::records;
use pyo3::prelude::*;

/// Checks one records line (a JSON object, no newline) against the schema; raises
/// RecordsError naming the field when it does not match.
#[pyfunction]
pub fn check_record(py: Python<'_>, line: &str) -> PyResult<()> {
    guarded(py, || records::check_record(line).map(|_| ()).py_err(py))
}

/// The records of a JSON-lines text as the tables see them, each as its original line:
/// a torn last line is dropped, a later record with the same key replaces an earlier one
/// in its place, and any other bad line raises RecordsError naming the line and field.
#[pyfunction]
pub fn parse_records(py: Python<'_>, text: &str) -> PyResult<Vec<String>> {
    guarded(py, || Ok(records::parse_lines(text).py_err(py)?.into_iter().map(|(line, _)| line.to_string()).collect()))
}

/// Adds the schema's constants to the module.
pub fn add_constants(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("RECORD_SCHEMA_VERSION", records::RECORD_SCHEMA_VERSION)?;
    m.add("CHAIN_LENGTH", records::CHAIN_LENGTH)?;
    m.add("ARMS", records::ARMS.to_vec())
}
