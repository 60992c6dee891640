//! Custom candle ops with hand-written backward passes, for the layers whose op graphs
//! dominate training time on the CPU: Mish, GroupNorm (with its affine part) and a bias
//! added along the last dimension.
//!
//! Why: candle 0.11 sums a broadcast's gradient back with a per-element divmod loop
//! whenever the summed dims are not the trailing ones (a channel bias over (B, C, L), a
//! token bias over (B, L, D)), and a GroupNorm spelled in ops records ~10 nodes. Profiling
//! DP training here put 27% of the time in that loop; one pass per op over contiguous
//! memory replaces it. Checked against finite differences in `tests/nn_gradients.rs`.

use crate::fastmath::exp_f32;
use candle_core::{CpuStorage, CustomOp1, CustomOp2, CustomOp3, Layout, Result, Shape, Tensor};
use std::cell::Cell;

/// The contiguous f32 values of a custom op's input.
pub(crate) fn values<'a>(s: &'a CpuStorage, l: &Layout) -> Result<&'a [f32]> {
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&s.as_slice::<f32>()?[a..b]),
        None => candle_core::bail!("fused op on a non-contiguous tensor"),
    }
}

/// The gradients a backward op packed into one flat tensor, split back into consecutive
/// parts of the shapes of `like` (the op's inputs, in its packing order).
pub(crate) fn unpack<const N: usize>(packed: &Tensor, like: [&Tensor; N]) -> Result<[Option<Tensor>; N]> {
    let mut at = 0;
    let mut parts = Vec::with_capacity(N);
    for t in like {
        let n = t.elem_count();
        parts.push(Some(packed.narrow(0, at, n)?.reshape(t.shape())?));
        at += n;
    }
    Ok(parts.try_into().expect("one part per input"))
}

fn softplus(x: f32) -> f32 {
    x.max(0.0) + (-x.abs()).exp().ln_1p()
}

/// Mish(x) = x tanh(softplus(x)); softplus as relu(x) + ln(1 + e^-|x|) so that neither
/// the value nor the gradient overflows.
pub(crate) struct Mish;

impl CustomOp1 for Mish {
    fn name(&self) -> &'static str {
        "fused-mish"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = values(s, l)?;
        let out = if kernels() != Kernels::Graph {
            x.iter().map(|&x| x * tanh_softplus_sigmoid(x).0).collect()
        } else {
            x.iter().map(|&x| x * softplus(x).tanh()).collect()
        };
        Ok((CpuStorage::F32(out), l.shape().clone()))
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(arg.contiguous()?.apply_op2_no_bwd(&grad.contiguous()?, &MishGrad)?))
    }
}

/// tanh(softplus(x)) and sigmoid(x) from one exponential, e = exp(-|x|) in (0, 1]: with
/// n = e^x (e^x + 2), tanh(ln(1 + e^x)) = n / (n + 2), which for x >= 0 is
/// (1 + 2e) / (1 + 2e + 2e^2) and for x < 0 is e (e + 2) / (e^2 + 2e + 2). One branch-free
/// exp instead of libm's exp, log1p and tanh (whose expm1 alone took a quarter of a
/// training step): both sides are computed and one is selected, so the loops vectorize.
#[inline(always)]
fn tanh_softplus_sigmoid(x: f32) -> (f32, f32) {
    let e = exp_f32(-x.abs());
    let a = 1.0 + 2.0 * e;
    let n = e * (e + 2.0);
    let pos = x >= 0.0;
    let t = if pos { a / (a + 2.0 * e * e) } else { n / (n + 2.0) };
    let sig = if pos { 1.0 } else { e } / (1.0 + e);
    (t, sig)
}

/// Which kernels the layers run on this thread.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kernels {
    /// The candle op graphs the layers are spelled in, with libm's Mish: the reference
    /// that the fused kernels are tested against (`tests/nn_gradients.rs`,
    /// `tests/nn_models.rs`), and what sampled every record before 2026-12-20.
    Graph,
    /// Conv1d, FiLM and dense layers as single ops ([`crate::nn::fused_gemm`],
    /// [`crate::nn::fused_conv`]) on the calling thread alone, Mish from one branch-free
    /// exp: the default, for sampling and training alike. Within ~1e-6 of
    /// [`Kernels::Graph`] per chunk. Frozen convs at small batches take the k-major
    /// [`crate::nn::fused_conv::FrozenConv`].
    Fused,
    /// [`Kernels::Fused`] with every conv on its trainable op, also when frozen: how
    /// sampling ran from 2026-12-20 until the frozen convs came. The reference they are
    /// held to bit for bit (`tests/nn_models.rs`) and the benchmark's baseline.
    FusedTrainable,
}

thread_local! {
    static KERNELS: Cell<Kernels> = const { Cell::new(Kernels::Fused) };
}

/// The kernels of this thread (see [`Kernels`]; [`Kernels::Fused`] unless a guard says
/// otherwise).
pub fn kernels() -> Kernels {
    KERNELS.with(|k| k.get())
}

/// Whether the layers take the fused ops for `x` (f32 on the CPU, either fused kernel set).
pub(crate) fn fused_for(x: &Tensor) -> bool {
    kernels() != Kernels::Graph && x.dtype() == candle_core::DType::F32 && x.device().is_cpu()
}

/// While the returned guard lives, this thread runs `k`; dropping it restores the
/// kernels before.
pub fn with_kernels(k: Kernels) -> KernelsGuard {
    KernelsGuard(KERNELS.with(|c| c.replace(k)))
}

pub struct KernelsGuard(Kernels);

impl Drop for KernelsGuard {
    fn drop(&mut self) {
        KERNELS.with(|c| c.set(self.0));
    }
}

/// g * d/dx mish(x) = g * (tanh(sp) + x (1 - tanh(sp)^2) sigmoid(x)).
struct MishGrad;

impl CustomOp2 for MishGrad {
    fn name(&self) -> &'static str {
        "fused-mish-grad"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> Result<(CpuStorage, Shape)> {
        let out = values(s1, l1)?
            .iter()
            .zip(values(s2, l2)?)
            .map(|(&x, &g)| {
                let (t, sig) = tanh_softplus_sigmoid(x);
                g * (t + x * (1.0 - t * t) * sig)
            })
            .collect();
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }
}

const GN_EPS: f32 = 1e-5;

/// Mean and 1/std of one group's values (biased variance, as torch's GroupNorm).
fn moments(g: &[f32]) -> (f32, f32) {
    let n = g.len() as f32;
    let mean = g.iter().sum::<f32>() / n;
    let var = g.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / n;
    (mean, 1.0 / (var + GN_EPS).sqrt())
}

/// GroupNorm over (B, C, L) with per-channel weight and bias: y = x̂ w_c + b_c, where x̂
/// normalises each of `groups` blocks of C/groups channels x L of every batch row.
pub(crate) struct GroupNorm {
    pub groups: usize,
}

/// Where the groups of a contiguous (B, C, L) input lie: consecutive runs of `per`
/// values, each C/groups channels x L.
struct Groups {
    groups: usize,
    channels: usize,
    len: usize,
}

impl Groups {
    fn of(groups: usize, l: &Layout) -> Result<Self> {
        match l.dims() {
            [_, c, len] if c % groups == 0 => Ok(Groups { groups, channels: *c, len: *len }),
            d => candle_core::bail!("group norm of {d:?} into {groups} groups"),
        }
    }

    /// Values per group.
    fn per(&self) -> usize {
        self.channels / self.groups * self.len
    }

    /// The channel of value `k` of the `gi`-th group (counted over the batch).
    fn channel(&self, gi: usize, k: usize) -> usize {
        (gi % self.groups) * (self.channels / self.groups) + k / self.len
    }
}

impl CustomOp3 for GroupNorm {
    fn name(&self) -> &'static str {
        "fused-group-norm"
    }

    fn cpu_fwd(
        &self,
        sx: &CpuStorage,
        lx: &Layout,
        sw: &CpuStorage,
        lw: &Layout,
        sb: &CpuStorage,
        lb: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (x, w, b) = (values(sx, lx)?, values(sw, lw)?, values(sb, lb)?);
        let gs = Groups::of(self.groups, lx)?;
        let mut out = Vec::with_capacity(x.len());
        for (gi, g) in x.chunks(gs.per()).enumerate() {
            let (mean, inv) = moments(g);
            for (ci, row) in g.chunks(gs.len).enumerate() {
                let ch = gs.channel(gi, ci * gs.len);
                // The same arithmetic per value as ever (inference stays bit-identical).
                out.extend(row.iter().map(|v| (v - mean) * inv * w[ch] + b[ch]));
            }
        }
        Ok((CpuStorage::F32(out), lx.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _b: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let packed = x.contiguous()?.apply_op3_no_bwd(&w.contiguous()?, &grad.contiguous()?, &GroupNormGrad { groups: self.groups })?;
        let [dx, dw, db] = unpack(&packed, [x, w, w])?; // dw and db: one value per channel each
        Ok((dx, dw, db))
    }
}

/// The gradients of [`GroupNorm`] packed as [dx (B*C*L), dw (C), db (C)]:
/// dx = inv (gx̂ - mean(gx̂) - x̂ mean(gx̂ x̂)) with gx̂ = g w_c, per group.
struct GroupNormGrad {
    groups: usize,
}

impl CustomOp3 for GroupNormGrad {
    fn name(&self) -> &'static str {
        "fused-group-norm-grad"
    }

    fn cpu_fwd(
        &self,
        sx: &CpuStorage,
        lx: &Layout,
        sw: &CpuStorage,
        lw: &Layout,
        sg: &CpuStorage,
        lg: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (x, w, gr) = (values(sx, lx)?, values(sw, lw)?, values(sg, lg)?);
        let gs = Groups::of(self.groups, lx)?;
        let (per, c, n) = (gs.per(), gs.channels, x.len());
        let mut out = vec![0f32; n + 2 * c];
        let (dx, dwb) = out.split_at_mut(n);
        let (dw, db) = dwb.split_at_mut(c);
        for (gi, (g, gy)) in x.chunks(per).zip(gr.chunks(per)).enumerate() {
            let (mean, inv) = moments(g);
            let (mut m1, mut m2) = (0f32, 0f32);
            for (ci, (row, grow)) in g.chunks(gs.len).zip(gy.chunks(gs.len)).enumerate() {
                let ch = gs.channel(gi, ci * gs.len);
                let (mut sg, mut sgx) = (0f32, 0f32);
                for (&v, &gv) in row.iter().zip(grow) {
                    sg += gv;
                    sgx += gv * (v - mean) * inv;
                }
                m1 += sg * w[ch];
                m2 += sgx * w[ch];
                dw[ch] += sgx;
                db[ch] += sg;
            }
            let (m1, m2) = (m1 / per as f32, m2 / per as f32);
            let off = gi * per;
            for (ci, (row, grow)) in g.chunks(gs.len).zip(gy.chunks(gs.len)).enumerate() {
                let wc = w[gs.channel(gi, ci * gs.len)];
                let dst = &mut dx[off + ci * gs.len..][..gs.len];
                for ((d, &v), &gv) in dst.iter_mut().zip(row).zip(grow) {
                    *d = inv * (gv * wc - m1 - (v - mean) * inv * m2);
                }
            }
        }
        Ok((CpuStorage::F32(out), Shape::from(n + 2 * c)))
    }
}

/// x + bias along the last dimension (any leading shape).
pub(crate) struct BiasAdd;

impl CustomOp2 for BiasAdd {
    fn name(&self) -> &'static str {
        "fused-bias-add"
    }

    fn cpu_fwd(&self, sx: &CpuStorage, lx: &Layout, sb: &CpuStorage, lb: &Layout) -> Result<(CpuStorage, Shape)> {
        let (x, b) = (values(sx, lx)?, values(sb, lb)?);
        if lx.dims().last() != Some(&b.len()) {
            candle_core::bail!("bias of {} values for an input of shape {:?}", b.len(), lx.dims());
        }
        let out = x.chunks(b.len()).flat_map(|row| row.iter().zip(b).map(|(v, bv)| v + bv)).collect();
        Ok((CpuStorage::F32(out), lx.shape().clone()))
    }

    fn bwd(&self, _x: &Tensor, b: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let db = grad.contiguous()?.apply_op1_no_bwd(&SumRows { n: b.elem_count() })?;
        Ok((Some(grad.clone()), Some(db)))
    }
}

/// Sum over every dimension but the last (of size `n`).
struct SumRows {
    n: usize,
}

impl CustomOp1 for SumRows {
    fn name(&self) -> &'static str {
        "fused-sum-rows"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let mut out = vec![0f32; self.n];
        for row in values(s, l)?.chunks(self.n) {
            out.iter_mut().zip(row).for_each(|(o, v)| *o += v);
        }
        Ok((CpuStorage::F32(out), Shape::from(self.n)))
    }
}
