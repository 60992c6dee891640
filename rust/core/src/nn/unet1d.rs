//! The conditional 1-D temporal U-Net of Diffusion Policy (Chi et al.): residual Conv1d
//! blocks with GroupNorm and Mish, FiLM-conditioned on a sinusoidal time embedding
//! concatenated with a global (observation) condition. Input and output are action
//! chunks (B, H, A); H must be divisible by 2^(levels - 1).

use crate::nn::layers::{film, mish, sinusoidal, Conv1d, GroupNorm, Linear};
use candle_core::{Result, Tensor};
use candle_nn::{Module, VarBuilder};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct UnetConfig {
    /// Channel width of each resolution level (Diffusion Policy: [256, 512, 1024]; the
    /// default is sized for CPU training and a small checkpoint).
    pub down_dims: Vec<usize>,
    pub kernel_size: usize,
    pub n_groups: usize,
    /// Width of the sinusoidal time embedding.
    pub time_embed_dim: usize,
    /// Multiplies t before the sinusoidal embedding (1 for integer diffusion steps;
    /// flow times in [0, 1] are spread over a comparable range).
    pub time_scale: f64,
}

impl Default for UnetConfig {
    fn default() -> Self {
        UnetConfig {
            down_dims: vec![32, 64, 128],
            kernel_size: 5,
            n_groups: 8,
            time_embed_dim: 64,
            time_scale: 1.0,
        }
    }
}

/// Conv1d -> GroupNorm -> Mish.
#[derive(Debug, Clone)]
struct ConvBlock {
    conv: Conv1d,
    norm: GroupNorm,
}

impl ConvBlock {
    fn new(c_in: usize, c_out: usize, cfg: &UnetConfig, vb: VarBuilder) -> Result<Self> {
        Ok(ConvBlock {
            conv: Conv1d::new(c_in, c_out, cfg.kernel_size, cfg.kernel_size / 2, 1, vb.pp("conv"))?,
            norm: GroupNorm::new(cfg.n_groups.min(c_out), c_out, vb.pp("norm"))?,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        mish(&self.norm.forward(&self.conv.forward(x)?)?)
    }
}

/// Two conv blocks with a FiLM (per-channel scale and bias from the condition) between
/// them and a residual connection (1x1 conv when the width changes).
#[derive(Debug, Clone)]
struct ResBlock {
    first: ConvBlock,
    second: ConvBlock,
    film: Linear,
    residual: Option<Conv1d>,
}

impl ResBlock {
    fn new(c_in: usize, c_out: usize, cond_dim: usize, cfg: &UnetConfig, vb: VarBuilder) -> Result<Self> {
        let residual = if c_in != c_out {
            Some(Conv1d::new(c_in, c_out, 1, 0, 1, vb.pp("residual"))?)
        } else {
            None
        };
        Ok(ResBlock {
            first: ConvBlock::new(c_in, c_out, cfg, vb.pp("first"))?,
            second: ConvBlock::new(c_out, c_out, cfg, vb.pp("second"))?,
            film: Linear::new(cond_dim, 2 * c_out, vb.pp("film"))?,
            residual,
        })
    }

    /// `cond` is the already Mish-activated condition (shared by every block).
    fn forward(&self, x: &Tensor, cond: &Tensor) -> Result<Tensor> {
        let h = self.first.forward(x)?;
        let h = self.second.forward(&film(&h, &self.film.forward(cond)?)?)?;
        match &self.residual {
            Some(r) => h + r.forward(x)?,
            None => h + x,
        }
    }
}

#[derive(Debug, Clone)]
struct Level {
    blocks: [ResBlock; 2],
    /// Stride-2 conv (down path, none at the innermost level) or nearest upsampling +
    /// conv (up path).
    resample: Option<Conv1d>,
}

/// The network eps_theta / v_theta(a_t, t, cond).
#[derive(Debug, Clone)]
pub struct ConditionalUnet1d {
    cfg: UnetConfig,
    time_mlp: (Linear, Linear),
    down: Vec<Level>,
    mid: [ResBlock; 2],
    up: Vec<Level>,
    head: (ConvBlock, Conv1d),
}

impl ConditionalUnet1d {
    pub fn new(action_dim: usize, global_cond_dim: usize, cfg: &UnetConfig, vb: VarBuilder) -> Result<Self> {
        if cfg.down_dims.is_empty() || cfg.kernel_size % 2 == 0 || cfg.time_embed_dim < 4 {
            candle_core::bail!("unet: need at least one level, an odd kernel and a time embedding of >= 4");
        }
        let te = cfg.time_embed_dim;
        let time_mlp = (Linear::new(te, 4 * te, vb.pp("time.0"))?, Linear::new(4 * te, te, vb.pp("time.1"))?);
        let cond_dim = te + global_cond_dim;
        let n = cfg.down_dims.len();
        let mut dims = vec![action_dim];
        dims.extend(&cfg.down_dims);
        let mut down = Vec::new();
        for i in 0..n {
            let vb = vb.pp(format!("down.{i}"));
            let (c_in, c_out) = (dims[i], dims[i + 1]);
            let resample = if i + 1 < n {
                Some(Conv1d::new(c_out, c_out, 3, 1, 2, vb.pp("resample"))?)
            } else {
                None
            };
            down.push(Level {
                blocks: [ResBlock::new(c_in, c_out, cond_dim, cfg, vb.pp("0"))?, ResBlock::new(c_out, c_out, cond_dim, cfg, vb.pp("1"))?],
                resample,
            });
        }
        let inner = dims[n];
        let mid = [ResBlock::new(inner, inner, cond_dim, cfg, vb.pp("mid.0"))?, ResBlock::new(inner, inner, cond_dim, cfg, vb.pp("mid.1"))?];
        let mut up = Vec::new();
        // Up path (as in Diffusion Policy): from the innermost level outwards, each
        // consumes the skip of the level it mirrors and upsamples; the outermost skip is
        // not used.
        for i in (1..n).rev() {
            let vb = vb.pp(format!("up.{i}"));
            let (c_in, c_out) = (dims[i + 1], dims[i]);
            up.push(Level {
                blocks: [ResBlock::new(2 * c_in, c_out, cond_dim, cfg, vb.pp("0"))?, ResBlock::new(c_out, c_out, cond_dim, cfg, vb.pp("1"))?],
                resample: Some(Conv1d::new(c_out, c_out, 3, 1, 1, vb.pp("resample"))?),
            });
        }
        let start = dims[1];
        let head = (ConvBlock::new(start, start, cfg, vb.pp("head.0"))?, Conv1d::new(start, action_dim, 1, 0, 1, vb.pp("head.1"))?);
        Ok(ConditionalUnet1d {
            cfg: cfg.clone(),
            time_mlp,
            down,
            mid,
            up,
            head,
        })
    }

    /// `sample` (B, H, A), `t` (B,) times, `global_cond` (B, G) -> (B, H, A).
    pub fn forward(&self, sample: &Tensor, t: &Tensor, global_cond: &Tensor) -> Result<Tensor> {
        let temb = sinusoidal(&(t * self.cfg.time_scale)?, self.cfg.time_embed_dim)?;
        let temb = self.time_mlp.1.forward(&mish(&self.time_mlp.0.forward(&temb)?)?)?;
        let cond = mish(&Tensor::cat(&[&temb, global_cond], 1)?)?;
        let mut x = sample.transpose(1, 2)?.contiguous()?;
        let mut skips = Vec::new();
        for level in &self.down {
            x = level.blocks[0].forward(&x, &cond)?;
            x = level.blocks[1].forward(&x, &cond)?;
            skips.push(x.clone());
            if let Some(r) = &level.resample {
                x = r.forward(&x)?;
            }
        }
        for b in &self.mid {
            x = b.forward(&x, &cond)?;
        }
        for level in &self.up {
            let skip = skips.pop().expect("one skip per up level");
            x = Tensor::cat(&[&x, &skip], 1)?;
            x = level.blocks[0].forward(&x, &cond)?;
            x = level.blocks[1].forward(&x, &cond)?;
            if let Some(r) = &level.resample {
                x = r.forward_upsampled(&x, 2)?;
            }
        }
        let y = self.head.1.forward(&self.head.0.forward(&x)?)?;
        y.transpose(1, 2)?.contiguous()
    }
}
