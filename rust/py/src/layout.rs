//! `ActionLayout`: where translation, rotation and gripper sit in an action.

use crate::errors::IntoPyResult;
use prigo_core::labels::layout::{ActionLayout, GripperConvention};
use prigo_core::labels::primitive::Taxonomy;
use pyo3::prelude::*;

/// Where translation, rotation and gripper sit in an action vector.
///
/// `rotation=None` is a layout without rotation (Meta-World's 4-D actions): no action
/// is ever labelled a rotation class, and the soft distribution gives those classes 0.
///
/// Example:
///     >>> from prigo_harness.method import ActionLayout
///     >>> ActionLayout(gripper_convention="width").dim
///     7
///     >>> mw = ActionLayout.preset("metaworld")
///     >>> mw.dim, mw.rotation, mw.gripper, mw.forward, mw.has_rotation
///     (4, None, 3, 1, False)
#[pyclass(frozen, module = "prigo_harness._core", name = "ActionLayout")]
#[derive(Clone)]
pub struct PyActionLayout {
    pub inner: ActionLayout,
}

#[pymethods]
impl PyActionLayout {
    #[new]
    #[pyo3(signature = (*, dim=7, translation=(0, 1, 2), rotation=Some((3, 4, 5)), gripper=6, forward=0, gripper_convention="close_positive"))]
    fn new(
        py: Python<'_>,
        dim: usize,
        translation: (usize, usize, usize),
        rotation: Option<(usize, usize, usize)>,
        gripper: usize,
        forward: usize,
        gripper_convention: &str,
    ) -> PyResult<Self> {
        let inner = ActionLayout {
            dim,
            translation: [translation.0, translation.1, translation.2],
            rotation: rotation.map(|r| [r.0, r.1, r.2]),
            gripper,
            forward,
            gripper_convention: GripperConvention::parse(gripper_convention).py_err(py)?,
        };
        inner.validate().py_err(py)?;
        Ok(PyActionLayout { inner })
    }

    #[getter]
    fn dim(&self) -> usize {
        self.inner.dim
    }

    #[getter]
    fn translation(&self) -> (usize, usize, usize) {
        let t = self.inner.translation;
        (t[0], t[1], t[2])
    }

    /// A named layout: `libero` (the default) or `metaworld` (dx, dy, dz, effort; no
    /// rotation; effort +1 closes; forward = +y).
    #[staticmethod]
    fn preset(py: Python<'_>, name: &str) -> PyResult<Self> {
        Ok(PyActionLayout { inner: ActionLayout::preset(name).py_err(py)? })
    }

    #[getter]
    fn rotation(&self) -> Option<(usize, usize, usize)> {
        self.inner.rotation.map(|r| (r[0], r[1], r[2]))
    }

    #[getter]
    fn has_rotation(&self) -> bool {
        self.inner.has_rotation()
    }

    #[getter]
    fn gripper(&self) -> usize {
        self.inner.gripper
    }

    #[getter]
    fn forward(&self) -> usize {
        self.inner.forward
    }

    #[getter]
    fn gripper_convention(&self) -> &'static str {
        match self.inner.gripper_convention {
            GripperConvention::ClosePositive => "close_positive",
            GripperConvention::Width => "width",
        }
    }

    /// The class ids of `taxonomy` that can occur under this layout (all of them where
    /// the layout has rotation; Meta-World's has none, so no rotation class).
    ///
    ///     >>> ActionLayout.preset("metaworld").possible_classes("full")
    ///     [0, 1, 2, 3, 4]
    fn possible_classes(&self, py: Python<'_>, taxonomy: &str) -> PyResult<Vec<usize>> {
        Ok(Taxonomy::parse(taxonomy).py_err(py)?.possible_classes(&self.inner))
    }

    /// Gripper width of a gripper entry under this layout's convention.
    fn width(&self, g: f64) -> f64 {
        self.inner.gripper_convention.width(g)
    }

    fn __repr__(&self) -> String {
        format!(
            "ActionLayout(dim={}, translation={:?}, rotation={:?}, gripper={}, forward={}, gripper_convention={:?})",
            self.inner.dim,
            self.translation(),
            self.rotation(),
            self.inner.gripper,
            self.inner.forward,
            self.gripper_convention()
        )
    }
}
