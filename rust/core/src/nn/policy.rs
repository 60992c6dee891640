//! The reference diffusion (DP) and flow (FP) policies: one conditional U-Net over
//! action chunks, conditioned on the last `n_obs_steps` normalised observation states
//! and a pooled instruction embedding. DP predicts the noise (epsilon) and samples with
//! the core's DDPM or DDIM; FP predicts the velocity in the paper's convention (noise at
//! t = 0) and samples with the core's flow Euler.

use crate::error::{Error, Result};
use crate::nn::checkpoint::{Architecture, Checkpointed};
use crate::nn::data::normalize_into;
use crate::nn::denoiser::{ChunkNet, NativeDenoiser};
use crate::nn::params::nn_err;
use crate::nn::text::{TokenEmbedding, Vocab};
use crate::nn::unet1d::{ConditionalUnet1d, UnetConfig};
use crate::sampling::ddim::Ddim;
use crate::sampling::ddpm::Ddpm;
use crate::sampling::flow::{FlowConvention, FlowEuler};
use crate::sampling::guidance::Guidance;
use crate::sampling::sampler::{sample, SampleOutput, Scheduler};
use crate::sampling::schedule::DiffusionConfig;
use crate::shape::{ChunkShape, Normalizer};
use candle_core::{Device, Tensor};
use candle_nn::VarBuilder;
use serde::{Deserialize, Serialize};

pub const FORMAT: &str = "prigo-policy";

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PolicyKind {
    Diffusion,
    Flow,
}

impl PolicyKind {
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "diffusion" | "dp" => Ok(PolicyKind::Diffusion),
            "flow" | "fp" => Ok(PolicyKind::Flow),
            _ => Err(Error::unknown("policy kind", name, &["diffusion", "flow"])),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyConfig {
    pub kind: PolicyKind,
    pub obs_dim: usize,
    pub action_dim: usize,
    /// Chunk length H.
    pub horizon: usize,
    /// Actions of a chunk that the environment executes before re-planning.
    pub n_action_steps: usize,
    pub n_obs_steps: usize,
    /// Width of the pooled instruction embedding.
    pub text_dim: usize,
    pub unet: UnetConfig,
    /// The training noise schedule (DP only; inference steps are chosen per call).
    pub diffusion: DiffusionConfig,
    /// Normalised actions (B, H, A) -> physical: min-max onto [-1, 1].
    pub action_norm: Normalizer,
}

impl PolicyConfig {
    /// The defaults of the issue (H = 16, 8 executed, 2 observations) for `kind`.
    pub fn new(kind: PolicyKind, obs_dim: usize, action_dim: usize) -> Self {
        let unet = UnetConfig {
            time_scale: if kind == PolicyKind::Flow { 100.0 } else { 1.0 },
            ..Default::default()
        };
        PolicyConfig {
            kind,
            obs_dim,
            action_dim,
            horizon: 16,
            n_action_steps: 8,
            n_obs_steps: 2,
            text_dim: 32,
            unet,
            diffusion: DiffusionConfig::default(),
            action_norm: Normalizer::identity(action_dim),
        }
    }

    pub fn validate(&self) -> Result<()> {
        let levels = self.unet.down_dims.len().max(1) as u32;
        if self.horizon == 0 || self.horizon % 2usize.pow(levels - 1) != 0 {
            return Err(Error::config(format!("horizon {} must be a positive multiple of 2^(levels - 1) = {}", self.horizon, 2usize.pow(levels - 1))));
        }
        if self.n_action_steps == 0 || self.n_action_steps > self.horizon || self.n_obs_steps == 0 {
            return Err(Error::config("need 0 < n_action_steps <= horizon and n_obs_steps > 0"));
        }
        if self.action_norm.dim() != self.action_dim {
            return Err(Error::shape("action normalizer", format!("({},)", self.action_dim), format!("({},)", self.action_norm.dim())));
        }
        Ok(())
    }
}

/// The candle module: instruction embedding + U-Net.
#[derive(Debug, Clone)]
pub struct PolicyNet {
    text: TokenEmbedding,
    unet: ConditionalUnet1d,
}

impl ChunkNet for PolicyNet {
    fn forward(&self, sample: &Tensor, t: &Tensor, cond: &Tensor) -> candle_core::Result<Tensor> {
        PolicyNet::forward(self, sample, t, cond)
    }
}

impl PolicyNet {
    pub fn new(cfg: &PolicyConfig, vocab: &Vocab, vb: VarBuilder) -> candle_core::Result<Self> {
        let cond = cfg.n_obs_steps * cfg.obs_dim + cfg.text_dim;
        Ok(PolicyNet {
            text: TokenEmbedding::new(vocab, cfg.text_dim, vb.pp("text"))?,
            unet: ConditionalUnet1d::new(cfg.action_dim, cond, &cfg.unet, vb.pp("unet"))?,
        })
    }

    /// Global condition (B, n_obs * obs_dim + text_dim) from normalised observation
    /// histories (B, n_obs * obs_dim) and instruction tokens.
    pub fn condition(&self, obs: &Tensor, ids: &Tensor, bias: &Tensor) -> candle_core::Result<Tensor> {
        Tensor::cat(&[obs, &self.text.pooled(ids, bias)?], 1)
    }

    pub fn forward(&self, sample: &Tensor, t: &Tensor, cond: &Tensor) -> candle_core::Result<Tensor> {
        self.unet.forward(sample, t, cond)
    }
}

/// Which sampler draws a chunk, with its number of steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SamplerKind {
    Ddpm(usize),
    Ddim(usize),
    Euler(usize),
}

impl SamplerKind {
    /// "ddpm" (default: every one of the 100 training steps), "ddim" or "euler" (their
    /// samplers' default steps, 10 each).
    pub fn parse(name: &str, steps: Option<usize>) -> Result<Self> {
        match name {
            "ddpm" => Ok(SamplerKind::Ddpm(steps.unwrap_or(DiffusionConfig::default().num_inference_steps))),
            "ddim" => Ok(SamplerKind::Ddim(steps.unwrap_or(Ddim::DEFAULT_STEPS))),
            "euler" | "flow_euler" => Ok(SamplerKind::Euler(steps.unwrap_or(FlowEuler::DEFAULT_STEPS))),
            _ => Err(Error::unknown("sampler", name, &["ddpm", "ddim", "euler"])),
        }
    }
}

/// A loaded (or freshly trained) policy: metadata and the network with frozen weights.
pub type Policy = Checkpointed<PolicyNet>;

impl Architecture for PolicyNet {
    type Config = PolicyConfig;
    const FORMAT: &'static str = FORMAT;
    const NAME: &'static str = "policy";

    fn validate(config: &PolicyConfig) -> Result<()> {
        config.validate()
    }

    fn build(config: &PolicyConfig, vocab: &Vocab, vb: VarBuilder) -> candle_core::Result<Self> {
        PolicyNet::new(config, vocab, vb)
    }
}

impl Checkpointed<PolicyNet> {
    /// The chunk shape of a batch.
    pub fn shape(&self, batch: usize) -> ChunkShape {
        ChunkShape {
            batch,
            horizon: self.config().horizon,
            dim: self.config().action_dim,
        }
    }

    /// The scheduler for `kind`, checked against the policy's kind.
    pub fn scheduler(&self, kind: SamplerKind) -> Result<Box<dyn Scheduler + Send + Sync>> {
        let cfg = self.config();
        let diffusion = |steps| DiffusionConfig {
            num_inference_steps: steps,
            ..cfg.diffusion.clone()
        };
        match (cfg.kind, kind) {
            (PolicyKind::Diffusion, SamplerKind::Ddpm(n)) => Ok(Box::new(Ddpm::new(diffusion(n))?)),
            (PolicyKind::Diffusion, SamplerKind::Ddim(n)) => Ok(Box::new(Ddim::new(diffusion(n))?)),
            (PolicyKind::Flow, SamplerKind::Euler(n)) => Ok(Box::new(FlowEuler::new(n, FlowConvention::NoiseAtZero)?)),
            (k, s) => Err(Error::config(format!("a {k:?} policy cannot sample with {s:?}"))),
        }
    }

    /// The network condition of a batch: `obs` is B x n_obs_steps x obs_dim physical
    /// states (oldest first), one instruction per batch element.
    pub fn condition<S: AsRef<str>>(&self, obs: &[f64], instructions: &[S]) -> Result<Tensor> {
        let cfg = self.config();
        let b = instructions.len();
        let per = cfg.n_obs_steps * cfg.obs_dim;
        if b == 0 || obs.len() != b * per {
            return Err(Error::shape("obs", format!("({b}, {}, {}) with B > 0", cfg.n_obs_steps, cfg.obs_dim), format!("{} values", obs.len())));
        }
        crate::error::check_finite("obs", obs)?;
        let mut norm = Vec::with_capacity(obs.len());
        normalize_into(&self.meta.obs_norm, obs, &mut norm);
        let dev = Device::Cpu;
        let (ids, bias) = self.meta.vocab.batch(instructions, &dev).map_err(nn_err("tokens"))?;
        let obs = Tensor::from_vec(norm, (b, per), &dev).map_err(nn_err("obs"))?;
        self.net.condition(&obs, &ids, &bias).map_err(nn_err("condition"))
    }

    /// Samples one chunk per batch element, the whole loop in Rust; returns normalised
    /// samples (B x H x A) and guidance statistics. `guidance` must map normalised to
    /// physical actions with this policy's `action_norm`.
    pub fn sample_normalized<S: AsRef<str>>(&self, obs: &[f64], instructions: &[S], sampler: SamplerKind, init: Option<Vec<f64>>, seed: u64, guidance: Option<&Guidance>) -> Result<SampleOutput> {
        let instructions: Vec<&str> = instructions.iter().map(AsRef::as_ref).collect();
        crate::nn::threads::inference(|| {
            let cond = self.condition(obs, &instructions)?;
            let scheduler = self.scheduler(sampler)?;
            let mut den = NativeDenoiser { net: &self.net, cond };
            sample(scheduler.as_ref(), &mut den, self.shape(instructions.len()), init, seed, guidance)
        })
    }

    /// [`Self::sample_normalized`] mapped to physical actions.
    pub fn sample_chunk<S: AsRef<str>>(&self, obs: &[f64], instructions: &[S], sampler: SamplerKind, init: Option<Vec<f64>>, seed: u64, guidance: Option<&Guidance>) -> Result<SampleOutput> {
        let mut out = self.sample_normalized(obs, instructions, sampler, init, seed, guidance)?;
        let norm = out.sample.clone();
        self.config().action_norm.to_physical(&norm, &mut out.sample);
        Ok(out)
    }
}
