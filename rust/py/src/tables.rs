//! Result tables from a records file.

use crate::errors::{guarded, IntoPyResult};
use prigo_core::report::family::{Comparison, DEFAULT_PRIMARY};
use prigo_core::report::records::parse_records;
use prigo_core::report::tables::{build_tables_with, loss_rise_warnings as core_warnings, write_tables as core_write};
use prigo_core::Error;
use pyo3::prelude::*;
use std::path::Path;

/// Reads the JSON-lines records at `records`, writes every table as CSV plus
/// `tables.md` and `tables.json` into `out_dir`, and returns the Markdown. `primary`
/// names the tables' primary comparisons (`POLICY ARM vs BASE on SCOPE`; None: the
/// paper's, `DEFAULT_PRIMARY`); every other test is Holm-adjusted in its table's family.
#[pyfunction]
#[pyo3(signature = (records, out_dir, primary=None))]
pub fn write_tables(py: Python<'_>, records: &str, out_dir: &str, primary: Option<Vec<String>>) -> PyResult<String> {
    guarded(py, || {
        let recs = read(records).py_err(py)?;
        let names = primary.unwrap_or_else(|| DEFAULT_PRIMARY.iter().map(|s| s.to_string()).collect());
        let primary = names.iter().map(|c| Comparison::parse(c)).collect::<prigo_core::Result<Vec<_>>>().py_err(py)?;
        let tables = build_tables_with(&recs, &primary).py_err(py)?;
        core_write(&tables, Path::new(out_dir)).py_err(py)?;
        Ok(tables.iter().map(|t| t.markdown()).collect::<Vec<_>>().join("\n"))
    })
}

/// One warning line per guided cell of the records at `records` in which more than
/// `fraction` of the updates raised the guidance loss (the aggregation of the
/// guided_steps table).
#[pyfunction]
pub fn loss_rise_warnings(py: Python<'_>, records: &str, fraction: f64) -> PyResult<Vec<String>> {
    guarded(py, || Ok(core_warnings(&read(records).py_err(py)?, fraction)))
}

/// The records of the file at `path`; an error names the file as well as the line.
pub fn read(path: &str) -> prigo_core::Result<Vec<prigo_core::report::records::EpisodeRecord>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::Records(format!("{path}: {e}")))?;
    parse_records(&text).map_err(|e| match e {
        Error::Records(m) => Error::Records(format!("{path}: {m}")),
        other => other,
    })
}
