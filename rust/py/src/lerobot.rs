//! `LeRobotPolicy`: a LeRobot DiffusionPolicy checkpoint folder run by the core (no
//! torch). Conversion and error mapping only; the network, the normalisers and the
//! scheduler mapping live in `prigo_core::nn::lerobot_*`.

use crate::convert::flat;
use crate::errors::{guarded, to_py, IntoPyResult};
use crate::guidance::PyGuidance;
use crate::sampler::chunk_from;
use numpy::PyReadonlyArrayDyn;
use prigo_core::nn::lerobot_config::SchedulerType;
use prigo_core::nn::lerobot_policy::LeRobotPolicy;
use prigo_core::nn::policy::SamplerKind;
use prigo_core::Error;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

/// A LeRobot `DiffusionPolicy` `from_pretrained` folder (config.json, model.safetensors,
/// the pre/post-processor files) with state inputs, sampled natively.
///
/// Example:
///     >>> from prigo_harness import _core
///     >>> from prigo_harness.policies.checkpoints import CHECKPOINTS
///     >>> p = _core.LeRobotPolicy.load(str(CHECKPOINTS / "lerobot" / "libero_goal_dp"))
///     >>> p.horizon, p.n_obs_steps, p.obs_dims, p.sampler, p.steps
///     (16, 2, (9, 24), 'ddim', 10)
#[pyclass(frozen, module = "prigo_harness._core", name = "LeRobotPolicy")]
pub struct PyLeRobotPolicy {
    inner: LeRobotPolicy,
}

#[pymethods]
impl PyLeRobotPolicy {
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        guarded(py, || Ok(PyLeRobotPolicy { inner: LeRobotPolicy::load(&path).py_err(py)? }))
    }

    #[getter]
    fn horizon(&self) -> usize {
        self.inner.config.horizon
    }

    #[getter]
    fn n_obs_steps(&self) -> usize {
        self.inner.config.n_obs_steps
    }

    #[getter]
    fn n_action_steps(&self) -> usize {
        self.inner.config.n_action_steps
    }

    #[getter]
    fn action_dim(&self) -> usize {
        self.inner.config.unet.action_dim
    }

    /// (observation.state width, observation.environment_state width or 0).
    #[getter]
    fn obs_dims(&self) -> (usize, usize) {
        (self.inner.config.state_dim, self.inner.config.env_dim)
    }

    /// The checkpoint's scheduler: "ddpm" or "ddim".
    #[getter]
    fn sampler(&self) -> &'static str {
        match self.inner.config.scheduler {
            SchedulerType::Ddpm => "ddpm",
            SchedulerType::Ddim => "ddim",
        }
    }

    /// The checkpoint's inference steps.
    #[getter]
    fn steps(&self) -> usize {
        self.inner.config.diffusion.num_inference_steps
    }

    #[getter]
    fn n_params(&self) -> usize {
        self.inner.n_params
    }

    /// physical action = normalized * action_scale + action_offset (the postprocessor's).
    #[getter]
    fn action_scale(&self) -> Vec<f64> {
        self.inner.normalizers.action.scale.clone()
    }

    #[getter]
    fn action_offset(&self) -> Vec<f64> {
        self.inner.normalizers.action.offset.clone()
    }

    /// B whole-horizon chunks (B x H x A, physical) for `obs` (B x n_obs_steps x
    /// (state + env) physical observations, oldest first). `sampler` "ddpm" / "ddim" and
    /// `steps` override the checkpoint's; `noise` is the B x H x A initial noise (else
    /// drawn from `seed`, which also seeds DDPM's per-step noise). With `guidance`,
    /// `target` (B x H x C or B x C) and `prev_width` (B,) are needed.
    #[pyo3(signature = (obs, *, sampler=None, steps=None, seed=0, noise=None, guidance=None, target=None, prev_width=None))]
    #[allow(clippy::too_many_arguments)]
    fn sample_chunk<'py>(
        &self,
        py: Python<'py>,
        obs: PyReadonlyArrayDyn<'py, f64>,
        sampler: Option<&str>,
        steps: Option<usize>,
        seed: u64,
        noise: Option<PyReadonlyArrayDyn<'py, f64>>,
        guidance: Option<&PyGuidance>,
        target: Option<PyReadonlyArrayDyn<'py, f64>>,
        prev_width: Option<PyReadonlyArrayDyn<'py, f64>>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyDict>)> {
        guarded(py, || {
            let p = &self.inner;
            let o = flat(py, "obs", &obs, &[3])?;
            let b = o.shape[0];
            if o.shape[1..] != [p.config.n_obs_steps, p.obs_dim()] {
                return Err(to_py(py, Error::shape("obs", format!("(B, {}, {})", p.config.n_obs_steps, p.obs_dim()), format!("{:?}", o.shape))));
            }
            let kind = match sampler {
                None if steps.is_none() => p.default_sampler(),
                name => SamplerKind::parse(name.unwrap_or(self.sampler()), Some(steps.unwrap_or(self.steps()))).py_err(py)?,
            };
            chunk_from(py, p.shape(b), noise, guidance, target, prev_width, p.normalizers.action.clone(), |init, guided| {
                p.sample_chunk(&o.data, b, kind, init, seed, guided)
            })
        })
    }

    fn __repr__(&self) -> String {
        let c = &self.inner.config;
        format!("LeRobotPolicy(horizon={}, n_obs_steps={}, obs_dims=({}, {}), sampler={:?}, steps={})", c.horizon, c.n_obs_steps, c.state_dim, c.env_dim, self.sampler(), self.steps())
    }
}
