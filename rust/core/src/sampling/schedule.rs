//! Beta schedules and timestep grids with the formulas of diffusers'
//! `DDPMScheduler` / `DDIMScheduler` (computed here in f64; diffusers keeps f32), and
//! the grid and step trait that DDPM and DDIM share.

use crate::error::{Error, Result};
use crate::rng::Rng;
use crate::sampling::sampler::{Scheduler, StepOutput};
use serde::{Deserialize, Serialize};

/// diffusers' `beta_schedule` options that this crate implements.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BetaSchedule {
    Linear,
    ScaledLinear,
    SquaredcosCapV2,
}

impl BetaSchedule {
    pub const NAMES: [&'static str; 3] = ["linear", "scaled_linear", "squaredcos_cap_v2"];

    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "linear" => Ok(BetaSchedule::Linear),
            "scaled_linear" => Ok(BetaSchedule::ScaledLinear),
            "squaredcos_cap_v2" => Ok(BetaSchedule::SquaredcosCapV2),
            _ => Err(Error::unknown("beta schedule", name, &Self::NAMES)),
        }
    }

    pub fn name(self) -> &'static str {
        Self::NAMES[self as usize]
    }
}

/// What a diffusion network predicts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PredictionType {
    /// The noise epsilon.
    Epsilon,
    /// The clean sample a_0.
    Sample,
}

impl PredictionType {
    pub const NAMES: [&'static str; 2] = ["epsilon", "sample"];

    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "epsilon" => Ok(PredictionType::Epsilon),
            "sample" => Ok(PredictionType::Sample),
            _ => Err(Error::unknown("prediction type", name, &Self::NAMES)),
        }
    }

    pub fn name(self) -> &'static str {
        Self::NAMES[self as usize]
    }
}

/// Training-time noise schedule: betas and cumulative alphas (alphabar).
#[derive(Debug, Clone, PartialEq)]
pub struct NoiseSchedule {
    pub betas: Vec<f64>,
    pub alphas_cumprod: Vec<f64>,
}

fn linspace(a: f64, b: f64, n: usize) -> Vec<f64> {
    if n == 1 {
        return vec![a];
    }
    (0..n).map(|i| a + (b - a) * i as f64 / (n - 1) as f64).collect()
}

impl NoiseSchedule {
    /// diffusers: `linear` = linspace(beta_start, beta_end, T); `scaled_linear` =
    /// linspace(sqrt(beta_start), sqrt(beta_end), T)^2; `squaredcos_cap_v2` =
    /// betas_for_alpha_bar with alphabar(t) = cos((t + 0.008) / 1.008 * pi / 2)^2 and
    /// beta_i = min(1 - alphabar((i+1)/T) / alphabar(i/T), 0.999).
    pub fn new(kind: BetaSchedule, num_train_timesteps: usize, beta_start: f64, beta_end: f64) -> Result<Self> {
        if num_train_timesteps == 0 {
            return Err(Error::config("num_train_timesteps must be >= 1"));
        }
        let ok = |b: f64| b.is_finite() && b > 0.0 && b < 1.0;
        if kind != BetaSchedule::SquaredcosCapV2 && !(ok(beta_start) && ok(beta_end)) {
            return Err(Error::config(format!(
                "beta_start and beta_end must lie in (0, 1), got {beta_start} and {beta_end}"
            )));
        }
        let n = num_train_timesteps;
        let betas = match kind {
            BetaSchedule::Linear => linspace(beta_start, beta_end, n),
            BetaSchedule::ScaledLinear => linspace(beta_start.sqrt(), beta_end.sqrt(), n).iter().map(|b| b * b).collect(),
            BetaSchedule::SquaredcosCapV2 => {
                let ab = |t: f64| ((t + 0.008) / 1.008 * std::f64::consts::FRAC_PI_2).cos().powi(2);
                (0..n)
                    .map(|i| (1.0 - ab((i + 1) as f64 / n as f64) / ab(i as f64 / n as f64)).min(0.999))
                    .collect()
            }
        };
        let mut acc = 1.0;
        let alphas_cumprod = betas
            .iter()
            .map(|b| {
                acc *= 1.0 - b;
                acc
            })
            .collect();
        Ok(NoiseSchedule { betas, alphas_cumprod })
    }

    pub fn num_train_timesteps(&self) -> usize {
        self.betas.len()
    }

    /// alphabar at timestep t; t < 0 stands for "before the first step" (= 1, as with
    /// diffusers' `set_alpha_to_one=True` / DDPM's `one`).
    pub fn alphabar(&self, t: i64) -> f64 {
        if t < 0 {
            1.0
        } else {
            self.alphas_cumprod[t as usize]
        }
    }
}

/// diffusers' "leading" spacing: step_ratio = T // N, timesteps = [0, r, 2r, ...]
/// reversed. N must be in 1..=T.
pub fn leading_timesteps(num_train_timesteps: usize, num_inference_steps: usize) -> Result<Vec<i64>> {
    if num_inference_steps == 0 || num_inference_steps > num_train_timesteps {
        return Err(Error::config(format!(
            "num_inference_steps must be in 1..={num_train_timesteps}, got {num_inference_steps}"
        )));
    }
    let ratio = (num_train_timesteps / num_inference_steps) as i64;
    Ok((0..num_inference_steps as i64).rev().map(|i| i * ratio).collect())
}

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timesteps_follow_leading_spacing() {
        assert_eq!(leading_timesteps(100, 10).unwrap(), vec![90, 80, 70, 60, 50, 40, 30, 20, 10, 0]);
        assert_eq!(leading_timesteps(100, 100).unwrap().len(), 100);
        assert_eq!(leading_timesteps(1000, 3).unwrap(), vec![666, 333, 0]);
        assert!(leading_timesteps(10, 11).is_err());
        assert!(leading_timesteps(10, 0).is_err());
    }

    #[test]
    fn bad_schedule_options() {
        assert!(BetaSchedule::parse("cosine").unwrap_err().to_string().contains("squaredcos_cap_v2"));
        assert!(NoiseSchedule::new(BetaSchedule::Linear, 10, 0.0, 0.02).is_err());
        assert!(NoiseSchedule::new(BetaSchedule::Linear, 0, 1e-4, 0.02).is_err());
    }
}
