//! LeRobot's `DiffusionConditionalUnet1d` (lerobot 0.4, `policies/diffusion/
//! modeling_diffusion.py`) in candle, with LeRobot's own parameter names, so that a
//! `model.safetensors` written by `lerobot-train` loads by name.
//!
//! It differs from the harness's own U-Net ([`crate::nn::unet1d`]) where LeRobot's does:
//! the time MLP is `diffusion_step_encoder` (sinusoidal -> Linear -> Mish -> Linear), each
//! residual block has its own `cond_encoder` (Mish -> Linear) with FiLM as scale and bias
//! or bias only (`use_film_scale_modulation`), GroupNorm takes `n_groups` as given, the
//! down path resamples with a stride-2 conv (kernel 3, padding 1) and the up path with a
//! transposed conv (kernel 4, stride 2, padding 1) after *every* up level (LeRobot's
//! `is_last` never holds there), and the head is `final_conv`, whose GroupNorm has 8
//! groups whatever `n_groups` says ([`FINAL_GROUPS`]). Activations are channels-last
//! (B, L, C) with the inference ops of [`crate::nn::lerobot_ops`], and the blocks'
//! `cond_encoder`s run as one matmul per step (they all read the same condition).

use crate::nn::denoiser::ChunkNet;
use crate::nn::layers::{sinusoidal, Linear};
use crate::nn::lerobot_ops::{group_norm_mish, mish, ConvCl};
use candle_core::{Result, Tensor};
use candle_nn::init::{DEFAULT_KAIMING_NORMAL, ONE, ZERO};
use candle_nn::{Module, VarBuilder};

/// GroupNorm groups of the head's conv block: LeRobot builds it without passing
/// `n_groups`, so it always has `DiffusionConv1dBlock`'s default of 8.
pub const FINAL_GROUPS: usize = 8;

/// The architecture, as LeRobot's `DiffusionConfig` and the features define it.
#[derive(Debug, Clone, PartialEq)]
pub struct LeRobotUnetConfig {
    pub action_dim: usize,
    /// n_obs_steps x (state + environment-state features).
    pub global_cond_dim: usize,
    pub down_dims: Vec<usize>,
    pub kernel_size: usize,
    pub n_groups: usize,
    pub diffusion_step_embed_dim: usize,
    pub use_film_scale_modulation: bool,
}

/// torch's `nn.Conv1d(c_in, c_out, kernel, stride, padding)` parameters (`weight`, `bias`).
fn conv(c_in: usize, c_out: usize, kernel: usize, padding: usize, stride: usize, vb: VarBuilder) -> Result<ConvCl> {
    let w = vb.get_with_hints((c_out, c_in, kernel), "weight", DEFAULT_KAIMING_NORMAL)?;
    ConvCl::new(&w, vb.get_with_hints(c_out, "bias", ZERO)?, padding, stride)
}

/// `DiffusionConv1dBlock`: Conv1d (padding k // 2) -> GroupNorm -> Mish, as `block.0/1`.
#[derive(Debug, Clone)]
struct ConvBlock {
    conv: ConvCl,
    norm: (Tensor, Tensor),
    groups: usize,
}

impl ConvBlock {
    fn new(c_in: usize, c_out: usize, kernel: usize, groups: usize, vb: VarBuilder) -> Result<Self> {
        let norm = (vb.get_with_hints(c_out, "block.1.weight", ONE)?, vb.get_with_hints(c_out, "block.1.bias", ZERO)?);
        Ok(ConvBlock { conv: conv(c_in, c_out, kernel, kernel / 2, 1, vb.pp("block.0"))?, norm, groups })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        group_norm_mish(&self.conv.forward(x)?, &self.norm.0, &self.norm.1, self.groups)
    }
}

/// `DiffusionConditionalResidualBlock1d`. Its `cond_encoder` (Mish -> Linear) is computed
/// for all blocks at once by [`LeRobotUnet`]; the block gets its slice, `film`.
#[derive(Debug, Clone)]
struct ResBlock {
    conv1: ConvBlock,
    conv2: ConvBlock,
    /// `cond_encoder.1`'s (weight, bias), until they are fused.
    cond_encoder: (Tensor, Tensor),
    /// Offset of this block's FiLM values in the fused encoder's output.
    film_at: usize,
    residual: Option<ConvCl>,
    scale_modulation: bool,
    c_out: usize,
}

impl ResBlock {
    fn new(c_in: usize, c_out: usize, cfg: &LeRobotUnetConfig, vb: VarBuilder) -> Result<Self> {
        let cond_dim = cfg.diffusion_step_embed_dim + cfg.global_cond_dim;
        let film = if cfg.use_film_scale_modulation { 2 * c_out } else { c_out };
        let residual = if c_in != c_out { Some(conv(c_in, c_out, 1, 0, 1, vb.pp("residual_conv"))?) } else { None };
        let enc = vb.pp("cond_encoder.1");
        Ok(ResBlock {
            conv1: ConvBlock::new(c_in, c_out, cfg.kernel_size, cfg.n_groups, vb.pp("conv1"))?,
            conv2: ConvBlock::new(c_out, c_out, cfg.kernel_size, cfg.n_groups, vb.pp("conv2"))?,
            cond_encoder: (enc.get_with_hints((film, cond_dim), "weight", DEFAULT_KAIMING_NORMAL)?, enc.get_with_hints(film, "bias", ZERO)?),
            film_at: 0,
            residual,
            scale_modulation: cfg.use_film_scale_modulation,
            c_out,
        })
    }

    /// `x` (B, L, C_in); `film` the fused cond encoders' (B, total) output.
    fn forward(&self, x: &Tensor, film: &Tensor) -> Result<Tensor> {
        let h = self.conv1.forward(x)?;
        let width = if self.scale_modulation { 2 * self.c_out } else { self.c_out };
        let embed = film.narrow(1, self.film_at, width)?.contiguous()?.unsqueeze(1)?; // (B, 1, width)
        let h = if self.scale_modulation {
            let scale = embed.narrow(2, 0, self.c_out)?;
            let bias = embed.narrow(2, self.c_out, self.c_out)?;
            h.broadcast_mul(&scale)?.broadcast_add(&bias)?
        } else {
            h.broadcast_add(&embed)?
        };
        let h = self.conv2.forward(&h)?;
        match &self.residual {
            Some(r) => h + r.forward(x)?,
            None => h + x,
        }
    }
}

/// torch's `ConvTranspose1d(c, c, 4, stride=2, padding=1)` (output length 2L) as one
/// stride-1 conv of kernel 3 with 2c outputs: output 2m takes x[m-1] w[.., 3] + x[m]
/// w[.., 1], output 2m+1 takes x[m] w[.., 2] + x[m+1] w[.., 0] (the polyphase split of the
/// transposed conv; no zero-stuffed input, one matmul). Channels-last, its (B, L, 2c)
/// output [even phase | odd phase] per position is (B, 2L, c) as it lies in memory.
#[derive(Debug, Clone)]
struct Upsample2 {
    conv: ConvCl,
    channels: usize,
}

impl Upsample2 {
    fn new(channels: usize, vb: VarBuilder) -> Result<Self> {
        // torch's transposed-conv weight is (C_in, C_out, k).
        let w = vb.get_with_hints((channels, channels, 4), "weight", DEFAULT_KAIMING_NORMAL)?;
        let b = vb.get_with_hints(channels, "bias", ZERO)?;
        let tap = |j: usize| -> Result<Tensor> { w.narrow(2, j, 1)?.transpose(0, 1) }; // (C_out, C_in, 1)
        let zero = tap(0)?.zeros_like()?;
        let even = Tensor::cat(&[&tap(3)?, &tap(1)?, &zero], 2)?;
        let odd = Tensor::cat(&[&zero, &tap(2)?, &tap(0)?], 2)?;
        let weight = Tensor::cat(&[&even, &odd], 0)?.contiguous()?;
        Ok(Upsample2 { conv: ConvCl::new(&weight, Tensor::cat(&[&b, &b], 0)?, 1, 1)?, channels })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (b, l, _) = x.dims3()?;
        self.conv.forward(x)?.reshape((b, 2 * l, self.channels))
    }
}

#[derive(Debug, Clone)]
struct DownLevel {
    blocks: [ResBlock; 2],
    /// Stride-2 conv; none at the innermost level.
    downsample: Option<ConvCl>,
}

#[derive(Debug, Clone)]
struct UpLevel {
    blocks: [ResBlock; 2],
    upsample: Upsample2,
}

/// LeRobot's noise (or sample) predictor over normalised action chunks.
#[derive(Debug, Clone)]
pub struct LeRobotUnet {
    cfg: LeRobotUnetConfig,
    step_encoder: (Linear, Linear),
    /// Every block's cond_encoder as one (cond_dim, total) matrix and (total,) bias.
    film: (Tensor, Tensor),
    down: Vec<DownLevel>,
    mid: [ResBlock; 2],
    up: Vec<UpLevel>,
    final_block: ConvBlock,
    final_conv: ConvCl,
}

impl LeRobotUnet {
    /// Builds the network from `vb` rooted at LeRobot's `diffusion.unet`.
    pub fn new(cfg: &LeRobotUnetConfig, vb: VarBuilder) -> Result<Self> {
        if cfg.down_dims.is_empty() || cfg.kernel_size % 2 == 0 || cfg.diffusion_step_embed_dim < 4 {
            candle_core::bail!("lerobot unet: need at least one level, an odd kernel and a step embedding of >= 4");
        }
        let te = cfg.diffusion_step_embed_dim;
        let step_encoder = (
            Linear::new(te, 4 * te, vb.pp("diffusion_step_encoder.1"))?,
            Linear::new(4 * te, te, vb.pp("diffusion_step_encoder.3"))?,
        );
        let mut dims = vec![cfg.action_dim];
        dims.extend(&cfg.down_dims);
        let n = cfg.down_dims.len();
        let mut down = Vec::new();
        for i in 0..n {
            let vb = vb.pp(format!("down_modules.{i}"));
            let (c_in, c_out) = (dims[i], dims[i + 1]);
            let downsample = if i + 1 < n { Some(conv(c_out, c_out, 3, 1, 2, vb.pp("2"))?) } else { None };
            down.push(DownLevel {
                blocks: [ResBlock::new(c_in, c_out, cfg, vb.pp("0"))?, ResBlock::new(c_out, c_out, cfg, vb.pp("1"))?],
                downsample,
            });
        }
        let inner = dims[n];
        let mid = [ResBlock::new(inner, inner, cfg, vb.pp("mid_modules.0"))?, ResBlock::new(inner, inner, cfg, vb.pp("mid_modules.1"))?];
        // up_modules.k mirrors (down_dims[n-1-k] -> down_dims[n-2-k]) and takes its skip.
        let mut up = Vec::new();
        for (k, i) in (1..n).rev().enumerate() {
            let vb = vb.pp(format!("up_modules.{k}"));
            let (c_in, c_out) = (dims[i + 1], dims[i]);
            up.push(UpLevel {
                blocks: [ResBlock::new(2 * c_in, c_out, cfg, vb.pp("0"))?, ResBlock::new(c_out, c_out, cfg, vb.pp("1"))?],
                upsample: Upsample2::new(c_out, vb.pp("2"))?,
            });
        }
        let start = cfg.down_dims[0];
        let mut net = LeRobotUnet {
            cfg: cfg.clone(),
            step_encoder,
            film: (Tensor::zeros(1, candle_core::DType::F32, vb.device())?, Tensor::zeros(1, candle_core::DType::F32, vb.device())?),
            down,
            mid,
            up,
            final_block: ConvBlock::new(start, start, cfg.kernel_size, FINAL_GROUPS, vb.pp("final_conv.0"))?,
            final_conv: conv(start, cfg.action_dim, 1, 0, 1, vb.pp("final_conv.1"))?,
        };
        net.fuse_cond_encoders()?;
        Ok(net)
    }

    fn blocks_mut(&mut self) -> impl Iterator<Item = &mut ResBlock> {
        let down = self.down.iter_mut().flat_map(|l| l.blocks.iter_mut());
        let up = self.up.iter_mut().flat_map(|l| l.blocks.iter_mut());
        down.chain(self.mid.iter_mut()).chain(up)
    }

    fn fuse_cond_encoders(&mut self) -> Result<()> {
        let (mut ws, mut bs, mut at) = (Vec::new(), Vec::new(), 0);
        for block in self.blocks_mut() {
            block.film_at = at;
            at += block.cond_encoder.1.dim(0)?;
            ws.push(block.cond_encoder.0.clone());
            bs.push(block.cond_encoder.1.clone());
        }
        self.film = (Tensor::cat(&ws, 0)?.t()?.contiguous()?, Tensor::cat(&bs, 0)?);
        Ok(())
    }

    pub fn config(&self) -> &LeRobotUnetConfig {
        &self.cfg
    }
}

impl ChunkNet for LeRobotUnet {
    /// `sample` (B, H, A), `t` (B,) diffusion timesteps, `global_cond` (B, G) -> (B, H, A).
    fn forward(&self, sample: &Tensor, t: &Tensor, global_cond: &Tensor) -> Result<Tensor> {
        let temb = sinusoidal(t, self.cfg.diffusion_step_embed_dim)?;
        let temb = self.step_encoder.1.forward(&mish(&self.step_encoder.0.forward(&temb)?)?)?;
        let cond = mish(&Tensor::cat(&[&temb, global_cond], 1)?)?;
        let film = cond.matmul(&self.film.0)?.broadcast_add(&self.film.1)?;
        let mut x = sample.contiguous()?; // (B, H, A) is channels-last already
        let mut skips = Vec::with_capacity(self.down.len());
        for level in &self.down {
            x = level.blocks[0].forward(&x, &film)?;
            x = level.blocks[1].forward(&x, &film)?;
            skips.push(x.clone());
            if let Some(d) = &level.downsample {
                x = d.forward(&x)?;
            }
        }
        for b in &self.mid {
            x = b.forward(&x, &film)?;
        }
        for level in &self.up {
            let skip = skips.pop().expect("one skip per up level");
            x = Tensor::cat(&[&x, &skip], 2)?;
            x = level.blocks[0].forward(&x, &film)?;
            x = level.blocks[1].forward(&x, &film)?;
            x = level.upsample.forward(&x)?;
        }
        self.final_conv.forward(&self.final_block.forward(&x)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};
    use std::collections::HashMap;

    /// torch's ConvTranspose1d(k = 4, stride 2, padding 1) by its definition:
    /// y[o, t] = b[o] + sum over c, i, j with t = 2 i + j - 1 of x[c, i] w[c, o, j].
    fn transposed_by_definition(x: &[f32], w: &[f32], b: &[f32], c: usize, l: usize) -> Vec<f32> {
        let mut y = vec![0f32; c * 2 * l];
        for o in 0..c {
            for t in 0..2 * l {
                let mut acc = b[o];
                for ci in 0..c {
                    for i in 0..l {
                        let j = t as i64 + 1 - 2 * i as i64;
                        if (0..4).contains(&j) {
                            acc += x[ci * l + i] * w[(ci * c + o) * 4 + j as usize];
                        }
                    }
                }
                y[o * 2 * l + t] = acc;
            }
        }
        y
    }

    #[test]
    fn the_polyphase_upsample_is_torchs_transposed_conv() {
        let (c, l) = (3, 5);
        let dev = Device::Cpu;
        let w: Vec<f32> = (0..c * c * 4).map(|i| ((i * 37 % 17) as f32 - 8.0) / 7.0).collect();
        let b: Vec<f32> = (0..c).map(|i| i as f32 * 0.3 - 0.2).collect();
        let x: Vec<f32> = (0..c * l).map(|i| ((i * 13 % 11) as f32 - 5.0) / 3.0).collect();
        let mut weights = HashMap::new();
        weights.insert("weight".to_string(), Tensor::from_vec(w.clone(), (c, c, 4), &dev).unwrap());
        weights.insert("bias".to_string(), Tensor::from_vec(b.clone(), c, &dev).unwrap());
        let up = Upsample2::new(c, VarBuilder::from_tensors(weights, DType::F32, &dev)).unwrap();
        let x_cl = Tensor::from_vec(x.clone(), (1, c, l), &dev).unwrap().transpose(1, 2).unwrap().contiguous().unwrap();
        let got = up.forward(&x_cl).unwrap();
        assert_eq!(got.dims(), &[1, 2 * l, c]);
        let got = got.transpose(1, 2).unwrap().contiguous().unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let want = transposed_by_definition(&x, &w, &b, c, l);
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() < 1e-5, "{got:?} != {want:?}");
        }
    }
}
