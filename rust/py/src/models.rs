//! `NativePolicy`, `PANet`, `train_policy`, `train_panet`: the core's candle networks.
//! Sampling and training run entirely in Rust; Python sees numpy arrays and, during
//! training, one progress callback per logging window.

use crate::convert::{flat, to_array};
use crate::errors::{guarded, to_py, IntoPyResult};
use crate::guidance::PyGuidance;
use crate::sampler::chunk_from;
use numpy::PyReadonlyArrayDyn;
use prigo_core::labels::primitive::{Taxonomy, Thresholds};
use prigo_core::nn::data::Demos;
use prigo_core::nn::panet::{Panet, PanetConfig};
use prigo_core::nn::params::WeightDtype;
use prigo_core::nn::policy::{Policy, PolicyConfig, PolicyKind, SamplerKind};
use prigo_core::nn::train::{Keeping, OptimConfig};
use prigo_core::shape::ChunkShape;
use prigo_core::nn::train_panet::{train_panet as core_train_panet, PanetTrainConfig};
use prigo_core::nn::train_policy::train_policy as core_train_policy;
use prigo_core::Error;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use serde::de::DeserializeOwned;
use serde::Serialize;
use std::path::PathBuf;

/// Merges the JSON object `overrides` into `base` (recursively) and decodes it.
fn with_overrides<T: Serialize + DeserializeOwned>(base: &T, overrides: Option<&str>, what: &str) -> prigo_core::Result<T> {
    fn merge(a: &mut serde_json::Value, b: serde_json::Value) {
        match (a, b) {
            (serde_json::Value::Object(a), serde_json::Value::Object(b)) => {
                for (k, v) in b {
                    merge(a.entry(k).or_insert(serde_json::Value::Null), v);
                }
            }
            (a, b) => *a = b,
        }
    }
    let mut v = serde_json::to_value(base).map_err(|e| Error::config(e.to_string()))?;
    if let Some(o) = overrides {
        let o: serde_json::Value = serde_json::from_str(o).map_err(|e| Error::config(format!("{what}: invalid JSON: {e}")))?;
        merge(&mut v, o);
    }
    serde_json::from_value(v).map_err(|e| Error::config(format!("{what}: {e}")))
}

/// Observation histories as a flat buffer: B x n_obs x obs_dim.
fn obs_batch(py: Python<'_>, obs: &PyReadonlyArrayDyn<'_, f64>, n_obs: usize, obs_dim: usize, batch: usize) -> PyResult<Vec<f64>> {
    let f = flat(py, "obs", obs, &[3])?;
    if f.shape != [batch, n_obs, obs_dim] {
        return Err(to_py(py, Error::shape("obs", format!("({batch}, {n_obs}, {obs_dim}) (one row per instruction)"), format!("{:?}", f.shape))));
    }
    Ok(f.data)
}

/// A chunk's B x H x A initial noise, if given, checked against `shape`.
pub(crate) fn initial_noise(py: Python<'_>, noise: Option<PyReadonlyArrayDyn<'_, f64>>, shape: ChunkShape) -> PyResult<Option<Vec<f64>>> {
    let Some(n) = noise else { return Ok(None) };
    let f = flat(py, "noise", &n, &[3])?;
    if f.shape != [shape.batch, shape.horizon, shape.dim] {
        return Err(to_py(py, Error::shape("noise", shape.describe(), format!("{:?}", f.shape))));
    }
    Ok(Some(f.data))
}

fn demos(py: Python<'_>, obs: PyReadonlyArrayDyn<'_, f64>, actions: PyReadonlyArrayDyn<'_, f64>, episode_ends: Vec<usize>, instructions: Vec<String>) -> PyResult<Demos> {
    let o = flat(py, "obs", &obs, &[2])?;
    let a = flat(py, "actions", &actions, &[2])?;
    Demos::new(o.data, o.shape[1], a.data, a.shape[1], episode_ends, instructions).py_err(py)
}

/// GEMM FLOPs the fused kernels have run in this process (2 m n k per GEMM): the
/// difference around a call counts its FLOPs (`bench-models`).
#[pyfunction]
pub fn gemm_flops() -> u64 {
    prigo_core::nn::fused_gemm::gemm_flops()
}

/// The kernels a training with `wide_gemms` runs its GEMMs on here, as its checkpoint
/// records them (`meta_json["training"]["gemm"]`): "avx512" or "gemm".
#[pyfunction]
pub fn training_route(wide_gemms: bool) -> &'static str {
    prigo_core::nn::gemm_wide::training_route(wide_gemms)
}

/// The training-data hash a checkpoint trained on these arrays records (`data_hash`).
#[pyfunction]
pub fn demo_hash(
    py: Python<'_>,
    obs: PyReadonlyArrayDyn<'_, f64>,
    actions: PyReadonlyArrayDyn<'_, f64>,
    episode_ends: Vec<usize>,
    instructions: Vec<String>,
) -> PyResult<String> {
    guarded(py, || Ok(demos(py, obs, actions, episode_ends, instructions)?.hash()))
}

/// Runs a training closure with a progress callback `progress(step, loss)` that also
/// lets Ctrl-C through; the callback's exception (if any) is what gets raised.
fn with_progress<T>(py: Python<'_>, progress: Option<Bound<'_, PyAny>>, train: impl FnOnce(&mut dyn FnMut(usize, f64) -> prigo_core::Result<()>) -> prigo_core::Result<T>) -> PyResult<T> {
    let mut failure: Option<PyErr> = None;
    let mut cb = |step: usize, loss: f64| -> prigo_core::Result<()> {
        let r = py.check_signals().and_then(|_| progress.as_ref().map_or(Ok(()), |p| p.call1((step, loss)).map(|_| ())));
        r.map_err(|e| {
            failure = Some(e);
            Error::config("training stopped by the progress callback")
        })
    };
    let result = train(&mut cb);
    match (result, failure) {
        (_, Some(e)) => Err(e),
        (r, None) => r.py_err(py),
    }
}

fn opt_config(steps: usize, batch_size: usize, lr: f64, seed: u64, log_every: usize, beta2: f64, wide_gemms: bool) -> OptimConfig {
    OptimConfig {
        steps,
        batch_size,
        lr,
        seed,
        log_every,
        beta2,
        wide_gemms,
        ..Default::default()
    }
}

fn dtype(f16: bool) -> WeightDtype {
    if f16 {
        WeightDtype::F16
    } else {
        WeightDtype::F32
    }
}

fn info_value(py: Python<'_>, info: Option<&str>) -> PyResult<serde_json::Value> {
    info.map(|s| serde_json::from_str(s).map_err(|e| to_py(py, Error::config(format!("info: invalid JSON: {e}")))))
        .transpose()
        .map(|v| v.unwrap_or(serde_json::Value::Null))
}

/// A reference diffusion (DP) or flow (FP) policy, loaded from `<stem>.json` +
/// `<stem>.safetensors`. `sample_chunk` runs the whole sampler (and guidance) in Rust.
///
/// Example:
///     >>> from prigo_harness import _core
///     >>> p = _core.NativePolicy.load("checkpoints/libero_goal/fp.json")  # doctest: +SKIP
///     >>> chunk, stats = p.sample_chunk(obs, ["open the top drawer"])      # doctest: +SKIP
#[pyclass(frozen, module = "prigo_harness._core", name = "NativePolicy")]
pub struct PyNativePolicy {
    inner: Policy,
}

#[pymethods]
impl PyNativePolicy {
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        guarded(py, || Ok(PyNativePolicy { inner: Policy::load(&path).py_err(py)? }))
    }

    fn save(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        guarded(py, || self.inner.save(&path).py_err(py))
    }

    /// "diffusion" or "flow".
    #[getter]
    fn kind(&self) -> &'static str {
        match self.inner.config().kind {
            PolicyKind::Diffusion => "diffusion",
            PolicyKind::Flow => "flow",
        }
    }

    #[getter]
    fn horizon(&self) -> usize {
        self.inner.config().horizon
    }

    #[getter]
    fn n_action_steps(&self) -> usize {
        self.inner.config().n_action_steps
    }

    #[getter]
    fn n_obs_steps(&self) -> usize {
        self.inner.config().n_obs_steps
    }

    #[getter]
    fn obs_dim(&self) -> usize {
        self.inner.config().obs_dim
    }

    #[getter]
    fn action_dim(&self) -> usize {
        self.inner.config().action_dim
    }

    /// physical action = normalized * action_scale + action_offset.
    #[getter]
    fn action_scale(&self) -> Vec<f64> {
        self.inner.config().action_norm.scale.clone()
    }

    #[getter]
    fn action_offset(&self) -> Vec<f64> {
        self.inner.config().action_norm.offset.clone()
    }

    /// The checkpoint's JSON metadata (config, vocabulary, normalizers, training report).
    #[getter]
    fn meta_json(&self, py: Python<'_>) -> PyResult<String> {
        serde_json::to_string(&self.inner.meta).map_err(|e| to_py(py, Error::Checkpoint(e.to_string())))
    }

    /// Samples B chunks (B x H x A, physical units) for observation histories `obs`
    /// (B x n_obs_steps x obs_dim) and one instruction each. `sampler`: "ddpm" / "ddim"
    /// (diffusion, default "ddim") or "euler" (flow); `steps` defaults to 100 / 10 / 10.
    /// With `guidance`, `target` (B x H x C or B x C) and `prev_width` (B,) are needed;
    /// the guidance maps samples to physical units with this policy's normalizer.
    #[pyo3(signature = (obs, instructions, *, sampler=None, steps=None, seed=0, noise=None, guidance=None, target=None, prev_width=None))]
    #[allow(clippy::too_many_arguments)]
    fn sample_chunk<'py>(
        &self,
        py: Python<'py>,
        obs: PyReadonlyArrayDyn<'py, f64>,
        instructions: Vec<String>,
        sampler: Option<&str>,
        steps: Option<usize>,
        seed: u64,
        noise: Option<PyReadonlyArrayDyn<'py, f64>>,
        guidance: Option<&PyGuidance>,
        target: Option<PyReadonlyArrayDyn<'py, f64>>,
        prev_width: Option<PyReadonlyArrayDyn<'py, f64>>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyDict>)> {
        guarded(py, || {
            let cfg = self.inner.config();
            let b = instructions.len();
            let o = obs_batch(py, &obs, cfg.n_obs_steps, cfg.obs_dim, b)?;
            let default = match cfg.kind {
                PolicyKind::Diffusion => "ddim",
                PolicyKind::Flow => "euler",
            };
            let kind = SamplerKind::parse(sampler.unwrap_or(default), steps).py_err(py)?;
            chunk_from(py, self.inner.shape(b), noise, guidance, target, prev_width, cfg.action_norm.clone(), |init, guided| {
                self.inner.sample_chunk(&o, &instructions, kind, init, seed, guided)
            })
        })
    }

    fn __repr__(&self) -> String {
        let c = self.inner.config();
        format!("NativePolicy(kind={:?}, obs_dim={}, horizon={}, n_action_steps={})", self.kind(), c.obs_dim, c.horizon, c.n_action_steps)
    }
}

/// The primitive classifier PANet: observation history + instruction -> H x C
/// primitive distributions.
#[pyclass(frozen, module = "prigo_harness._core", name = "PANet")]
pub struct PyPanet {
    inner: Panet,
}

#[pymethods]
impl PyPanet {
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        guarded(py, || Ok(PyPanet { inner: Panet::load(&path).py_err(py)? }))
    }

    fn save(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        guarded(py, || self.inner.save(&path).py_err(py))
    }

    #[getter]
    fn taxonomy(&self) -> &'static str {
        self.inner.config().taxonomy.name()
    }

    #[getter]
    fn class_names(&self) -> Vec<&'static str> {
        self.inner.config().taxonomy.class_names().to_vec()
    }

    #[getter]
    fn horizon(&self) -> usize {
        self.inner.config().horizon
    }

    #[getter]
    fn n_obs_steps(&self) -> usize {
        self.inner.config().n_obs_steps
    }

    #[getter]
    fn obs_dim(&self) -> usize {
        self.inner.config().obs_dim
    }

    /// (trans, rot, grip) thresholds of the training labels.
    #[getter]
    fn thresholds(&self) -> (f64, f64, f64) {
        let t = self.inner.config().thresholds;
        (t.trans, t.rot, t.grip)
    }

    #[getter]
    fn meta_json(&self, py: Python<'_>) -> PyResult<String> {
        serde_json::to_string(&self.inner.meta).map_err(|e| to_py(py, Error::Checkpoint(e.to_string())))
    }

    /// Primitive distributions B x H x C (float64) for `obs` (B x n_obs_steps x obs_dim).
    fn predict<'py>(&self, py: Python<'py>, obs: PyReadonlyArrayDyn<'py, f64>, instructions: Vec<String>) -> PyResult<Bound<'py, PyAny>> {
        guarded(py, || {
            let c = self.inner.config();
            let b = instructions.len();
            let o = obs_batch(py, &obs, c.n_obs_steps, c.obs_dim, b)?;
            let p = self.inner.predict(&o, &instructions).py_err(py)?;
            to_array(py, p, &[b, c.horizon, c.n_classes()])
        })
    }

    fn __repr__(&self) -> String {
        let c = self.inner.config();
        format!("PANet(taxonomy={:?}, obs_dim={}, horizon={})", c.taxonomy.name(), c.obs_dim, c.horizon)
    }
}

/// Trains a reference policy on demonstrations (`obs` N x D, `actions` N x A, episodes
/// ending at `episode_ends`, one instruction per episode) and saves it to `out`.
/// `config` is a JSON object overriding fields of the default PolicyConfig;
/// `progress(step, mean_loss)` is called every `log_every` steps. `state` (a file) makes
/// the run resumable: saved every `state_every` steps and on Ctrl-C, resumed from when it
/// exists; `snapshot_dir` receives the EMA checkpoint of every `snapshot_every`-th step.
/// `wide_gemms=False` keeps the step's GEMMs on gemm's kernels instead of the AVX-512 one
/// (`OptimConfig::wide_gemms`).
#[pyfunction]
#[pyo3(signature = (obs, actions, episode_ends, instructions, *, kind, out, config=None, steps=3000, batch_size=64, lr=1e-3,
    seed=0, f16=true, log_every=50, progress=None, info=None, state=None, state_every=0, snapshot_every=0, snapshot_dir=None,
    wide_gemms=true))]
#[allow(clippy::too_many_arguments)]
pub fn train_policy(
    py: Python<'_>,
    obs: PyReadonlyArrayDyn<'_, f64>,
    actions: PyReadonlyArrayDyn<'_, f64>,
    episode_ends: Vec<usize>,
    instructions: Vec<String>,
    kind: &str,
    out: PathBuf,
    config: Option<&str>,
    steps: usize,
    batch_size: usize,
    lr: f64,
    seed: u64,
    f16: bool,
    log_every: usize,
    progress: Option<Bound<'_, PyAny>>,
    info: Option<&str>,
    state: Option<PathBuf>,
    state_every: usize,
    snapshot_every: usize,
    snapshot_dir: Option<PathBuf>,
    wide_gemms: bool,
) -> PyResult<PyNativePolicy> {
    guarded(py, || {
        let d = demos(py, obs, actions, episode_ends, instructions)?;
        let kind = PolicyKind::parse(kind).py_err(py)?;
        let cfg: PolicyConfig = with_overrides(&PolicyConfig::new(kind, d.obs_dim, d.action_dim), config, "policy config").py_err(py)?;
        let opt = opt_config(steps, batch_size, lr, seed, log_every, 0.999, wide_gemms);
        let info = info_value(py, info)?;
        let keeping = Keeping { state, state_every, snapshot_every, snapshot_dir };
        let policy = with_progress(py, progress, |cb| core_train_policy(&d, cfg, &opt, dtype(f16), cb, &keeping, info))?;
        policy.save(&out).py_err(py)?;
        Ok(PyNativePolicy { inner: policy })
    })
}

/// Trains one PANet (labels: the core's hard labels with `thresholds` in `taxonomy`),
/// holding out every `holdout_every`-th episode, and saves it to `out`; the held-out
/// evaluation is in `meta_json["training"]["eval"]`. AdamW betas (0.9, 0.99). `wide_gemms`
/// as for [`train_policy`].
#[pyfunction]
#[pyo3(signature = (obs, actions, episode_ends, instructions, *, out, thresholds, taxonomy="full", config=None, steps=3000,
    batch_size=128, lr=5e-4, seed=0, f16=true, log_every=50, holdout_every=5, class_weight_power=0.0, event_window=0, progress=None, info=None,
    state=None, state_every=0, wide_gemms=true))]
#[allow(clippy::too_many_arguments)]
pub fn train_panet(
    py: Python<'_>,
    obs: PyReadonlyArrayDyn<'_, f64>,
    actions: PyReadonlyArrayDyn<'_, f64>,
    episode_ends: Vec<usize>,
    instructions: Vec<String>,
    out: PathBuf,
    thresholds: (f64, f64, f64),
    taxonomy: &str,
    config: Option<&str>,
    steps: usize,
    batch_size: usize,
    lr: f64,
    seed: u64,
    f16: bool,
    log_every: usize,
    holdout_every: usize,
    class_weight_power: f64,
    event_window: usize,
    progress: Option<Bound<'_, PyAny>>,
    info: Option<&str>,
    state: Option<PathBuf>,
    state_every: usize,
    wide_gemms: bool,
) -> PyResult<PyPanet> {
    guarded(py, || {
        let d = demos(py, obs, actions, episode_ends, instructions)?;
        let thr = Thresholds::new(thresholds.0, thresholds.1, thresholds.2).py_err(py)?;
        let base = PanetConfig::new(d.obs_dim, Taxonomy::parse(taxonomy).py_err(py)?, thr);
        let cfg: PanetConfig = with_overrides(&base, config, "PANet config").py_err(py)?;
        let tcfg = PanetTrainConfig {
            holdout_every,
            class_weight_power,
            event_window,
            ..Default::default()
        };
        let opt = opt_config(steps, batch_size, lr, seed, log_every, 0.99, wide_gemms);
        let info = info_value(py, info)?;
        let keeping = Keeping { state, state_every, ..Default::default() };
        let (mut panet, _) = with_progress(py, progress, |cb| core_train_panet(&d, cfg, &tcfg, &opt, dtype(f16), cb, &keeping))?;
        panet.meta.info = info;
        panet.save(&out).py_err(py)?;
        Ok(PyPanet { inner: panet })
    })
}
