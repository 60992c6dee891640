//! Hard labels, soft distributions, the guidance loss and the label agreement.

use crate::convert::{flat, opt_vec, to_array};
use crate::errors::{guarded, py_error, IntoPyResult};
use crate::layout::PyActionLayout;
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArrayDyn};
use prigo_core::labels::agreement::label_agreement as core_agreement;
use prigo_core::labels::primitive::{self, Taxonomy, Thresholds};
use prigo_core::labels::scores::ScoreVariant;
use prigo_core::labels::soft::{self, Objective, SoftConfig};
use prigo_core::shape::ChunkShape;
use pyo3::prelude::*;

/// Thresholds from an optional (trans, rot, grip) triple.
pub fn thresholds(py: Python<'_>, t: Option<(f64, f64, f64)>) -> PyResult<Option<Thresholds>> {
    t.map(|(a, b, c)| Thresholds::new(a, b, c).py_err(py)).transpose()
}

/// The soft-classification config shared by the loss functions and `Guidance`.
pub fn soft_config(
    py: Python<'_>,
    layout: &PyActionLayout,
    taxonomy: &str,
    scores: &str,
    temperature: f64,
    thr: Option<(f64, f64, f64)>,
) -> PyResult<SoftConfig> {
    let scores = ScoreVariant::parse(scores, thresholds(py, thr)?).py_err(py)?;
    SoftConfig::new(layout.inner.clone(), Taxonomy::parse(taxonomy).py_err(py)?, scores, temperature).py_err(py)
}

/// (B, H, A) of a 3-D chunk.
pub fn chunk_shape(shape: &[usize]) -> ChunkShape {
    ChunkShape {
        batch: shape[0],
        horizon: shape[1],
        dim: shape[2],
    }
}

/// Hard labels (Eq. 2) of B x T x A actions; returns B x T uint8 class ids.
#[pyfunction]
#[pyo3(signature = (actions, *, trans, rot, grip, layout, taxonomy, prev_width=None))]
pub fn hard_labels<'py>(
    py: Python<'py>,
    actions: PyReadonlyArrayDyn<'py, f64>,
    trans: f64,
    rot: f64,
    grip: f64,
    layout: &PyActionLayout,
    taxonomy: &str,
    prev_width: Option<PyReadonlyArrayDyn<'py, f64>>,
) -> PyResult<Bound<'py, PyAny>> {
    guarded(py, || {
        let a = flat(py, "actions", &actions, &[3])?;
        let thr = Thresholds::new(trans, rot, grip).py_err(py)?;
        let tax = Taxonomy::parse(taxonomy).py_err(py)?;
        let pw = opt_vec(py, "prev_width", prev_width)?;
        if a.shape[2] != layout.inner.dim {
            return Err(py_error(
                py,
                "ShapeError",
                format!("actions: expected (B, T, {}) for the layout, got {:?}", layout.inner.dim, a.shape),
            ));
        }
        let labels = primitive::hard_labels(&layout.inner, &thr, tax, &a.data, a.shape[0], a.shape[1], pw.as_deref()).py_err(py)?;
        Ok(PyArray1::from_vec(py, labels).reshape([a.shape[0], a.shape[1]])?.into_any())
    })
}

/// Soft distributions softmax(f(a) / temperature) of a B x H x A chunk: B x H x C.
#[pyfunction]
#[pyo3(signature = (chunk, *, prev_width, temperature, layout, taxonomy, scores, thresholds=None))]
#[allow(clippy::too_many_arguments)]
pub fn soft_distribution<'py>(
    py: Python<'py>,
    chunk: PyReadonlyArrayDyn<'py, f64>,
    prev_width: PyReadonlyArrayDyn<'py, f64>,
    temperature: f64,
    layout: &PyActionLayout,
    taxonomy: &str,
    scores: &str,
    thresholds: Option<(f64, f64, f64)>,
) -> PyResult<Bound<'py, PyAny>> {
    guarded(py, || {
        let cfg = soft_config(py, layout, taxonomy, scores, temperature, thresholds)?;
        let c = flat(py, "chunk", &chunk, &[3])?;
        let pw = flat(py, "prev_width", &prev_width, &[1])?;
        let shape = chunk_shape(&c.shape);
        let p = soft::soft_distribution(&cfg, shape, &c.data, &pw.data).py_err(py)?;
        to_array(py, p, &[shape.batch, shape.horizon, cfg.n_classes()])
    })
}

/// Guidance loss per batch element and its gradient with respect to the chunk.
#[pyfunction]
#[pyo3(signature = (chunk, target, *, prev_width, temperature, layout, taxonomy, scores, thresholds=None))]
#[allow(clippy::too_many_arguments)]
pub fn guidance_loss_grad<'py>(
    py: Python<'py>,
    chunk: PyReadonlyArrayDyn<'py, f64>,
    target: PyReadonlyArrayDyn<'py, f64>,
    prev_width: PyReadonlyArrayDyn<'py, f64>,
    temperature: f64,
    layout: &PyActionLayout,
    taxonomy: &str,
    scores: &str,
    thresholds: Option<(f64, f64, f64)>,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    guarded(py, || {
        let cfg = soft_config(py, layout, taxonomy, scores, temperature, thresholds)?;
        let c = flat(py, "chunk", &chunk, &[3])?;
        let t = flat(py, "target", &target, &[2, 3])?;
        let pw = flat(py, "prev_width", &prev_width, &[1])?;
        let shape = chunk_shape(&c.shape);
        let obj = Objective::new(cfg, shape, t.data, pw.data).py_err(py)?;
        let (loss, grad) = soft::loss_grad(&obj, &c.data).py_err(py)?;
        Ok((to_array(py, loss, &[shape.batch])?, to_array(py, grad, &c.shape)?))
    })
}

/// Fraction of random off-threshold actions whose soft argmax equals the hard label.
#[pyfunction]
#[pyo3(signature = (*, trans, rot, grip, layout, taxonomy, scores, temperature, n=20000, margin=0.1, seed=0))]
#[allow(clippy::too_many_arguments)]
pub fn label_agreement(
    py: Python<'_>,
    trans: f64,
    rot: f64,
    grip: f64,
    layout: &PyActionLayout,
    taxonomy: &str,
    scores: &str,
    temperature: f64,
    n: usize,
    margin: f64,
    seed: u64,
) -> PyResult<f64> {
    guarded(py, || {
        let thr = Thresholds::new(trans, rot, grip).py_err(py)?;
        let cfg = soft_config(py, layout, taxonomy, scores, temperature, Some((trans, rot, grip)))?;
        core_agreement(&cfg, &thr, n, margin, seed).py_err(py)
    })
}

/// Class names of a taxonomy, in id order.
#[pyfunction]
pub fn class_names(py: Python<'_>, taxonomy: &str) -> PyResult<Vec<&'static str>> {
    Ok(Taxonomy::parse(taxonomy).py_err(py)?.class_names().to_vec())
}
