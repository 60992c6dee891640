//! PANet's transformer layers as single forward-only ops for inference: LayerNorm over
//! the last dimension, and multi-head attention's core (scores, key bias, softmax,
//! weighted sum) over (B, L, D) inputs split into heads in place.
//!
//! Why: spelled in candle ops, one LayerNorm is 8 ops and one attention core 12 (head
//! splits, transposed copies, two batched matmuls, a broadcast bias, a softmax); PANet
//! runs 13 norms and 5 attentions per prediction, ~250 ops on tensors of a few hundred
//! values, so a prediction (B = 1) cost more than one denoising step of the ~4x larger
//! U-Net. Candle's batched matmul also hands its GEMMs to a thread pool sized by
//! `RAYON_NUM_THREADS`. These ops are single passes on the calling thread.
//!
//! Forward only: the layers take them when no input needs a gradient
//! ([`inference_for`]), so training keeps the op graph and its autograd. Outputs agree
//! with [`crate::nn::fused::Kernels::Graph`] within float rounding (`tests/nn_models.rs`
//! compares every shipped PANet's predictions).

use crate::nn::fused::{fused_for, values};
use candle_core::{CpuStorage, CustomOp3, Layout, Result, Shape, Tensor};

/// Whether a layer may run its forward-only fused op on `xs`: fused kernels, and no
/// input that autograd tracks (parameters being trained, or values computed from them).
pub fn inference_for(xs: &[&Tensor]) -> bool {
    xs.iter().all(|x| fused_for(x) && !x.track_op())
}

/// y = (x - mean) / sqrt(var + eps) * weight + bias over the last dimension of x.
pub(crate) struct LayerNorm {
    pub eps: f32,
}

impl CustomOp3 for LayerNorm {
    fn name(&self) -> &'static str {
        "fused-layer-norm"
    }

    fn cpu_fwd(&self, sx: &CpuStorage, lx: &Layout, sw: &CpuStorage, lw: &Layout, sb: &CpuStorage, lb: &Layout) -> Result<(CpuStorage, Shape)> {
        let (x, w, b) = (values(sx, lx)?, values(sw, lw)?, values(sb, lb)?);
        let d = lx.dims().last().copied().unwrap_or(0);
        if d == 0 || w.len() != d || b.len() != d {
            candle_core::bail!("layer norm of {:?} with {} weights and {} biases", lx.dims(), w.len(), b.len());
        }
        let mut y = vec![0f32; x.len()];
        for (row, out) in x.chunks(d).zip(y.chunks_mut(d)) {
            let mean = row.iter().sum::<f32>() / d as f32;
            let var = row.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / d as f32;
            let inv = 1.0 / (var + self.eps).sqrt();
            for (((o, v), wv), bv) in out.iter_mut().zip(row).zip(w).zip(b) {
                *o = (v - mean) * inv * wv + bv;
            }
        }
        Ok((CpuStorage::F32(y), lx.shape().clone()))
    }
}

/// softmax(q kᵀ / sqrt(dh) + key_bias) v per head, for q (B, Lq, D), k and v (B, Lk, D)
/// whose last dimension holds `heads` heads of dh = D / heads side by side, and a key
/// bias (B x Lk values, row-major; 0 for tokens, a large negative for padding). The
/// output is (B, Lq, D), the heads side by side again: what the head split, the
/// transposes and the merge of the op graph produce.
pub(crate) struct AttentionCore {
    pub heads: usize,
    pub key_bias: Option<Vec<f32>>,
}

impl CustomOp3 for AttentionCore {
    fn name(&self) -> &'static str {
        "fused-attention"
    }

    fn cpu_fwd(&self, sq: &CpuStorage, lq: &Layout, sk: &CpuStorage, lk: &Layout, sv: &CpuStorage, lv: &Layout) -> Result<(CpuStorage, Shape)> {
        let (q, k, v) = (values(sq, lq)?, values(sk, lk)?, values(sv, lv)?);
        let (b, nq, d, nk) = match (lq.dims(), lk.dims(), lv.dims()) {
            (&[b, nq, d], &[bk, nk, dk], vd) if bk == b && dk == d && vd == [b, nk, d] => (b, nq, d, nk),
            (q, k, v) => candle_core::bail!("attention of queries {q:?} over keys {k:?} and values {v:?}"),
        };
        if self.heads == 0 || d % self.heads != 0 {
            candle_core::bail!("attention width {d} is not a multiple of {} heads", self.heads);
        }
        if let Some(bias) = &self.key_bias {
            if bias.len() != b * nk {
                candle_core::bail!("attention key bias of {} values for ({b}, {nk}) keys", bias.len());
            }
        }
        let dh = d / self.heads;
        let scale = 1.0 / (dh as f32).sqrt();
        let mut out = vec![0f32; b * nq * d];
        let mut p = vec![0f32; nk];
        for bi in 0..b {
            let bias = self.key_bias.as_ref().map(|kb| &kb[bi * nk..(bi + 1) * nk]);
            for h in 0..self.heads {
                let col = h * dh;
                for i in 0..nq {
                    let qi = &q[(bi * nq + i) * d + col..][..dh];
                    let mut max = f32::NEG_INFINITY;
                    for (j, pj) in p.iter_mut().enumerate() {
                        let kj = &k[(bi * nk + j) * d + col..][..dh];
                        let s = qi.iter().zip(kj).map(|(a, c)| a * c).sum::<f32>() * scale + bias.map_or(0.0, |kb| kb[j]);
                        *pj = s;
                        max = max.max(s);
                    }
                    let mut sum = 0.0;
                    for pj in p.iter_mut() {
                        *pj = (*pj - max).exp();
                        sum += *pj;
                    }
                    let o = &mut out[(bi * nq + i) * d + col..][..dh];
                    for (j, pj) in p.iter().enumerate() {
                        let w = pj / sum;
                        let vj = &v[(bi * nk + j) * d + col..][..dh];
                        o.iter_mut().zip(vj).for_each(|(ov, vv)| *ov += w * vv);
                    }
                }
            }
        }
        Ok((CpuStorage::F32(out), Shape::from((b, nq, d))))
    }
}
