//! numpy <-> Rust buffers. The Python layer (`prigo_harness.method`) hands over C-contiguous
//! float64 arrays; this module checks the number of dimensions and copies.

use crate::errors::py_error;
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;

/// A copied array: its shape and flat row-major values.
pub struct Flat {
    pub shape: Vec<usize>,
    pub data: Vec<f64>,
}

/// Copies `a`, which must have `ndims` dimensions (any of them when `ndims` is empty).
pub fn flat(py: Python<'_>, what: &str, a: &PyReadonlyArrayDyn<'_, f64>, ndims: &[usize]) -> PyResult<Flat> {
    let shape = a.shape().to_vec();
    if !ndims.is_empty() && !ndims.contains(&shape.len()) {
        let want: Vec<String> = ndims.iter().map(|n| format!("{n}-D")).collect();
        return Err(py_error(
            py,
            "ShapeError",
            format!("{what}: expected a {} array, got shape {shape:?}", want.join(" or ")),
        ));
    }
    let data = match a.as_slice() {
        Ok(s) => s.to_vec(),
        Err(_) => a.as_array().iter().copied().collect(),
    };
    Ok(Flat { shape, data })
}

/// A float64 ndarray of `shape` holding `data`.
pub fn to_array<'py>(py: Python<'py>, data: Vec<f64>, shape: &[usize]) -> PyResult<Bound<'py, PyAny>> {
    Ok(PyArray1::from_vec(py, data).reshape(shape.to_vec())?.into_any())
}

/// Optional per-batch vector: `None`, or B values.
pub fn opt_vec(py: Python<'_>, what: &str, a: Option<PyReadonlyArrayDyn<'_, f64>>) -> PyResult<Option<Vec<f64>>> {
    a.map(|a| flat(py, what, &a, &[1]).map(|f| f.data)).transpose()
}
