//! `Sampler`: DDPM, DDIM or flow Euler over a Python denoiser, the loop in Rust.

use crate::convert::{flat, opt_vec, to_array};
use crate::denoiser::PyDenoiser;
use crate::errors::{guarded, to_py, IntoPyResult};
use crate::guidance::PyGuidance;
use numpy::PyReadonlyArrayDyn;
use prigo_core::labels::soft::Objective;
use prigo_core::sampling::ddim::Ddim;
use prigo_core::sampling::ddpm::Ddpm;
use prigo_core::sampling::flow::{FlowConvention, FlowEuler};
use prigo_core::sampling::guidance::{Guidance, StepStats};
use prigo_core::sampling::sampler::{sample, SampleOutput, Scheduler};
use prigo_core::sampling::schedule::{BetaSchedule, DiffusionConfig, PredictionType};
use prigo_core::shape::{ChunkShape, Normalizer};
use prigo_core::Error;
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// A diffusion or flow sampler. Build one with `Sampler.ddpm`, `Sampler.ddim` or
/// `Sampler.flow_euler`.
///
/// `prigo_harness.method.Sampler` wraps this class with dtype handling.
///
/// Example:
///     >>> from prigo_harness import _core
///     >>> s = _core.Sampler.flow_euler(steps=10)
///     >>> sample, stats = s.sample(lambda x, t: -x, batch=1, horizon=16, action_dim=7)
///     >>> sample.shape
///     (1, 16, 7)
#[pyclass(frozen, module = "prigo_harness._core", name = "Sampler")]
pub struct PySampler {
    scheduler: Box<dyn Scheduler + Send + Sync>,
    kind: &'static str,
    /// Time handed to the denoiser at each step, in loop order.
    times: Vec<f64>,
}

/// Whether the steps carry `loss_after` (the guidance's `track_loss_after`).
fn tracks_loss_after(s: &[StepStats]) -> bool {
    s.iter().all(|st| !st.loss_after.is_empty())
}

#[allow(clippy::too_many_arguments)]
fn diffusion_config(
    py: Python<'_>,
    num_train_timesteps: usize,
    beta_schedule: &str,
    beta_start: f64,
    beta_end: f64,
    prediction_type: &str,
    clip_sample: bool,
    clip_sample_range: f64,
    num_inference_steps: usize,
) -> PyResult<DiffusionConfig> {
    Ok(DiffusionConfig {
        num_train_timesteps,
        beta_schedule: BetaSchedule::parse(beta_schedule).py_err(py)?,
        beta_start,
        beta_end,
        prediction_type: PredictionType::parse(prediction_type).py_err(py)?,
        clip_sample,
        clip_sample_range,
        num_inference_steps,
    })
}

/// The guidance of one sampling call: `g`'s knobs over the objective of `target` and
/// `prev_width`, mapping samples to physical units with `normalizer`.
pub(crate) fn build_guidance(
    py: Python<'_>,
    g: &PyGuidance,
    shape: ChunkShape,
    target: Option<PyReadonlyArrayDyn<'_, f64>>,
    prev_width: Option<PyReadonlyArrayDyn<'_, f64>>,
    normalizer: Normalizer,
) -> PyResult<Guidance> {
    let t = target
        .map(|t| flat(py, "target", &t, &[2, 3]))
        .transpose()?
        .ok_or_else(|| to_py(py, Error::config("guidance needs a target distribution")))?;
    let pw = opt_vec(py, "prev_width", prev_width)?.ok_or_else(|| to_py(py, Error::config("guidance needs prev_width (one width per batch element)")))?;
    let obj = Objective::new(g.soft.clone(), shape, t.data, pw).py_err(py)?;
    Guidance::new(g.config.clone(), obj, normalizer).py_err(py)
}

/// What every network's `sample_chunk` binding shares: the initial noise and the
/// guidance from their Python arguments, `sample(init, guidance)` (the network's own
/// call), and the (B x H x A chunk, statistics) pair it returns to Python.
#[allow(clippy::too_many_arguments)]
pub(crate) fn chunk_from<'py>(
    py: Python<'py>,
    shape: ChunkShape,
    noise: Option<PyReadonlyArrayDyn<'py, f64>>,
    guidance: Option<&PyGuidance>,
    target: Option<PyReadonlyArrayDyn<'py, f64>>,
    prev_width: Option<PyReadonlyArrayDyn<'py, f64>>,
    normalizer: Normalizer,
    sample: impl FnOnce(Option<Vec<f64>>, Option<&Guidance>) -> prigo_core::Result<SampleOutput>,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyDict>)> {
    let init = crate::models::initial_noise(py, noise, shape)?;
    let guided = guidance.map(|g| build_guidance(py, g, shape, target, prev_width, normalizer)).transpose()?;
    let out = sample(init, guided.as_ref()).py_err(py)?;
    let stats = stats_dict(py, &out.stats, shape.batch)?;
    Ok((to_array(py, out.sample, &[shape.batch, shape.horizon, shape.dim])?, stats))
}

/// The guidance statistics of a run as a dict (`step`, `eta`: S values; `loss_before`,
/// `grad_norm`, `step_len`, `halvings`, `rejected` and, when tracked, `loss_after`:
/// S x B); empty without guidance.
pub(crate) fn stats_dict<'py>(py: Python<'py>, s: &[StepStats], batch: usize) -> PyResult<Bound<'py, PyDict>> {
    let stats = PyDict::new(py);
    let rows = |f: &dyn Fn(&StepStats) -> &Vec<f64>| -> Vec<f64> { s.iter().flat_map(|st| f(st).clone()).collect() };
    if !s.is_empty() {
        stats.set_item("step", s.iter().map(|st| st.step).collect::<Vec<_>>())?;
        stats.set_item("eta", to_array(py, s.iter().map(|st| st.eta).collect(), &[s.len()])?)?;
        stats.set_item("loss_before", to_array(py, rows(&|st| &st.loss_before), &[s.len(), batch])?)?;
        if tracks_loss_after(s) {
            stats.set_item("loss_after", to_array(py, rows(&|st| &st.loss_after), &[s.len(), batch])?)?;
        }
        stats.set_item("grad_norm", to_array(py, rows(&|st| &st.grad_norm), &[s.len(), batch])?)?;
        stats.set_item("step_len", to_array(py, rows(&|st| &st.step_len), &[s.len(), batch])?)?;
        let counts = |f: &dyn Fn(&StepStats) -> &Vec<u32>| -> Vec<f64> { s.iter().flat_map(|st| f(st).iter().map(|&c| f64::from(c))).collect() };
        stats.set_item("halvings", to_array(py, counts(&|st| &st.halvings), &[s.len(), batch])?)?;
        stats.set_item("rejected", to_array(py, counts(&|st| &st.rejected), &[s.len(), batch])?)?;
    }
    Ok(stats)
}

/// The constructor defaults of a DDPM or DDIM sampler over `cfg`, keyed by keyword.
fn diffusion_defaults<'py>(py: Python<'py>, cfg: &DiffusionConfig) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("num_train_timesteps", cfg.num_train_timesteps)?;
    d.set_item("beta_schedule", cfg.beta_schedule.name())?;
    d.set_item("beta_start", cfg.beta_start)?;
    d.set_item("beta_end", cfg.beta_end)?;
    d.set_item("prediction_type", cfg.prediction_type.name())?;
    d.set_item("clip_sample", cfg.clip_sample)?;
    d.set_item("clip_sample_range", cfg.clip_sample_range)?;
    d.set_item("num_inference_steps", cfg.num_inference_steps)?;
    Ok(d)
}

impl PySampler {
    fn wrap(scheduler: Box<dyn Scheduler + Send + Sync>, kind: &'static str) -> Self {
        let times = (0..scheduler.n_steps()).map(|i| scheduler.time(i)).collect();
        PySampler { scheduler, kind, times }
    }
}

// The constructors' defaults are the core's (`Sampler.defaults(kind)`); pyo3 needs them
// as literals, and tests/test_stubs.py checks that they agree.
#[pymethods]
impl PySampler {
    /// Every constructor default of `kind` ("ddpm", "ddim" or "flow_euler"), keyed by
    /// keyword, from the core: `DiffusionConfig::default()`, `Ddim::default_config()`,
    /// `FlowEuler::default()`.
    #[staticmethod]
    fn defaults<'py>(py: Python<'py>, kind: &str) -> PyResult<Bound<'py, PyDict>> {
        match kind {
            "ddpm" => diffusion_defaults(py, &DiffusionConfig::default()),
            "ddim" => diffusion_defaults(py, &Ddim::default_config()),
            "flow_euler" => {
                let (f, d) = (FlowEuler::default(), PyDict::new(py));
                d.set_item("steps", f.steps)?;
                d.set_item("convention", f.convention.name())?;
                Ok(d)
            }
            _ => Err(to_py(py, Error::unknown("sampler kind", kind, &["ddpm", "ddim", "flow_euler"]))),
        }
    }

    /// DDPM (diffusers' DDPMScheduler, fixed-small variance).
    #[staticmethod]
    #[pyo3(signature = (*, num_train_timesteps=100, beta_schedule="squaredcos_cap_v2", beta_start=1e-4, beta_end=0.02,
        prediction_type="epsilon", clip_sample=true, clip_sample_range=1.0, num_inference_steps=100))]
    #[allow(clippy::too_many_arguments)]
    fn ddpm(
        py: Python<'_>,
        num_train_timesteps: usize,
        beta_schedule: &str,
        beta_start: f64,
        beta_end: f64,
        prediction_type: &str,
        clip_sample: bool,
        clip_sample_range: f64,
        num_inference_steps: usize,
    ) -> PyResult<Self> {
        let cfg = diffusion_config(py, num_train_timesteps, beta_schedule, beta_start, beta_end, prediction_type, clip_sample, clip_sample_range, num_inference_steps)?;
        Ok(Self::wrap(Box::new(Ddpm::new(cfg).py_err(py)?), "ddpm"))
    }

    /// Deterministic DDIM (eta = 0, diffusers' DDIMScheduler).
    #[staticmethod]
    #[pyo3(signature = (*, num_train_timesteps=100, beta_schedule="squaredcos_cap_v2", beta_start=1e-4, beta_end=0.02,
        prediction_type="epsilon", clip_sample=true, clip_sample_range=1.0, num_inference_steps=10))]
    #[allow(clippy::too_many_arguments)]
    fn ddim(
        py: Python<'_>,
        num_train_timesteps: usize,
        beta_schedule: &str,
        beta_start: f64,
        beta_end: f64,
        prediction_type: &str,
        clip_sample: bool,
        clip_sample_range: f64,
        num_inference_steps: usize,
    ) -> PyResult<Self> {
        let cfg = diffusion_config(py, num_train_timesteps, beta_schedule, beta_start, beta_end, prediction_type, clip_sample, clip_sample_range, num_inference_steps)?;
        Ok(Self::wrap(Box::new(Ddim::new(cfg).py_err(py)?), "ddim"))
    }

    /// Forward Euler over a velocity field; `convention` is "noise_at_zero" (the
    /// paper's) or "noise_at_one" (LeRobot / openpi).
    #[staticmethod]
    #[pyo3(signature = (*, steps=10, convention="noise_at_zero"))]
    fn flow_euler(py: Python<'_>, steps: usize, convention: &str) -> PyResult<Self> {
        let conv = FlowConvention::parse(convention).py_err(py)?;
        Ok(Self::wrap(Box::new(FlowEuler::new(steps, conv).py_err(py)?), "flow_euler"))
    }

    #[getter]
    fn kind(&self) -> &'static str {
        self.kind
    }

    #[getter]
    fn n_steps(&self) -> usize {
        self.times.len()
    }

    /// The times handed to the denoiser, in loop order.
    #[getter]
    fn times(&self) -> Vec<f64> {
        self.times.clone()
    }

    /// Runs the whole sampling loop in Rust, calling `denoiser(sample, t)` once per
    /// step. Returns `(sample, stats)`: the final B x H x A sample (float64) and a dict
    /// of guidance statistics (`step`, `eta`: S values; `loss_before`, `grad_norm`,
    /// `step_len`, `halvings`, `rejected` and, with `track_loss_after`, `loss_after`:
    /// S x B), empty without guidance.
    #[pyo3(signature = (denoiser, *, batch, horizon, action_dim, noise=None, seed=0, guidance=None, target=None,
        prev_width=None, float32=true))]
    #[allow(clippy::too_many_arguments)]
    fn sample<'py>(
        &self,
        py: Python<'py>,
        denoiser: Bound<'py, PyAny>,
        batch: usize,
        horizon: usize,
        action_dim: usize,
        noise: Option<PyReadonlyArrayDyn<'py, f64>>,
        seed: u64,
        guidance: Option<&PyGuidance>,
        target: Option<PyReadonlyArrayDyn<'py, f64>>,
        prev_width: Option<PyReadonlyArrayDyn<'py, f64>>,
        float32: bool,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyDict>)> {
        guarded(py, || {
            let shape = ChunkShape { batch, horizon, dim: action_dim };
            let init = noise.map(|n| flat(py, "noise", &n, &[3])).transpose()?;
            if let Some(f) = &init {
                if f.shape != [batch, horizon, action_dim] {
                    return Err(to_py(py, Error::shape("noise", shape.describe(), format!("{:?}", f.shape))));
                }
            }
            let guided = guidance.map(|g| build_guidance(py, g, shape, target, prev_width, g.normalizer.clone())).transpose()?;
            let mut den = PyDenoiser {
                callable: denoiser,
                float32,
                error: None,
            };
            let result = sample(self.scheduler.as_ref(), &mut den, shape, init.map(|f| f.data), seed, guided.as_ref());
            let out = match result {
                Ok(out) => out,
                Err(e @ Error::Denoiser { .. }) => {
                    let err = to_py(py, e);
                    if let Some(cause) = den.error.take() {
                        err.set_cause(py, Some(cause));
                    }
                    return Err(err);
                }
                Err(e) => return Err(to_py(py, e)),
            };
            let stats = stats_dict(py, &out.stats, batch)?;
            Ok((to_array(py, out.sample, &[batch, horizon, action_dim])?, stats))
        })
    }

    fn __repr__(&self) -> String {
        format!("Sampler(kind={:?}, n_steps={})", self.kind, self.times.len())
    }
}
