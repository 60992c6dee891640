//! A LeRobot `DiffusionPolicy` checkpoint run natively: [`LeRobotConfig`] and
//! [`LeRobotNormalizers`] from the folder, `model.safetensors` mapped by name onto
//! [`LeRobotUnet`], and the core's DDPM / DDIM loop (guided or not) over it.
//!
//! What it computes is LeRobot's `generate_actions`: observations normalised by the
//! preprocessor's statistics, the condition `cat(state, env_state)` of each of the
//! `n_obs_steps` observations flattened (oldest first), the diffusers scheduler's loop
//! from the given initial noise, the chunk mapped back by the postprocessor's action
//! unnormaliser. The chunk returned is the whole horizon; LeRobot executes it from
//! index `n_obs_steps - 1` (the caller slices).

use crate::error::{check_finite, Error, Result};
use crate::nn::data::normalize_into;
use crate::nn::denoiser::NativeDenoiser;
use crate::nn::lerobot_config::{LeRobotConfig, LeRobotNormalizers, SchedulerType};
use crate::nn::lerobot_unet::LeRobotUnet;
use crate::nn::params::{frozen_builder, load_weights, nn_err, SeededParams, Weights};
use crate::nn::policy::SamplerKind;
use crate::sampling::ddim::Ddim;
use crate::sampling::ddpm::Ddpm;
use crate::sampling::guidance::Guidance;
use crate::sampling::sampler::{sample, SampleOutput, Scheduler};
use crate::sampling::schedule::DiffusionConfig;
use crate::shape::ChunkShape;
use candle_core::{Device, Tensor};
use std::path::Path;

/// LeRobot's `DiffusionPolicy.diffusion.unet`: the prefix of every weight.
pub const PREFIX: &str = "diffusion.unet";

pub struct LeRobotPolicy {
    pub config: LeRobotConfig,
    pub normalizers: LeRobotNormalizers,
    /// Number of network parameters (every tensor of `model.safetensors` is one of them).
    pub n_params: usize,
    net: LeRobotUnet,
}

/// Checks `weights` against the tensors the configured architecture has, by name and
/// shape; the error names every missing and unexpected tensor, or the first mismatch.
fn check_weights(weights: &Weights, expected: &SeededParams, file: &Path) -> Result<()> {
    let want = expected.vars();
    let missing: Vec<&str> = want.iter().map(|(k, _)| k.as_str()).filter(|k| !weights.contains_key(*k)).collect();
    let mut unexpected: Vec<&str> = weights.keys().map(String::as_str).filter(|k| !want.iter().any(|(w, _)| w == k)).collect();
    unexpected.sort_unstable();
    if !missing.is_empty() || !unexpected.is_empty() {
        return Err(Error::Checkpoint(format!(
            "{}: the tensors do not match the architecture of config.json: missing {missing:?}, unknown {unexpected:?}",
            file.display()
        )));
    }
    for (name, var) in &want {
        let got = weights[name].dims();
        if got != var.dims() {
            return Err(Error::Checkpoint(format!(
                "{}: tensor {name} has shape {got:?}, the architecture of config.json needs {:?}",
                file.display(),
                var.dims()
            )));
        }
    }
    Ok(())
}

impl LeRobotPolicy {
    /// Loads a `from_pretrained` folder.
    pub fn load(dir: &Path) -> Result<Self> {
        if !dir.is_dir() {
            return Err(Error::Checkpoint(format!("{} is not a LeRobot checkpoint folder", dir.display())));
        }
        let config = LeRobotConfig::load(dir)?;
        let normalizers = LeRobotNormalizers::load(dir, &config)?;
        let file = dir.join("model.safetensors");
        let weights = load_weights(&file)?;
        let fresh = SeededParams::new(0);
        LeRobotUnet::new(&config.unet, fresh.builder().pp(PREFIX)).map_err(nn_err("lerobot architecture"))?;
        check_weights(&weights, &fresh, &file)?;
        let net = LeRobotUnet::new(&config.unet, frozen_builder(&weights).pp(PREFIX)).map_err(nn_err("lerobot weights"))?;
        let n_params = weights.values().map(|t| t.elem_count()).sum();
        Ok(LeRobotPolicy { config, normalizers, n_params, net })
    }

    /// Width of one observation: `observation.state` then `observation.environment_state`.
    pub fn obs_dim(&self) -> usize {
        self.config.state_dim + self.config.env_dim
    }

    pub fn shape(&self, batch: usize) -> ChunkShape {
        ChunkShape { batch, horizon: self.config.horizon, dim: self.config.unet.action_dim }
    }

    /// The checkpoint's own sampler (its scheduler type and inference steps).
    pub fn default_sampler(&self) -> SamplerKind {
        let n = self.config.diffusion.num_inference_steps;
        match self.config.scheduler {
            SchedulerType::Ddpm => SamplerKind::Ddpm(n),
            SchedulerType::Ddim => SamplerKind::Ddim(n),
        }
    }

    /// The core's scheduler with the checkpoint's training schedule and `kind`'s steps.
    pub fn scheduler(&self, kind: SamplerKind) -> Result<Box<dyn Scheduler + Send + Sync>> {
        let diffusion = |steps| DiffusionConfig { num_inference_steps: steps, ..self.config.diffusion.clone() };
        match kind {
            SamplerKind::Ddpm(n) => Ok(Box::new(Ddpm::new(diffusion(n))?)),
            SamplerKind::Ddim(n) => Ok(Box::new(Ddim::new(diffusion(n))?)),
            SamplerKind::Euler(_) => Err(Error::config("a LeRobot diffusion policy samples with ddpm or ddim, not euler")),
        }
    }

    /// The global condition (B, n_obs_steps * obs_dim) from B x n_obs_steps x obs_dim
    /// physical observations (oldest first; each row state then env state).
    pub fn condition(&self, obs: &[f64], batch: usize) -> Result<Tensor> {
        let (n, d, s) = (self.config.n_obs_steps, self.obs_dim(), self.config.state_dim);
        if batch == 0 || obs.len() != batch * n * d {
            return Err(Error::shape("obs", format!("({batch}, {n}, {d}) with B > 0"), format!("{} values", obs.len())));
        }
        check_finite("obs", obs)?;
        let mut norm = Vec::with_capacity(obs.len());
        for row in obs.chunks(d) {
            normalize_into(&self.normalizers.state, &row[..s], &mut norm);
            if let Some(env) = &self.normalizers.env {
                normalize_into(env, &row[s..], &mut norm);
            }
        }
        Tensor::from_vec(norm, (batch, n * d), &Device::Cpu).map_err(nn_err("condition"))
    }

    /// B chunks (B x H x A, normalised) from `init` (or noise drawn from `seed`), the whole
    /// loop in Rust; `guidance` must map normalised to physical actions with
    /// `normalizers.action`.
    pub fn sample_normalized(&self, obs: &[f64], batch: usize, sampler: SamplerKind, init: Option<Vec<f64>>, seed: u64, guidance: Option<&Guidance>) -> Result<SampleOutput> {
        crate::nn::threads::inference(|| {
            let cond = self.condition(obs, batch)?;
            let scheduler = self.scheduler(sampler)?;
            let mut den = NativeDenoiser { net: &self.net, cond };
            sample(scheduler.as_ref(), &mut den, self.shape(batch), init, seed, guidance)
        })
    }

    /// [`Self::sample_normalized`] in physical units (the postprocessor's unnormaliser).
    pub fn sample_chunk(&self, obs: &[f64], batch: usize, sampler: SamplerKind, init: Option<Vec<f64>>, seed: u64, guidance: Option<&Guidance>) -> Result<SampleOutput> {
        let mut out = self.sample_normalized(obs, batch, sampler, init, seed, guidance)?;
        let norm = out.sample.clone();
        self.normalizers.action.to_physical(&norm, &mut out.sample);
        Ok(out)
    }
}
