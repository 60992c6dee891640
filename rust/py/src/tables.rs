//! Result tables from a records file.

use crate::errors::{guarded, IntoPyResult};
use prigo_core::report::records::parse_records;
use prigo_core::report::tables::{build_tables, write_tables as core_write};
use prigo_core::Error;
use pyo3::prelude::*;
use std::path::Path;

/// Reads the JSON-lines records at `records`, writes every table as CSV plus
/// `tables.md` and `tables.json` into `out_dir`, and returns the Markdown.
#[pyfunction]
pub fn write_tables(py: Python<'_>, records: &str, out_dir: &str) -> PyResult<String> {
    guarded(py, || {
        let text = std::fs::read_to_string(records).map_err(|e| Error::Records(format!("{records}: {e}"))).py_err(py)?;
        // Name the file as well as the line.
        let recs = parse_records(&text)
            .map_err(|e| match e {
                Error::Records(m) => Error::Records(format!("{records}: {m}")),
                other => other,
            })
            .py_err(py)?;
        let tables = build_tables(&recs);
        core_write(&tables, Path::new(out_dir)).py_err(py)?;
        Ok(tables.iter().map(|t| t.markdown()).collect::<Vec<_>>().join("\n"))
    })
}
