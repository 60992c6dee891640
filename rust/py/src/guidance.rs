//! `Guidance`: PriGo's knobs plus the soft-classification config, validated once.

use crate::convert::{flat, to_array};
use crate::errors::{to_py, IntoPyResult};
use crate::layout::PyActionLayout;
use crate::soft::{chunk_shape, soft_config};
use prigo_core::labels::scores::ScoreVariant;
use prigo_core::labels::soft::{self, SoftConfig};
use prigo_core::sampling::guidance::{CheckedGuidanceConfig, EtaSchedule, GuidanceConfig};
use prigo_core::sampling::step_rule::StepRule;
use prigo_core::shape::Normalizer;
use pyo3::prelude::*;
use numpy::PyReadonlyArrayDyn;
use pyo3::types::PyDict;

/// The (trans, rot, grip) thresholds calibrated scores carry; None for the paper's.
fn thresholds_of(scores: &ScoreVariant) -> Option<(f64, f64, f64)> {
    match scores {
        ScoreVariant::Calibrated(t) => Some((t.trans, t.rot, t.grip)),
        ScoreVariant::Paper => None,
    }
}

/// Primitive guidance settings for `Sampler.sample`.
///
/// `scale`/`offset` map the sampler's normalized actions to physical units
/// (physical = normalized * scale + offset); labels and scores use physical units.
///
/// Example:
///     >>> from prigo_harness.method import Guidance
///     >>> Guidance(eta=0.05, temperature=0.5).eta
///     0.05
#[pyclass(frozen, module = "prigo_harness._core", name = "Guidance")]
#[derive(Clone)]
pub struct PyGuidance {
    pub config: CheckedGuidanceConfig,
    pub soft: SoftConfig,
    pub normalizer: Normalizer,
}

#[pymethods]
impl PyGuidance {
    // The defaults are the core's (`Guidance.defaults()`); pyo3 needs them as literals
    // here, and tests/test_stubs.py checks that they agree.
    #[new]
    #[pyo3(signature = (*, eta=0.05, eta_schedule="constant", window=(0.0, 1.0), repeats=1, clip_grad_norm=None,
        normalize_grad=false, dim_mask=None, track_loss_after=true, step_rule="raw", max_step=0.05, max_halvings=8, temperature=0.5, taxonomy="full", scores="paper", thresholds=None,
        layout=None, scale=None, offset=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        eta: f64,
        eta_schedule: &str,
        window: (f64, f64),
        repeats: usize,
        clip_grad_norm: Option<f64>,
        normalize_grad: bool,
        dim_mask: Option<Vec<bool>>,
        track_loss_after: bool,
        step_rule: &str,
        max_step: f64,
        max_halvings: usize,
        temperature: f64,
        taxonomy: &str,
        scores: &str,
        thresholds: Option<(f64, f64, f64)>,
        layout: Option<PyRef<'_, PyActionLayout>>,
        scale: Option<Vec<f64>>,
        offset: Option<Vec<f64>>,
    ) -> PyResult<Self> {
        let layout = PyActionLayout {
            inner: layout.map(|l| l.inner.clone()).unwrap_or_default(),
        };
        let dim = layout.inner.dim;
        let config = GuidanceConfig {
            eta,
            eta_schedule: EtaSchedule::parse(eta_schedule).py_err(py)?,
            window,
            repeats,
            clip_grad_norm,
            normalize_grad,
            dim_mask,
            track_loss_after,
            step_rule: StepRule::parse(step_rule).py_err(py)?,
            max_step,
            max_halvings,
        };
        let config = config.check().py_err(py)?;
        let soft = soft_config(py, &layout, taxonomy, scores, temperature, thresholds)?;
        let normalizer = Normalizer::new(scale.unwrap_or_else(|| vec![1.0; dim]), offset.unwrap_or_else(|| vec![0.0; dim])).py_err(py)?;
        // Check the dims now, not at the first sample.
        if normalizer.dim() != dim || config.get().dim_mask.as_ref().is_some_and(|m| m.len() != dim) {
            return Err(to_py(py, prigo_core::Error::shape("scale, offset and dim_mask", format!("({dim},) each"), "another length")));
        }
        Ok(PyGuidance { config, soft, normalizer })
    }

    /// Every constructor default, keyed by the keyword names, from the core's
    /// `GuidanceConfig::default()` and `SoftConfig::default()`; None where the default is
    /// None (`layout`: LIBERO's, `scale` / `offset`: the identity map).
    #[staticmethod]
    fn defaults(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
        let (g, s) = (GuidanceConfig::default(), SoftConfig::default());
        let d = PyDict::new(py);
        d.set_item("eta", g.eta)?;
        d.set_item("eta_schedule", g.eta_schedule.name())?;
        d.set_item("window", g.window)?;
        d.set_item("repeats", g.repeats)?;
        d.set_item("clip_grad_norm", g.clip_grad_norm)?;
        d.set_item("normalize_grad", g.normalize_grad)?;
        d.set_item("dim_mask", g.dim_mask)?;
        d.set_item("track_loss_after", g.track_loss_after)?;
        d.set_item("step_rule", g.step_rule.name())?;
        d.set_item("max_step", g.max_step)?;
        d.set_item("max_halvings", g.max_halvings)?;
        d.set_item("temperature", s.temperature)?;
        d.set_item("taxonomy", s.taxonomy.name())?;
        d.set_item("scores", s.scores.name())?;
        d.set_item("thresholds", thresholds_of(&s.scores))?;
        for none in ["layout", "scale", "offset"] {
            d.set_item(none, py.None())?;
        }
        Ok(d)
    }

    #[getter]
    fn eta(&self) -> f64 {
        self.config.get().eta
    }

    #[getter]
    fn temperature(&self) -> f64 {
        self.soft.temperature
    }

    #[getter]
    fn taxonomy(&self) -> &'static str {
        self.soft.taxonomy.name()
    }

    #[getter]
    fn scores(&self) -> &'static str {
        self.soft.scores.name()
    }

    #[getter]
    fn n_classes(&self) -> usize {
        self.soft.n_classes()
    }

    /// The soft distributions of a B x H x A chunk in physical units under these settings
    /// (temperature, taxonomy, scores, layout): B x H x C, as `soft_distribution`.
    #[pyo3(signature = (chunk, *, prev_width))]
    fn soft_distribution<'py>(
        &self,
        py: Python<'py>,
        chunk: PyReadonlyArrayDyn<'py, f64>,
        prev_width: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let c = flat(py, "chunk", &chunk, &[3])?;
        let pw = flat(py, "prev_width", &prev_width, &[1])?;
        let shape = chunk_shape(&c.shape);
        let p = soft::soft_distribution(&self.soft, shape, &c.data, &pw.data).py_err(py)?;
        to_array(py, p, &[shape.batch, shape.horizon, self.soft.n_classes()])
    }

    /// The same settings with another eta (e.g. eta = 0 for the unguided twin).
    fn with_eta(&self, py: Python<'_>, eta: f64) -> PyResult<Self> {
        let mut g = self.clone();
        let mut c = self.config.get().clone();
        c.eta = eta;
        g.config = c.check().py_err(py)?;
        Ok(g)
    }

    /// The same settings over another normalizer (physical = normalized * scale + offset),
    /// e.g. the one a policy's checkpoint carries.
    fn with_normalizer(&self, py: Python<'_>, scale: Vec<f64>, offset: Vec<f64>) -> PyResult<Self> {
        let dim = self.soft.layout.dim;
        if scale.len() != dim || offset.len() != dim {
            return Err(to_py(py, prigo_core::Error::shape("scale and offset", format!("({dim},) each"), format!("({},) and ({},)", scale.len(), offset.len()))));
        }
        let mut g = self.clone();
        g.normalizer = Normalizer::new(scale, offset).py_err(py)?;
        Ok(g)
    }

    /// Pickle support (process-pool workers receive the guidance): rebuilt from JSON.
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, (String,))> {
        let state = serde_json::json!({"config": self.config.get(), "soft": self.soft, "normalizer": self.normalizer});
        Ok((py.get_type::<PyGuidance>().getattr("_from_json")?, (state.to_string(),)))
    }

    #[staticmethod]
    fn _from_json(py: Python<'_>, state: &str) -> PyResult<Self> {
        #[derive(serde::Deserialize)]
        struct State {
            config: GuidanceConfig,
            soft: SoftConfig,
            normalizer: Normalizer,
        }
        let s: State = serde_json::from_str(state).map_err(|e| to_py(py, prigo_core::Error::config(format!("bad Guidance state: {e}"))))?;
        s.soft.validate().py_err(py)?;
        Ok(PyGuidance { config: s.config.check().py_err(py)?, soft: s.soft, normalizer: s.normalizer })
    }

    /// The thresholds (trans, rot, grip) of calibrated scores, else None.
    #[getter]
    fn thresholds(&self) -> Option<(f64, f64, f64)> {
        thresholds_of(&self.soft.scores)
    }

    fn __repr__(&self) -> String {
        format!(
            "Guidance(eta={}, taxonomy={:?}, scores={:?}, temperature={}, config={:?})",
            self.config.get().eta,
            self.soft.taxonomy.name(),
            self.soft.scores.name(),
            self.soft.temperature,
            self.config.get()
        )
    }
}
