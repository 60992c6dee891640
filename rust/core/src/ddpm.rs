//! DDPM ancestral sampling with the update of diffusers' `DDPMScheduler`
//! (variance_type = "fixed_small", leading timestep spacing).

use crate::error::{Error, Result};
use crate::rng::Rng;
use crate::sampler::{Scheduler, StepOutput};
use crate::schedule::{leading_timesteps, BetaSchedule, NoiseSchedule, PredictionType};
use serde::{Deserialize, Serialize};

/// Options of the DDPM and DDIM samplers (diffusers' names and defaults, except the
/// schedule, which defaults to Diffusion Policy's squaredcos_cap_v2 over 100 steps).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DiffusionConfig {
    pub num_train_timesteps: usize,
    pub beta_schedule: BetaSchedule,
    pub beta_start: f64,
    pub beta_end: f64,
    pub prediction_type: PredictionType,
    pub clip_sample: bool,
    pub clip_sample_range: f64,
    pub num_inference_steps: usize,
}

impl Default for DiffusionConfig {
    fn default() -> Self {
        DiffusionConfig {
            num_train_timesteps: 100,
            beta_schedule: BetaSchedule::SquaredcosCapV2,
            beta_start: 1e-4,
            beta_end: 0.02,
            prediction_type: PredictionType::Epsilon,
            clip_sample: true,
            clip_sample_range: 1.0,
            num_inference_steps: 100,
        }
    }
}

/// Schedule, timesteps and the per-step coefficients both DDPM and DDIM need.
#[derive(Debug, Clone)]
pub(crate) struct DiffusionGrid {
    pub cfg: DiffusionConfig,
    pub schedule: NoiseSchedule,
    pub timesteps: Vec<i64>,
    pub ratio: i64,
}

impl DiffusionGrid {
    pub fn new(cfg: DiffusionConfig) -> Result<Self> {
        if cfg.clip_sample && !(cfg.clip_sample_range.is_finite() && cfg.clip_sample_range > 0.0) {
            return Err(Error::config(format!("clip_sample_range must be > 0, got {}", cfg.clip_sample_range)));
        }
        let schedule = NoiseSchedule::new(cfg.beta_schedule, cfg.num_train_timesteps, cfg.beta_start, cfg.beta_end)?;
        let timesteps = leading_timesteps(cfg.num_train_timesteps, cfg.num_inference_steps)?;
        let ratio = (cfg.num_train_timesteps / cfg.num_inference_steps) as i64;
        Ok(DiffusionGrid {
            cfg,
            schedule,
            timesteps,
            ratio,
        })
    }

    /// (alphabar_t, alphabar_prev) at step i.
    pub fn alphas(&self, i: usize) -> (f64, f64) {
        let t = self.timesteps[i];
        (self.schedule.alphabar(t), self.schedule.alphabar(t - self.ratio))
    }

    /// Clean estimate a0 hat = (x_t - sqrt(1 - alphabar_t) eps) / sqrt(alphabar_t) (or the
    /// output itself for sample prediction), clipped when `clip_sample`; returns (a0, eps).
    pub fn clean_and_eps(&self, ab: f64, sample: &[f64], out: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let (sa, sb) = (ab.sqrt(), (1.0 - ab).sqrt());
        let (mut x0, eps): (Vec<f64>, Vec<f64>) = match self.cfg.prediction_type {
            PredictionType::Epsilon => (sample.iter().zip(out).map(|(x, e)| (x - sb * e) / sa).collect(), out.to_vec()),
            PredictionType::Sample => (out.to_vec(), sample.iter().zip(out).map(|(x, a)| (x - sa * a) / sb).collect()),
        };
        if self.cfg.clip_sample {
            let r = self.cfg.clip_sample_range;
            x0.iter_mut().for_each(|v| *v = v.clamp(-r, r));
        }
        (x0, eps)
    }

    pub fn noise_level(&self, i: usize) -> f64 {
        (1.0 - self.alphas(i).0).sqrt()
    }
}

/// What distinguishes the diffusion samplers: the grid they share and their step.
/// Every `DiffusionStep` is a [`Scheduler`] with the grid's timesteps and noise levels.
pub(crate) trait DiffusionStep {
    fn grid(&self) -> &DiffusionGrid;
    fn step_at(&self, i: usize, sample: &[f64], model_output: &[f64], rng: &mut Rng) -> StepOutput;
}

impl<T: DiffusionStep> Scheduler for T {
    fn n_steps(&self) -> usize {
        self.grid().timesteps.len()
    }

    fn time(&self, i: usize) -> f64 {
        self.grid().timesteps[i] as f64
    }

    fn noise_level(&self, i: usize) -> f64 {
        self.grid().noise_level(i)
    }

    fn step(&self, i: usize, sample: &[f64], model_output: &[f64], rng: &mut Rng) -> StepOutput {
        self.step_at(i, sample, model_output, rng)
    }
}

/// DDPM (Ho et al. 2020), posterior mean and fixed-small variance.
#[derive(Debug, Clone)]
pub struct Ddpm {
    grid: DiffusionGrid,
}

impl Ddpm {
    pub fn new(cfg: DiffusionConfig) -> Result<Self> {
        Ok(Ddpm {
            grid: DiffusionGrid::new(cfg)?,
        })
    }

    pub fn config(&self) -> &DiffusionConfig {
        &self.grid.cfg
    }

    pub fn alphas_cumprod(&self) -> &[f64] {
        &self.grid.schedule.alphas_cumprod
    }

    pub fn timesteps(&self) -> &[i64] {
        &self.grid.timesteps
    }
}

impl DiffusionStep for Ddpm {
    fn grid(&self) -> &DiffusionGrid {
        &self.grid
    }

    /// Posterior q(x_{t-1} | x_t, a0 hat) (DDPM Eq. 7):
    /// mean = sqrt(ab_prev) beta_t / (1 - ab_t) a0 + sqrt(alpha_t) (1 - ab_prev) / (1 - ab_t) x_t,
    /// variance = (1 - ab_prev) / (1 - ab_t) beta_t, with alpha_t = ab_t / ab_prev.
    fn step_at(&self, i: usize, sample: &[f64], model_output: &[f64], rng: &mut Rng) -> StepOutput {
        let (ab, ab_prev) = self.grid.alphas(i);
        let (x0, _) = self.grid.clean_and_eps(ab, sample, model_output);
        let alpha = ab / ab_prev;
        let beta = 1.0 - alpha;
        let c0 = ab_prev.sqrt() * beta / (1.0 - ab);
        let ct = alpha.sqrt() * (1.0 - ab_prev) / (1.0 - ab);
        let t = self.grid.timesteps[i];
        let std = if t > 0 {
            ((1.0 - ab_prev) / (1.0 - ab) * beta).max(1e-20).sqrt()
        } else {
            0.0
        };
        let prev_sample = x0
            .iter()
            .zip(sample)
            .map(|(a0, x)| {
                let mean = c0 * a0 + ct * x;
                if t > 0 {
                    mean + std * rng.normal()
                } else {
                    mean
                }
            })
            .collect();
        StepOutput {
            prev_sample,
            pred_clean: x0,
        }
    }
}
