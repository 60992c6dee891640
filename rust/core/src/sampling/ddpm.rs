//! DDPM ancestral sampling with the update of diffusers' `DDPMScheduler`
//! (variance_type = "fixed_small", leading timestep spacing).

use crate::error::Result;
use crate::rng::Rng;
use crate::sampling::sampler::StepOutput;
use crate::sampling::schedule::{DiffusionConfig, DiffusionGrid, DiffusionStep};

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
