//! The core's statistics: the tests and intervals the tables and the nightly trend use.

use crate::errors::IntoPyResult;
use prigo_core::error::check_finite;
use prigo_core::report::stats::{self, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, Z95};
use pyo3::prelude::*;

// pyo3 wants literal defaults; these fail the build if the core's constants move.
const _: () = assert!(BOOTSTRAP_RESAMPLES == 2000 && BOOTSTRAP_SEED == 0, "update bootstrap_mean_ci's signature");

/// The 95% Wilson score interval of `k` successes in `n` trials, as the tables use it
/// ((0, 1) when n = 0).
#[pyfunction]
pub fn wilson_interval(k: u64, n: u64) -> (f64, f64) {
    stats::wilson(k, n, Z95)
}

/// Exact two-sided McNemar p from the discordant pair counts: min(1, 2 P(X <= min(b, c)))
/// with X ~ Binomial(b + c, 1/2); 1 when b + c = 0.
#[pyfunction]
pub fn mcnemar_exact(b: u64, c: u64) -> f64 {
    stats::mcnemar_exact(b, c)
}

/// Two-sided Fisher exact p of `k1`/`n1` against `k2`/`n2` (ties within a relative 1e-7
/// count, as in R and SciPy); 1 when there are no trials.
#[pyfunction]
pub fn fisher_exact(py: Python<'_>, k1: u64, n1: u64, k2: u64, n2: u64) -> PyResult<f64> {
    stats::fisher_exact(k1, n1, k2, n2).py_err(py)
}

/// Two-sided p of Welch's z-test on the means of `a` and `b` (normal approximation): 1
/// when either has fewer than 2 values; with both variances 0, 1 for equal means and 0
/// otherwise.
#[pyfunction]
pub fn welch_z_p(py: Python<'_>, a: Vec<f64>, b: Vec<f64>) -> PyResult<f64> {
    stats::welch_z_p(&a, &b).py_err(py)
}

/// Percentile bootstrap 95% interval of the mean of `values` ((nan, nan) when empty).
#[pyfunction]
#[pyo3(signature = (values, n_boot=2000, seed=0))]
pub fn bootstrap_mean_ci(py: Python<'_>, values: Vec<f64>, n_boot: usize, seed: u64) -> PyResult<(f64, f64)> {
    check_finite("values", &values).py_err(py)?;
    Ok(stats::bootstrap_mean_ci(&values, n_boot, seed))
}
