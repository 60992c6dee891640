//! The paired tests' statistics: comparisons, Holm's adjustment, power and sample size.

use crate::errors::{guarded, IntoPyResult};
use crate::tables::read;
use prigo_core::report::family::{Comparison, DEFAULT_PRIMARY};
use prigo_core::report::power;
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// The canonical form of a comparison `POLICY ARM vs BASE on SCOPE`; raises ConfigError
/// naming what is wrong.
///
///     >>> from prigo_harness import _core
///     >>> _core.parse_comparison("fp  pg/full vs nopg on average")
///     'fp pg vs nopg on average'
#[pyfunction]
pub fn parse_comparison(py: Python<'_>, comparison: &str) -> PyResult<String> {
    Ok(Comparison::parse(comparison).py_err(py)?.to_string())
}

/// The paper's primary comparisons (Table 1's, Table 3's).
#[pyfunction]
pub fn default_primary() -> Vec<&'static str> {
    DEFAULT_PRIMARY.to_vec()
}

/// The exact paired test of `comparison` on the records file at `records`: a dict of
/// pairs, won, lost, p, discordance and mde (the effect the pairs detect at 80% power,
/// None where none is).
#[pyfunction]
pub fn paired_test<'py>(py: Python<'py>, records: &str, comparison: &str) -> PyResult<Bound<'py, PyDict>> {
    let t = guarded(py, || {
        let c = Comparison::parse(comparison).py_err(py)?;
        Ok(c.test(&read(records).py_err(py)?))
    })?;
    let d = PyDict::new(py);
    d.set_item("comparison", t.comparison.to_string())?;
    d.set_item("pairs", t.pairs)?;
    d.set_item("won", t.won)?;
    d.set_item("lost", t.lost)?;
    d.set_item("p", t.p)?;
    d.set_item("discordance", t.discordance())?;
    d.set_item("mde", t.mde())?;
    Ok(d)
}

/// Holm's step-down adjusted p-values of one family, in the input's order.
#[pyfunction]
pub fn holm(py: Python<'_>, p: Vec<f64>) -> PyResult<Vec<f64>> {
    power::holm(&p).py_err(py)
}

/// Power of the two-sided exact McNemar test on `n` pairs with discordance `d` and
/// success-rate difference `e`, at level `alpha`.
#[pyfunction]
#[pyo3(signature = (n, d, e, alpha=0.05))]
pub fn mcnemar_power(py: Python<'_>, n: u64, d: f64, e: f64, alpha: f64) -> PyResult<f64> {
    guarded(py, || power::mcnemar_power(n, d, e, alpha).py_err(py))
}

/// The smallest difference `n` pairs with discordance `d` detect with `power` at level
/// `alpha`, or None.
#[pyfunction]
#[pyo3(signature = (n, d, alpha=0.05, power=0.8))]
pub fn minimum_detectable_effect(py: Python<'_>, n: u64, d: f64, alpha: f64, power: f64) -> PyResult<Option<f64>> {
    guarded(py, || power::minimum_detectable_effect(n, d, alpha, power).py_err(py))
}

/// The fewest pairs (up to `max_pairs`) at which effect `e` at discordance `d` reaches
/// `power` at level `alpha`, or None beyond `max_pairs`.
#[pyfunction]
#[pyo3(signature = (e, d, alpha=0.05, power=0.8, max_pairs=100_000))]
pub fn pairs_needed(py: Python<'_>, e: f64, d: f64, alpha: f64, power: f64, max_pairs: u64) -> PyResult<Option<u64>> {
    guarded(py, || power::pairs_needed(e, d, alpha, power, max_pairs).py_err(py))
}
