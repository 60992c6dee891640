//! Maps core errors onto `prigo_harness.errors` and keeps Rust panics out of Python.

use prigo_core::Error;
use pyo3::prelude::*;
use std::panic::{catch_unwind, AssertUnwindSafe};

/// Builds an instance of `prigo_harness.errors.<class>` carrying `message`.
pub fn py_error(py: Python<'_>, class: &str, message: String) -> PyErr {
    let made = py
        .import("prigo_harness.errors")
        .and_then(|m| m.getattr(class))
        .and_then(|cls| cls.call1((message.clone(),)));
    match made {
        Ok(instance) => PyErr::from_value(instance),
        // The package is always importable next to its extension; fall back anyway.
        Err(_) => pyo3::exceptions::PyRuntimeError::new_err(message),
    }
}

/// The Python class of each core error variant.
pub fn class_of(err: &Error) -> &'static str {
    match err {
        Error::Config(_) => "ConfigError",
        Error::Shape { .. } => "ShapeError",
        Error::NonFinite { .. } => "NonFiniteError",
        Error::Denoiser { .. } => "DenoiserError",
        Error::Records(_) => "RecordsError",
        Error::Checkpoint(_) => "CheckpointError",
        Error::Simulation(_) => "SimulationError",
    }
}

pub fn to_py(py: Python<'_>, err: Error) -> PyErr {
    py_error(py, class_of(&err), err.to_string())
}

/// Extension trait: `core_result.py_err(py)?`.
pub trait IntoPyResult<T> {
    fn py_err(self, py: Python<'_>) -> PyResult<T>;
}

impl<T> IntoPyResult<T> for prigo_core::Result<T> {
    fn py_err(self, py: Python<'_>) -> PyResult<T> {
        self.map_err(|e| to_py(py, e))
    }
}

/// Runs `f`, turning a Rust panic into `prigo_harness.errors.InternalError`.
pub fn guarded<T>(py: Python<'_>, f: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(payload) => {
            let what = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            Err(py_error(py, "InternalError", format!("internal error in prigo core: {what}")))
        }
    }
}

