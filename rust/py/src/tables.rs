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
        let recs = parse_records(&text).py_err(py)?;
        let tables = build_tables(&recs);
        core_write(&tables, Path::new(out_dir)).py_err(py)?;
        Ok(tables.iter().map(|t| t.markdown()).collect::<Vec<_>>().join("\n"))
    })
}

/// The 95% Wilson score interval of `k` successes in `n` trials, as the tables use it
/// ((0, 1) when n = 0).
#[pyfunction]
pub fn wilson_interval(k: u64, n: u64) -> (f64, f64) {
    prigo_core::report::stats::wilson(k, n, prigo_core::report::stats::Z95)
}
