//! Small building blocks shared by the policy U-Net and PANet, with backward passes for
//! training (candle's fused layer-norm and `mish` either lack one or overflow for large
//! inputs). Mish, GroupNorm and the bias adds are single custom ops with hand-written
//! gradients ([`fused`]): few ops matter both when sampling (a forward pass per
//! denoising step on tiny tensors) and when training.

use crate::nn::fused_attention::{self, inference_for};
use crate::nn::fused_conv::{Conv, FrozenConv, FROZEN_BELOW};
use crate::nn::{fused, fused_gemm};
use candle_core::{DType, Result, Tensor, D};
use candle_nn::{Module, VarBuilder};
use std::sync::OnceLock;

/// Mish(x) = x tanh(softplus(x)), one fused op with its own backward.
pub fn mish(x: &Tensor) -> Result<Tensor> {
    x.contiguous()?.apply_op1(fused::Mish)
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
        x.contiguous()?.apply_op3(&self.weight, &self.bias, fused::GroupNorm { groups: self.groups })
    }
}

/// A dense layer with candle's parameter names and initialisation, whose bias gradient
/// is one pass over the rows (see [`fused`]); inputs of any rank, features last.
#[derive(Debug, Clone)]
pub struct Linear {
    weight: Tensor,
    bias: Tensor,
}

impl Linear {
    pub fn new(d_in: usize, d_out: usize, vb: VarBuilder) -> Result<Self> {
        let l = candle_nn::linear(d_in, d_out, vb)?;
        let bias = l.bias().cloned().ok_or_else(|| candle_core::Error::Msg("linear without bias".into()))?;
        Ok(Linear { weight: l.weight().clone(), bias })
    }
}

impl Module for Linear {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let dims = x.dims().to_vec();
        let (k, lead) = match dims.split_last() {
            Some((k, lead)) => (*k, lead),
            None => candle_core::bail!("linear layer on a scalar"),
        };
        let rows: usize = lead.iter().product();
        let mut shape = lead.to_vec();
        shape.push(self.weight.dim(0)?);
        let x2 = x.contiguous()?.reshape((rows, k))?;
        if fused::fused_for(x) {
            return x2.apply_op3(&self.weight, &self.bias, fused_gemm::Dense)?.reshape(shape);
        }
        add_bias(&x2.matmul(&self.weight.t()?)?, &self.bias)?.reshape(shape)
    }
}

/// x + bias along the last dimension.
fn add_bias(x: &Tensor, bias: &Tensor) -> Result<Tensor> {
    if x.dtype() != DType::F32 {
        return x.broadcast_add(bias);
    }
    x.contiguous()?.apply_op2(&bias.contiguous()?, fused::BiasAdd)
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
        if inference_for(&[x, &self.weight, &self.bias]) {
            return x.contiguous()?.apply_op3_no_bwd(&self.weight, &self.bias, &fused_attention::LayerNorm { eps: 1e-5 });
        }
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
            q: Linear::new(dim, dim, vb.pp("q"))?,
            k: Linear::new(dim, dim, vb.pp("k"))?,
            v: Linear::new(dim, dim, vb.pp("v"))?,
            o: Linear::new(dim, dim, vb.pp("o"))?,
            heads,
        })
    }

    pub fn forward(&self, xq: &Tensor, xkv: &Tensor, key_bias: Option<&Tensor>) -> Result<Tensor> {
        let (b, lq, d) = xq.dims3()?;
        let lk = xkv.dim(1)?;
        let dh = d / self.heads;
        let (q, k, v) = (self.q.forward(xq)?, self.k.forward(xkv)?, self.v.forward(xkv)?);
        if inference_for(&[&q, &k, &v]) && key_bias.map_or(true, |kb| !kb.track_op()) {
            let key_bias = key_bias.map(|kb| kb.flatten_all()?.to_dtype(DType::F32)?.to_vec1::<f32>()).transpose()?;
            let core = fused_attention::AttentionCore { heads: self.heads, key_bias };
            return self.o.forward(&q.contiguous()?.apply_op3_no_bwd(&k.contiguous()?, &v.contiguous()?, &core)?);
        }
        let split = |x: Tensor, l: usize| x.reshape((b, l, self.heads, dh))?.transpose(1, 2)?.contiguous();
        let (q, k, v) = (split(q, lq)?, split(k, lk)?, split(v, lk)?);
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
            up: Linear::new(dim, hidden, vb.pp("up"))?,
            down: Linear::new(hidden, dim, vb.pp("down"))?,
        })
    }
}

impl Module for FeedForward {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.down.forward(&self.up.forward(x)?.gelu()?)
    }
}

/// Conv1d as an explicit unfold (k shifted slices) and one 2-D matmul, strided convs by
/// keeping every stride-th output: candle 0.11's conv1d gradients are wrong for kernel 5
/// on batches > 1 (input) and for stride 2 (weight), checked against finite differences.
#[derive(Debug, Clone)]
pub struct Conv1d {
    weight: Tensor,
    /// A frozen weight as the op graph's (k*C_in, C_out) matmul operand, laid out on the
    /// graph's first forward: only [`fused::Kernels::Graph`] (the tests' reference) and a
    /// conv without a bias use it, so a loaded policy does not hold a second copy of every
    /// conv weight it never reads. A trained weight is re-laid out each forward so that it
    /// gets a gradient.
    frozen: OnceLock<Tensor>,
    /// A frozen weight laid out k-major for [`FrozenConv`] (small batches), once.
    kmajor: Option<Tensor>,
    bias: Option<Tensor>,
    kernel: usize,
    padding: usize,
    stride: usize,
}

impl Conv1d {
    pub fn new(c_in: usize, c_out: usize, kernel: usize, padding: usize, stride: usize, vb: VarBuilder) -> Result<Self> {
        if stride == 0 {
            candle_core::bail!("conv1d stride must be > 0");
        }
        let cfg = candle_nn::Conv1dConfig { stride, padding, ..Default::default() };
        let conv = candle_nn::conv1d(c_in, c_out, kernel, cfg, vb)?;
        let weight = conv.weight().clone();
        let kmajor = if weight.is_variable() { None } else { Some(Conv::kmajor_weight(&weight)?) };
        Ok(Conv1d { weight, frozen: OnceLock::new(), kmajor, bias: conv.bias().cloned(), kernel, padding, stride })
    }

    /// w[o, c, j] as rows j * C_in + c of a contiguous (k*C_in, C_out) matrix.
    fn matmul_weight(w: &Tensor) -> Result<Tensor> {
        let (c_out, c_in, k) = w.dims3()?;
        w.permute((2, 1, 0))?.contiguous()?.reshape((k * c_in, c_out))
    }

    /// The conv of `x` upsampled by `factor` (nearest: each position repeated).
    pub fn forward_upsampled(&self, x: &Tensor, factor: usize) -> Result<Tensor> {
        if let Some(y) = self.fused_op(x, factor)? {
            return Ok(y);
        }
        let (b, c, l) = x.dims3()?;
        let up = x.unsqueeze(3)?.broadcast_as((b, c, l, factor))?.reshape((b, c, factor * l))?;
        self.graph_forward(&up)
    }

    /// An f32 conv with a bias is one op ([`Conv`]) unless this thread runs the op graph
    /// ([`fused::Kernels::Graph`]); `None` then. A frozen conv of fewer than
    /// [`FROZEN_BELOW`] GEMM columns whose input tracks no gradient (sampling at small
    /// batches) runs as [`FrozenConv`], with bit-identical outputs.
    fn fused_op(&self, x: &Tensor, upsample: usize) -> Result<Option<Tensor>> {
        let Some(bias) = self.bias.as_ref().filter(|_| fused::fused_for(x)) else {
            return Ok(None);
        };
        let op = Conv::new(self.kernel, self.padding, self.stride, upsample);
        let frozen = self.kmajor.as_ref().filter(|_| fused::kernels() == fused::Kernels::Fused);
        if let (Some(w), &[batch, _, len]) = (frozen, x.dims()) {
            let columns = op.out_len(len).map(|l| batch * l);
            if !x.track_op() && columns.is_some_and(|n| n < FROZEN_BELOW) {
                return Ok(Some(x.contiguous()?.apply_op3_no_bwd(w, bias, &FrozenConv(op))?));
            }
        }
        Ok(Some(x.contiguous()?.apply_op3(&self.weight, bias, op)?))
    }

    fn graph_forward(&self, x: &Tensor) -> Result<Tensor> {
        let (b, c_in, l) = x.dims3()?;
        let xp = if self.padding > 0 { x.pad_with_zeros(2, self.padding, self.padding)? } else { x.clone() };
        if l + 2 * self.padding < self.kernel {
            candle_core::bail!("conv1d input of length {l} is shorter than its kernel {}", self.kernel);
        }
        let l_full = l + 2 * self.padding + 1 - self.kernel;
        // One 2-D matmul (B*L, k*C_in) x (k*C_in, C_out), so that the weight gradient is
        // one gemm too (a broadcast matmul sums it back slowly, see `fused`).
        // cols[b*L + t, j * c_in + c] = xp[b, c, t + j]; the weight is laid out to match.
        let xt = xp.transpose(1, 2)?;
        let shifted: Vec<Tensor> = (0..self.kernel).map(|j| xt.narrow(1, j, l_full)).collect::<Result<_>>()?;
        let mut cols = Tensor::cat(&shifted, 2)?;
        let mut l_out = l_full;
        if self.stride > 1 {
            l_out = (l_full - 1) / self.stride + 1;
            let keep: Vec<u32> = (0..l_out).map(|t| (t * self.stride) as u32).collect();
            cols = cols.contiguous()?.index_select(&Tensor::new(keep.as_slice(), x.device())?, 1)?;
        }
        let cols = cols.reshape((b * l_out, self.kernel * c_in))?;
        let c_out = self.weight.dim(0)?;
        let y = if self.weight.is_variable() {
            cols.matmul(&Self::matmul_weight(&self.weight)?)?
        } else {
            let w = match self.frozen.get() {
                Some(w) => w,
                None => {
                    let w = Self::matmul_weight(&self.weight)?;
                    self.frozen.get_or_init(|| w)
                }
            };
            cols.matmul(w)?
        };
        let y = match &self.bias {
            Some(bias) => add_bias(&y, bias)?,
            None => y,
        };
        y.reshape((b, l_out, c_out))?.transpose(1, 2)?.contiguous()
    }
}

impl Module for Conv1d {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        match self.fused_op(x, 1)? {
            Some(y) => Ok(y),
            None => self.graph_forward(x),
        }
    }
}

/// FiLM of (B, C, L) features by a (B, 2C) condition, scale then bias per channel.
pub fn film(x: &Tensor, cond: &Tensor) -> Result<Tensor> {
    if fused::fused_for(x) {
        return x.contiguous()?.apply_op2(&cond.contiguous()?, fused_gemm::Film);
    }
    let c = x.dim(1)?;
    let cond = cond.unsqueeze(2)?;
    x.broadcast_mul(&cond.narrow(1, 0, c)?)?.broadcast_add(&cond.narrow(1, c, c)?)
}
