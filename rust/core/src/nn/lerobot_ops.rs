//! Inference-only CPU ops of the native LeRobot U-Net ([`crate::nn::lerobot_unet`]), which
//! keeps its activations channels-last, (B, L, C): a convolution is then one im2col of
//! contiguous C-runs and one matmul whose (B * L, C_out) result is already the next
//! layer's input, with no transposes between layers.
//!
//! Why: profiling the channels-first version at B = 1 put ~20% of a chunk in Mish's three
//! transcendentals (expm1, log1p, tanh) and ~10% in strided copies (the unfold's shifted
//! views, the transposes around each conv). No backward passes: these nets are not trained
//! here (the trained networks use [`crate::nn::fused`]).

use crate::nn::fused::values;
use candle_core::{CpuStorage, CustomOp1, CustomOp3, Layout, Result, Shape, Tensor};

/// mish(x) = x tanh(softplus(x)) = x n / (n + 2) with n = e^x (e^x + 2): one exp instead of
/// three transcendentals; beyond x = 20, tanh(softplus(x)) is 1 in f32.
fn mish1(x: f32) -> f32 {
    if x > 20.0 {
        return x;
    }
    let e = x.exp();
    let n = e * (e + 2.0);
    x * n / (n + 2.0)
}

struct FastMish;

impl CustomOp1 for FastMish {
    fn name(&self) -> &'static str {
        "lerobot-mish"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        Ok((CpuStorage::F32(values(s, l)?.iter().map(|&x| mish1(x)).collect()), l.shape().clone()))
    }
}

/// Mish of any tensor.
pub fn mish(x: &Tensor) -> Result<Tensor> {
    x.contiguous()?.apply_op1_no_bwd(&FastMish)
}

/// im2col of a channels-last (B, L, C) input for a conv of `kernel` taps, zero `padding`
/// each side and `stride`: (B * L_out, kernel * C), row b * L_out + t holding the input
/// rows t * stride + j - padding (j = 0..kernel) side by side, zeros outside.
struct Im2Col {
    kernel: usize,
    padding: usize,
    stride: usize,
}

impl Im2Col {
    fn out_len(&self, l: usize) -> usize {
        (l + 2 * self.padding - self.kernel) / self.stride + 1
    }
}

impl CustomOp1 for Im2Col {
    fn name(&self) -> &'static str {
        "lerobot-im2col"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = values(s, l)?;
        let (b, len, c) = l.shape().dims3()?;
        if len + 2 * self.padding < self.kernel {
            candle_core::bail!("conv input of length {len} is shorter than its kernel {}", self.kernel);
        }
        let l_out = self.out_len(len);
        let row = self.kernel * c;
        let mut out = vec![0f32; b * l_out * row];
        for bi in 0..b {
            for t in 0..l_out {
                let dst = &mut out[(bi * l_out + t) * row..][..row];
                for j in 0..self.kernel {
                    let src = (t * self.stride + j) as isize - self.padding as isize;
                    if (0..len as isize).contains(&src) {
                        let at = (bi * len + src as usize) * c;
                        dst[j * c..(j + 1) * c].copy_from_slice(&x[at..at + c]);
                    }
                }
            }
        }
        Ok((CpuStorage::F32(out), Shape::from((b * l_out, row))))
    }
}

/// A conv over channels-last (B, L, C_in) -> (B, L_out, C_out) with a frozen weight laid
/// out as the (kernel * C_in, C_out) matmul operand.
#[derive(Debug, Clone)]
pub struct ConvCl {
    weight: Tensor,
    bias: Tensor,
    kernel: usize,
    padding: usize,
    stride: usize,
}

impl ConvCl {
    /// From torch's Conv1d weight (C_out, C_in, k) and bias (C_out,).
    pub fn new(weight: &Tensor, bias: Tensor, padding: usize, stride: usize) -> Result<Self> {
        let (c_out, c_in, kernel) = weight.dims3()?;
        if stride == 0 {
            candle_core::bail!("conv stride must be > 0");
        }
        let weight = weight.permute((2, 1, 0))?.contiguous()?.reshape((kernel * c_in, c_out))?;
        Ok(ConvCl { weight, bias, kernel, padding, stride })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (b, l, c) = x.dims3()?;
        let cols = if self.kernel == 1 && self.stride == 1 && self.padding == 0 {
            x.reshape((b * l, c))?
        } else {
            x.contiguous()?.apply_op1_no_bwd(&Im2Col { kernel: self.kernel, padding: self.padding, stride: self.stride })?
        };
        let l_out = cols.dim(0)? / b;
        cols.matmul(&self.weight)?.broadcast_add(&self.bias)?.reshape((b, l_out, self.weight.dim(1)?))
    }
}

/// GroupNorm (torch's: biased variance, eps 1e-5, per-channel affine) followed by Mish,
/// over a channels-last (B, L, C) input: one pass for the moments, one for the output.
struct GroupNormMish {
    groups: usize,
}

const GN_EPS: f32 = 1e-5;

impl CustomOp3 for GroupNormMish {
    fn name(&self) -> &'static str {
        "lerobot-group-norm-mish"
    }

    fn cpu_fwd(&self, sx: &CpuStorage, lx: &Layout, sw: &CpuStorage, lw: &Layout, sb: &CpuStorage, lb: &Layout) -> Result<(CpuStorage, Shape)> {
        let (x, w, bias) = (values(sx, lx)?, values(sw, lw)?, values(sb, lb)?);
        let (b, l, c) = lx.shape().dims3()?;
        if self.groups == 0 || c % self.groups != 0 || w.len() != c || bias.len() != c {
            candle_core::bail!("group norm of {c} channels into {} groups", self.groups);
        }
        let per = c / self.groups;
        let n = (per * l) as f32;
        let mut out = vec![0f32; x.len()];
        let mut stats = vec![(0f32, 0f32); self.groups];
        for bi in 0..b {
            let xb = &x[bi * l * c..][..l * c];
            for (g, st) in stats.iter_mut().enumerate() {
                let mean = xb.chunks(c).map(|r| r[g * per..(g + 1) * per].iter().sum::<f32>()).sum::<f32>() / n;
                let var = xb.chunks(c).map(|r| r[g * per..(g + 1) * per].iter().map(|v| (v - mean) * (v - mean)).sum::<f32>()).sum::<f32>() / n;
                *st = (mean, 1.0 / (var + GN_EPS).sqrt());
            }
            for (row_in, row_out) in xb.chunks(c).zip(out[bi * l * c..][..l * c].chunks_mut(c)) {
                for (ch, (o, v)) in row_out.iter_mut().zip(row_in).enumerate() {
                    let (mean, inv) = stats[ch / per];
                    *o = mish1((v - mean) * inv * w[ch] + bias[ch]);
                }
            }
        }
        Ok((CpuStorage::F32(out), lx.shape().clone()))
    }
}

/// Mish(GroupNorm(x)) of a channels-last (B, L, C) input.
pub fn group_norm_mish(x: &Tensor, weight: &Tensor, bias: &Tensor, groups: usize) -> Result<Tensor> {
    x.contiguous()?.apply_op3_no_bwd(&weight.contiguous()?, &bias.contiguous()?, &GroupNormMish { groups })
}
