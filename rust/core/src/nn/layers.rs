//! Small building blocks shared by the policy U-Net and PANet, written with candle ops
//! that all have a backward pass (candle's fused layer-norm and `mish` either lack one
//! or overflow for large inputs).
//!
//! Sampling a chunk runs a forward pass per denoising step on tiny tensors, where the
//! cost is the number of ops rather than arithmetic; so Mish and GroupNorm also have a
//! fused single-op path, taken whenever no gradient is tracked (frozen weights).

use candle_core::{CpuStorage, CustomOp1, Layout, Result, Shape, Tensor, D};
use candle_nn::{Linear, Module, VarBuilder};

fn softplus(x: f32) -> f32 {
    x.max(0.0) + (-x.abs()).exp().ln_1p()
}

/// The contiguous f32 values of a custom op's input.
fn values<'a>(s: &'a CpuStorage, l: &Layout) -> Result<&'a [f32]> {
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&s.as_slice::<f32>()?[a..b]),
        None => candle_core::bail!("fused op on a non-contiguous tensor"),
    }
}

struct FusedMish;

impl CustomOp1 for FusedMish {
    fn name(&self) -> &'static str {
        "fused-mish"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let out = values(s, l)?.iter().map(|&x| x * softplus(x).tanh()).collect();
        Ok((CpuStorage::F32(out), l.shape().clone()))
    }
}

/// Mish(x) = x tanh(softplus(x)), with softplus(x) = relu(x) + ln(1 + e^-|x|) so that
/// neither the value nor the gradient overflows.
pub fn mish(x: &Tensor) -> Result<Tensor> {
    if !x.track_op() && x.dtype() == candle_core::DType::F32 {
        return x.contiguous()?.apply_op1_no_bwd(&FusedMish);
    }
    let softplus = (x.relu()? + (x.abs()?.neg()?.exp()? + 1.0)?.log()?)?;
    x * softplus.tanh()?
}

/// Normalises each of `groups` contiguous blocks of every batch row to zero mean and
/// unit variance (GroupNorm without its affine part).
struct FusedGroupNorm {
    groups: usize,
    eps: f32,
}

impl CustomOp1 for FusedGroupNorm {
    fn name(&self) -> &'static str {
        "fused-group-norm"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = values(s, l)?;
        let per = x.len() / (l.dims()[0] * self.groups);
        let mut out = Vec::with_capacity(x.len());
        for g in x.chunks(per) {
            let mean = g.iter().sum::<f32>() / per as f32;
            let var = g.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / per as f32;
            let inv = 1.0 / (var + self.eps).sqrt();
            out.extend(g.iter().map(|v| (v - mean) * inv));
        }
        Ok((CpuStorage::F32(out), l.shape().clone()))
    }
}

/// GroupNorm over (B, C, L) inputs, with the parameter names of candle's.
#[derive(Debug, Clone)]
pub struct GroupNorm {
    weight: Tensor,
    bias: Tensor,
    groups: usize,
}

impl GroupNorm {
    pub fn new(groups: usize, channels: usize, vb: VarBuilder) -> Result<Self> {
        if groups == 0 || channels % groups != 0 {
            candle_core::bail!("{channels} channels do not split into {groups} groups");
        }
        Ok(GroupNorm {
            weight: vb.get_with_hints(channels, "weight", candle_nn::init::ONE)?,
            bias: vb.get_with_hints(channels, "bias", candle_nn::init::ZERO)?,
            groups,
        })
    }
}

impl Module for GroupNorm {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (b, c, l) = x.dims3()?;
        let normed = if !x.track_op() && x.dtype() == candle_core::DType::F32 {
            x.contiguous()?.apply_op1_no_bwd(&FusedGroupNorm { groups: self.groups, eps: 1e-5 })?
        } else {
            let g = x.reshape((b, self.groups, (c / self.groups) * l))?;
            let gc = g.broadcast_sub(&g.mean_keepdim(2)?)?;
            let var = gc.sqr()?.mean_keepdim(2)?;
            gc.broadcast_div(&(var + 1e-5)?.sqrt()?)?.reshape((b, c, l))?
        };
        normed.broadcast_mul(&self.weight.reshape((1, c, 1))?)?.broadcast_add(&self.bias.reshape((1, c, 1))?)
    }
}

/// Sinusoidal embedding of a (B,) vector of times: (B, dim), sin then cos.
pub fn sinusoidal(t: &Tensor, dim: usize) -> Result<Tensor> {
    let half = dim / 2;
    let scale = (10_000f64).ln() / (half.max(2) - 1) as f64;
    let freqs: Vec<f32> = (0..half).map(|i| (-(i as f64) * scale).exp() as f32).collect();
    let freqs = Tensor::from_vec(freqs, (1, half), t.device())?;
    let args = t.unsqueeze(1)?.broadcast_mul(&freqs)?;
    Tensor::cat(&[args.sin()?, args.cos()?], 1)
}

/// Layer normalisation over the last dimension.
#[derive(Debug, Clone)]
pub struct LayerNorm {
    weight: Tensor,
    bias: Tensor,
}

impl LayerNorm {
    pub fn new(dim: usize, vb: VarBuilder) -> Result<Self> {
        Ok(LayerNorm {
            weight: vb.get_with_hints(dim, "weight", candle_nn::init::ONE)?,
            bias: vb.get_with_hints(dim, "bias", candle_nn::init::ZERO)?,
        })
    }
}

impl Module for LayerNorm {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mean = x.mean_keepdim(D::Minus1)?;
        let xc = x.broadcast_sub(&mean)?;
        let var = xc.sqr()?.mean_keepdim(D::Minus1)?;
        xc.broadcast_div(&(var + 1e-5)?.sqrt()?)?.broadcast_mul(&self.weight)?.broadcast_add(&self.bias)
    }
}

/// Multi-head attention of queries (B, Lq, D) over keys/values (B, Lk, D), with an
/// optional additive key bias (B, Lk): 0 for real tokens, a large negative for padding.
#[derive(Debug, Clone)]
pub struct Attention {
    q: Linear,
    k: Linear,
    v: Linear,
    o: Linear,
    heads: usize,
}

impl Attention {
    pub fn new(dim: usize, heads: usize, vb: VarBuilder) -> Result<Self> {
        if heads == 0 || dim % heads != 0 {
            candle_core::bail!("attention width {dim} is not a multiple of {heads} heads");
        }
        Ok(Attention {
            q: candle_nn::linear(dim, dim, vb.pp("q"))?,
            k: candle_nn::linear(dim, dim, vb.pp("k"))?,
            v: candle_nn::linear(dim, dim, vb.pp("v"))?,
            o: candle_nn::linear(dim, dim, vb.pp("o"))?,
            heads,
        })
    }

    pub fn forward(&self, xq: &Tensor, xkv: &Tensor, key_bias: Option<&Tensor>) -> Result<Tensor> {
        let (b, lq, d) = xq.dims3()?;
        let lk = xkv.dim(1)?;
        let dh = d / self.heads;
        let split = |x: Tensor, l: usize| x.reshape((b, l, self.heads, dh))?.transpose(1, 2)?.contiguous();
        let q = split(self.q.forward(xq)?, lq)?;
        let k = split(self.k.forward(xkv)?, lk)?;
        let v = split(self.v.forward(xkv)?, lk)?;
        let mut scores = (q.matmul(&k.t()?)? / (dh as f64).sqrt())?;
        if let Some(bias) = key_bias {
            scores = scores.broadcast_add(&bias.reshape((b, 1, 1, lk))?)?;
        }
        let att = candle_nn::ops::softmax(&scores, D::Minus1)?;
        let out = att.matmul(&v)?.transpose(1, 2)?.reshape((b, lq, d))?;
        self.o.forward(&out)
    }
}

/// Position-wise feed-forward block: Linear -> GELU -> Linear.
#[derive(Debug, Clone)]
pub struct FeedForward {
    up: Linear,
    down: Linear,
}

impl FeedForward {
    pub fn new(dim: usize, hidden: usize, vb: VarBuilder) -> Result<Self> {
        Ok(FeedForward {
            up: candle_nn::linear(dim, hidden, vb.pp("up"))?,
            down: candle_nn::linear(hidden, dim, vb.pp("down"))?,
        })
    }
}

impl Module for FeedForward {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.down.forward(&self.up.forward(x)?.gelu()?)
    }
}

/// Conv1d. Stride 1 runs as an explicit unfold (k shifted slices) and one matmul,
/// because candle 0.11's conv1d input gradient is wrong for kernel 5 on batches > 1
/// (checked against finite differences); strided convs use candle's, whose gradient is
/// right there.
#[derive(Debug, Clone)]
pub struct Conv1d {
    conv: candle_nn::Conv1d,
    kernel: usize,
    padding: usize,
    stride: usize,
}

impl Conv1d {
    pub fn new(c_in: usize, c_out: usize, kernel: usize, padding: usize, stride: usize, vb: VarBuilder) -> Result<Self> {
        let cfg = candle_nn::Conv1dConfig { stride, padding, ..Default::default() };
        Ok(Conv1d {
            conv: candle_nn::conv1d(c_in, c_out, kernel, cfg, vb)?,
            kernel,
            padding,
            stride,
        })
    }
}

impl Module for Conv1d {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        if self.stride != 1 {
            return self.conv.forward(x);
        }
        let (_, c_in, l) = x.dims3()?;
        let xp = if self.padding > 0 { x.pad_with_zeros(2, self.padding, self.padding)? } else { x.clone() };
        let l_out = l + 2 * self.padding + 1 - self.kernel;
        // cols[b, j * c_in + c, t] = xp[b, c, t + j]; the weight is laid out to match.
        let cols = if self.kernel == 1 {
            xp
        } else {
            let shifted: Vec<Tensor> = (0..self.kernel).map(|j| xp.narrow(2, j, l_out)).collect::<Result<_>>()?;
            Tensor::cat(&shifted, 1)?
        };
        let w = self.conv.weight();
        let c_out = w.dim(0)?;
        let w = w.permute((0, 2, 1))?.reshape((c_out, self.kernel * c_in))?;
        let y = w.broadcast_matmul(&cols)?;
        match self.conv.bias() {
            Some(b) => y.broadcast_add(&b.reshape((1, c_out, 1))?),
            None => Ok(y),
        }
    }
}
