//! The sampling loop shared by DDPM, DDIM and flow Euler: a [`Denoiser`] predicts, a
//! [`Scheduler`] steps, and an optional [`Guidance`] moves the stepped sample by
//! -eta * grad L_PG evaluated at the clean estimate.

use crate::error::{check_finite, Error, Result};
use crate::rng::Rng;
use crate::sampling::guidance::{Guidance, StepStats};
use crate::shape::ChunkShape;

/// Why a denoiser call failed; the sampler turns it into a typed [`Error`] that names
/// the step.
#[derive(Debug, Clone, PartialEq)]
pub enum DenoiserFailure {
    /// The output had the wrong shape (described by the string).
    Shape(String),
    /// The denoiser itself failed (a Python exception, a network error, ...).
    Failed(String),
}

/// A noise or velocity predictor: the trait shared by native networks and foreign
/// callbacks.
pub trait Denoiser {
    /// Writes the model output for `sample` (B x H x A, row-major) at time `t` into
    /// `out` (same shape). Diffusion: `t` is the integer training timestep; flow: the
    /// continuous time in [0, 1].
    fn predict(&mut self, sample: &[f64], shape: ChunkShape, t: f64, out: &mut [f64]) -> std::result::Result<(), DenoiserFailure>;
}

/// Any `FnMut(sample, t) -> output` closure is a denoiser (handy in tests).
impl<F> Denoiser for F
where
    F: FnMut(&[f64], f64) -> Vec<f64>,
{
    fn predict(&mut self, sample: &[f64], _shape: ChunkShape, t: f64, out: &mut [f64]) -> std::result::Result<(), DenoiserFailure> {
        let v = self(sample, t);
        if v.len() != out.len() {
            return Err(DenoiserFailure::Shape(format!("{} values", v.len())));
        }
        out.copy_from_slice(&v);
        Ok(())
    }
}

/// Result of one scheduler step.
#[derive(Debug, Clone, PartialEq)]
pub struct StepOutput {
    /// The next sample of the loop (x_{t-1} for diffusion, a_{t+delta} for flow).
    pub prev_sample: Vec<f64>,
    /// The clean estimate from the current sample (a_0 hat, or a_1 hat for flow).
    pub pred_clean: Vec<f64>,
}

/// One family of samplers: its time grid and its step.
pub trait Scheduler {
    /// Number of denoising steps N.
    fn n_steps(&self) -> usize;
    /// The time handed to the denoiser at step i (0-based, in loop order).
    fn time(&self, i: usize) -> f64;
    /// Noise level at step i: sqrt(1 - alphabar_t) for diffusion, the weight of the
    /// noise in the interpolant for flow. Scales eta under `EtaSchedule::NoiseLevel`.
    fn noise_level(&self, i: usize) -> f64;
    /// One step from `sample` and the model output. `rng` supplies any fresh noise.
    fn step(&self, i: usize, sample: &[f64], model_output: &[f64], rng: &mut Rng) -> StepOutput;
}

/// Everything a sampling run returns.
#[derive(Debug, Clone, PartialEq)]
pub struct SampleOutput {
    /// The final sample, B x H x A.
    pub sample: Vec<f64>,
    /// Guidance statistics of every guided step (empty without guidance).
    pub stats: Vec<StepStats>,
}

/// Runs the whole loop from `init` (B x H x A initial noise, or drawn from `seed` when
/// `None`). Fresh per-step noise is drawn from the same seeded stream after the initial
/// noise, so two runs with the same seed see the same noise with and without guidance.
pub fn sample(
    scheduler: &dyn Scheduler,
    denoiser: &mut dyn Denoiser,
    shape: ChunkShape,
    init: Option<Vec<f64>>,
    seed: u64,
    guidance: Option<&Guidance>,
) -> Result<SampleOutput> {
    let mut rng = Rng::new(seed);
    let mut x = match init {
        Some(v) => {
            if v.len() != shape.len() {
                return Err(Error::shape("initial noise", shape.describe(), format!("{} values", v.len())));
            }
            check_finite("initial noise", &v)?;
            v
        }
        None => rng.normals(shape.len()),
    };
    if let Some(g) = guidance {
        g.check_shape(shape)?;
    }
    let n = scheduler.n_steps();
    let mut out = vec![0.0; shape.len()];
    let mut stats = Vec::new();
    for i in 0..n {
        let t = scheduler.time(i);
        denoiser.predict(&x, shape, t, &mut out).map_err(|f| match f {
            DenoiserFailure::Shape(got) => Error::shape(format!("denoiser output at step {i} (t = {t})"), shape.describe(), got),
            DenoiserFailure::Failed(message) => Error::Denoiser { step: i, t, message },
        })?;
        check_finite(&format!("denoiser output at step {i} (t = {t})"), &out)?;
        let StepOutput { mut prev_sample, pred_clean } = scheduler.step(i, &x, &out, &mut rng);
        if let Some(g) = guidance {
            if let Some(s) = g.apply(i, n, scheduler.noise_level(i), pred_clean, &mut prev_sample) {
                stats.push(s);
            }
        }
        check_finite(&format!("sample after step {i} (t = {t})"), &prev_sample)?;
        x = prev_sample;
    }
    Ok(SampleOutput { sample: x, stats })
}
