//! A Python callable `f(sample: ndarray[B, H, A], t: float) -> ndarray[B, H, A]` as a
//! core `Denoiser`.

use numpy::{PyArray1, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use prigo_core::sampling::sampler::{Denoiser, DenoiserFailure};
use prigo_core::shape::ChunkShape;
use pyo3::prelude::*;

pub struct PyDenoiser<'py> {
    pub callable: Bound<'py, PyAny>,
    /// Hand the callback float32 arrays (what most policies run in) instead of float64.
    pub float32: bool,
    /// The Python exception of a failed call, re-raised as the cause of DenoiserError.
    pub error: Option<PyErr>,
}

impl<'py> PyDenoiser<'py> {
    fn call(&mut self, sample: &[f64], shape: ChunkShape, t: f64, out: &mut [f64]) -> PyResult<Result<(), String>> {
        let py = self.callable.py();
        let dims = [shape.batch, shape.horizon, shape.dim];
        // A fresh array per call: the callback owns it and may return it, so no borrow
        // of ours is ever alive while Python holds it.
        let arg = if self.float32 {
            PyArray1::from_vec(py, sample.iter().map(|v| *v as f32).collect()).reshape(dims)?.into_any()
        } else {
            PyArray1::from_vec(py, sample.to_vec()).reshape(dims)?.into_any()
        };
        let ret = self.callable.call1((arg, t))?;
        if let Ok(a) = ret.extract::<PyReadonlyArrayDyn<'_, f64>>() {
            if a.shape() != dims {
                return Ok(Err(format!("{:?}", a.shape())));
            }
            out.iter_mut().zip(a.as_array().iter()).for_each(|(o, v)| *o = *v);
        } else if let Ok(a) = ret.extract::<PyReadonlyArrayDyn<'_, f32>>() {
            if a.shape() != dims {
                return Ok(Err(format!("{:?}", a.shape())));
            }
            out.iter_mut().zip(a.as_array().iter()).for_each(|(o, v)| *o = *v as f64);
        } else {
            let kind = ret.get_type().name().map(|n| n.to_string()).unwrap_or_default();
            return Err(pyo3::exceptions::PyTypeError::new_err(format!(
                "a denoiser must return a float32 or float64 numpy array, got {kind}"
            )));
        }
        Ok(Ok(()))
    }
}

impl Denoiser for PyDenoiser<'_> {
    fn predict(&mut self, sample: &[f64], shape: ChunkShape, t: f64, out: &mut [f64]) -> Result<(), DenoiserFailure> {
        match self.call(sample, shape, t, out) {
            Ok(Ok(())) => Ok(()),
            Ok(Err(got)) => Err(DenoiserFailure::Shape(got)),
            Err(e) => {
                let msg = e.to_string();
                self.error = Some(e);
                Err(DenoiserFailure::Failed(msg))
            }
        }
    }
}
