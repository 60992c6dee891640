//! Deterministic DDIM (Song et al. 2021, eta = 0) with diffusers' `DDIMScheduler`
//! update (leading spacing, set_alpha_to_one, use_clipped_model_output = False).

use crate::error::Result;
use crate::rng::Rng;
use crate::sampling::sampler::StepOutput;
use crate::sampling::schedule::{DiffusionConfig, DiffusionGrid, DiffusionStep};

#[derive(Debug, Clone)]
pub struct Ddim {
    grid: DiffusionGrid,
}

impl Ddim {
    /// Inference steps when the caller names none, over Diffusion Policy's 100-step
    /// schedule (the policies' and the bindings' default).
    pub const DEFAULT_STEPS: usize = 10;

    /// [`DiffusionConfig::default`] with [`Ddim::DEFAULT_STEPS`] inference steps.
    pub fn default_config() -> DiffusionConfig {
        DiffusionConfig {
            num_inference_steps: Self::DEFAULT_STEPS,
            ..Default::default()
        }
    }

    pub fn new(cfg: DiffusionConfig) -> Result<Self> {
        Ok(Ddim {
            grid: DiffusionGrid::new(cfg)?,
        })
    }

    pub fn timesteps(&self) -> &[i64] {
        &self.grid.timesteps
    }
}

impl DiffusionStep for Ddim {
    fn grid(&self) -> &DiffusionGrid {
        &self.grid
    }

    /// DDIM Eq. 12 with sigma = 0: x_prev = sqrt(ab_prev) a0 + sqrt(1 - ab_prev) eps.
    fn step_at(&self, i: usize, sample: &[f64], model_output: &[f64], _rng: &mut Rng) -> StepOutput {
        let (ab, ab_prev) = self.grid.alphas(i);
        let (x0, eps) = self.grid.clean_and_eps(ab, sample, model_output);
        let (sa, sb) = (ab_prev.sqrt(), (1.0 - ab_prev).sqrt());
        let prev_sample = x0.iter().zip(&eps).map(|(a0, e)| sa * a0 + sb * e).collect();
        StepOutput {
            prev_sample,
            pred_clean: x0,
        }
    }
}
