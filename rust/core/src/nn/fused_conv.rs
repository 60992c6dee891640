//! Conv1d (with an optional nearest upsampling in front) as single custom ops around one
//! GEMM ([`crate::nn::fused_gemm::matmul`]), with a hand-written backward pass, and the
//! forward of a frozen conv laid out for inference at small batches ([`FrozenConv`]).
//!
//! Why: spelled in candle ops, one Conv1d is a pad, k narrows, a cat, a matmul, a bias
//! add and a transposed copy, and its backward walks each of them back (narrow's
//! gradient is a zero-padded copy per tap). Here a conv is one im2col pass, one GEMM and
//! one scatter forward, and two GEMMs plus one col2im pass backward.

use crate::nn::fused::{unpack, values};
use crate::nn::fused_gemm::{matmul, matmul_into};
use candle_core::{CpuStorage, CustomOp3, Layout, Result, Shape, Tensor};
use std::sync::{Arc, Mutex};

/// y = conv1d(upsample(x)) + bias over (B, C_in, L) inputs and (C_out, C_in, k) weights:
/// `upsample` repeats each input position (nearest), then `padding` zeros each side,
/// then every `stride`-th window of `kernel` taps.
#[derive(Debug, Clone)]
pub(crate) struct Conv {
    pub kernel: usize,
    pub padding: usize,
    pub stride: usize,
    pub upsample: usize,
    /// The im2col matrix of this call's forward, kept for its backward (which needs the
    /// same matrix for the weight gradient) instead of being built twice: one op value is
    /// one call, and a call whose inputs track no gradient drops it with the op.
    pub cols: Arc<Mutex<Option<Vec<f32>>>>,
}

/// The sizes of one conv call.
#[derive(Debug, Clone, Copy)]
struct Geometry {
    batch: usize,
    c_in: usize,
    len: usize,
    c_out: usize,
    l_out: usize,
}

impl Geometry {
    /// Columns of the im2col matrix: one per (batch row, output position).
    fn n(&self) -> usize {
        self.batch * self.l_out
    }
}

impl Conv {
    pub(crate) fn new(kernel: usize, padding: usize, stride: usize, upsample: usize) -> Self {
        Conv { kernel, padding, stride, upsample, cols: Arc::default() }
    }

    /// The sizes of a call on a (C_out, C_in, k) weight.
    fn geometry(&self, lx: &Layout, lw: &Layout) -> Result<Geometry> {
        let &[c_out, wc, wk] = lw.dims() else {
            candle_core::bail!("conv1d of {:?} with a weight of {:?}", lx.dims(), lw.dims());
        };
        self.geometry_of(lx, lw, c_out, wc, wk)
    }

    /// The sizes of a call whose weight `lw` holds C_out filters of `wc` channels and `wk`
    /// taps, whatever its layout.
    fn geometry_of(&self, lx: &Layout, lw: &Layout, c_out: usize, wc: usize, wk: usize) -> Result<Geometry> {
        let &[batch, c_in, len] = lx.dims() else {
            candle_core::bail!("conv1d of {:?} with a weight of {:?}", lx.dims(), lw.dims());
        };
        if wc != c_in || wk != self.kernel || self.stride == 0 || self.upsample == 0 {
            candle_core::bail!("conv1d weight {:?} does not fit an input of {c_in} channels and kernel {}", lw.dims(), self.kernel);
        }
        let l_out = self.out_len(len).ok_or_else(|| {
            candle_core::Error::Msg(format!("conv1d input of length {len} is shorter than its kernel {}", self.kernel))
        })?;
        Ok(Geometry { batch, c_in, len, c_out, l_out })
    }

    /// The output length of an input of length `len`; None when the padded, upsampled
    /// input is shorter than the kernel.
    pub(crate) fn out_len(&self, len: usize) -> Option<usize> {
        let padded = len * self.upsample + 2 * self.padding;
        (padded >= self.kernel && self.stride > 0).then(|| (padded - self.kernel) / self.stride + 1)
    }

    /// The weight w (C_out, C_in, k) as the k-major (C_in * k, C_out) matrix whose row
    /// c * k + j holds w[:, c, j] (the im2col rows' order): what [`FrozenConv`] reads.
    pub(crate) fn kmajor_weight(w: &Tensor) -> Result<Tensor> {
        let (c_out, c_in, k) = w.dims3()?;
        w.permute((1, 2, 0))?.contiguous()?.reshape((c_in * k, c_out))
    }

    /// The output positions t whose tap j reads the input (not the padding): u = t s + j - p
    /// within [0, L * upsample).
    fn taps(&self, g: &Geometry, j: usize) -> std::ops::Range<usize> {
        let (s, lu) = (self.stride, g.len * self.upsample);
        let t0 = self.padding.saturating_sub(j).div_ceil(s);
        let t1 = (lu + self.padding).checked_sub(j).map_or(0, |end| end.div_ceil(s)).min(g.l_out);
        t0..t1.max(t0)
    }

    /// Calls `f(row, b, ts, base)` for every (row c * k + j, batch row b) of the im2col
    /// matrix: `ts` its output positions that read the input, `base` where input row
    /// (b, c) starts in the contiguous (B, C_in, L) input (see [`Conv::source`]).
    fn for_each_row(&self, g: &Geometry, mut f: impl FnMut(usize, usize, std::ops::Range<usize>, usize)) {
        for c in 0..g.c_in {
            for j in 0..self.kernel {
                let ts = self.taps(g, j);
                for b in 0..g.batch {
                    f(c * self.kernel + j, b, ts.clone(), (b * g.c_in + c) * g.len);
                }
            }
        }
    }

    /// The input index of output position t's tap j, from the input row at `base`.
    #[inline(always)]
    fn source(&self, base: usize, t: usize, j: usize) -> usize {
        base + (t * self.stride + j - self.padding) / self.upsample
    }

    /// Whether every tap reads consecutive inputs (stride 1, no upsampling).
    fn dense(&self) -> bool {
        self.stride == 1 && self.upsample == 1
    }

    /// The (C_in * k, B * L_out) im2col matrix of `x`, row-major: row c * k + j (the
    /// weight's own (C_in, k) order), column b * L_out + t; padding taps are 0. Written in
    /// storage order ([`Conv::for_each_row`] visits rows, and batch rows within a row, in
    /// order), so nothing is zeroed first.
    fn columns(&self, g: &Geometry, x: &[f32]) -> Vec<f32> {
        let mut cols = Vec::with_capacity(g.c_in * self.kernel * g.n());
        self.for_each_row(g, |row, _, ts, base| {
            let j = row % self.kernel;
            // ts lies in 0..l_out when it is not empty; an empty one is all padding
            let (t0, t1) = if ts.is_empty() { (g.l_out, g.l_out) } else { (ts.start, ts.end) };
            cols.resize(cols.len() + t0, 0.0);
            if self.dense() && t1 > t0 {
                let from = self.source(base, t0, j);
                cols.extend_from_slice(&x[from..from + (t1 - t0)]);
            } else {
                cols.extend((t0..t1).map(|t| x[self.source(base, t, j)]));
            }
            cols.resize(cols.len() + (g.l_out - t1), 0.0);
        });
        cols
    }

    /// dx += col2im(dcols): each im2col entry's gradient back to the input it read. Input
    /// row by input row (b, c), its k taps in order: each input gathers its taps' terms in
    /// the same order as a walk of the matrix's rows would, while its row stays in cache.
    fn add_columns(&self, g: &Geometry, dcols: &[f32], dx: &mut [f32]) {
        let n = g.n();
        let taps: Vec<std::ops::Range<usize>> = (0..self.kernel).map(|j| self.taps(g, j)).collect();
        for b in 0..g.batch {
            for c in 0..g.c_in {
                let base = (b * g.c_in + c) * g.len;
                for (j, ts) in taps.iter().enumerate() {
                    if ts.is_empty() {
                        continue;
                    }
                    let src = &dcols[(c * self.kernel + j) * n + b * g.l_out..][ts.clone()];
                    if self.dense() {
                        let from = self.source(base, ts.start, j);
                        dx[from..from + ts.len()].iter_mut().zip(src).for_each(|(d, v)| *d += v);
                    } else {
                        src.iter().zip(ts.clone()).for_each(|(v, t)| dx[self.source(base, t, j)] += v);
                    }
                }
            }
        }
    }
}

impl CustomOp3 for Conv {
    fn name(&self) -> &'static str {
        "fused-conv1d"
    }

    fn cpu_fwd(&self, sx: &CpuStorage, lx: &Layout, sw: &CpuStorage, lw: &Layout, sb: &CpuStorage, lb: &Layout) -> Result<(CpuStorage, Shape)> {
        let g = self.geometry(lx, lw)?;
        let (x, w, bias) = (values(sx, lx)?, values(sw, lw)?, values(sb, lb)?);
        if bias.len() != g.c_out {
            candle_core::bail!("conv1d bias of {} values for {} channels", bias.len(), g.c_out);
        }
        let (n, kk) = (g.n(), g.c_in * self.kernel);
        let cols = self.columns(&g, x);
        let mut y = vec![0f32; g.c_out * n];
        matmul(g.c_out, n, kk, &mut y, w, (kk, 1), &cols, (n, 1));
        *self.cols.lock().unwrap_or_else(|e| e.into_inner()) = Some(cols);
        let mut out = vec![0f32; g.batch * g.c_out * g.l_out];
        for (o, (row, &bo)) in y.chunks(n).zip(bias).enumerate() {
            for (b, seg) in row.chunks(g.l_out).enumerate() {
                let dst = &mut out[(b * g.c_out + o) * g.l_out..][..g.l_out];
                dst.iter_mut().zip(seg).for_each(|(d, v)| *d = v + bo);
            }
        }
        Ok((CpuStorage::F32(out), Shape::from((g.batch, g.c_out, g.l_out))))
    }

    fn bwd(&self, x: &Tensor, w: &Tensor, b: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let packed = x.contiguous()?.apply_op3_no_bwd(&w.contiguous()?, &grad.contiguous()?, &ConvGrad(self.clone()))?;
        let [dx, dw, db] = unpack(&packed, [x, w, b])?;
        Ok((dx, dw, db))
    }
}

/// The gradients of [`Conv`] packed as [dx, dw, db]: with G the output gradient as a
/// (C_out, B * L_out) matrix, dw = G colsᵀ, db = G's row sums, dx = col2im(wᵀ G).
struct ConvGrad(Conv);

impl CustomOp3 for ConvGrad {
    fn name(&self) -> &'static str {
        "fused-conv1d-grad"
    }

    fn cpu_fwd(&self, sx: &CpuStorage, lx: &Layout, sw: &CpuStorage, lw: &Layout, sg: &CpuStorage, lg: &Layout) -> Result<(CpuStorage, Shape)> {
        let conv = &self.0;
        let geo = conv.geometry(lx, lw)?;
        let (x, w, gr) = (values(sx, lx)?, values(sw, lw)?, values(sg, lg)?);
        let (n, kk, co) = (geo.n(), geo.c_in * conv.kernel, geo.c_out);
        if gr.len() != co * n {
            candle_core::bail!("conv1d gradient of {} values for an output of {}", gr.len(), co * n);
        }
        let (nx, nw) = (x.len(), w.len());
        let mut out = vec![0f32; nx + nw + co];
        let (dx, rest) = out.split_at_mut(nx);
        let (dw, db) = rest.split_at_mut(nw);
        // G (C_out, B * L_out) from the (B, C_out, L_out) gradient; db its row sums.
        let mut gm = vec![0f32; co * n];
        for (b, per_b) in gr.chunks(co * geo.l_out).enumerate() {
            for (o, seg) in per_b.chunks(geo.l_out).enumerate() {
                gm[o * n + b * geo.l_out..][..geo.l_out].copy_from_slice(seg);
                db[o] += seg.iter().sum::<f32>();
            }
        }
        // The forward's matrix when this op value ran it (a second backward builds it anew).
        let kept = conv.cols.lock().unwrap_or_else(|e| e.into_inner()).take().filter(|c| c.len() == kk * n);
        let cols = kept.unwrap_or_else(|| conv.columns(&geo, x));
        matmul(co, kk, n, dw, &gm, (n, 1), &cols, (1, n));
        let mut dcols = vec![0f32; kk * n];
        matmul(kk, n, co, &mut dcols, w, (1, kk), &gm, (n, 1));
        conv.add_columns(&geo, &dcols, dx);
        Ok((CpuStorage::F32(out), Shape::from(nx + nw + co)))
    }
}

/// Below this many GEMM columns (B * L_out) a frozen conv runs as [`FrozenConv`]; from it on
/// as [`Conv`], whose layout gemm handles as fast or faster (measured: results/bench/kernels.md).
pub(crate) const FROZEN_BELOW: usize = 16;

/// [`Conv`]'s forward over a frozen weight laid out k-major ([`Conv::kmajor_weight`]), for
/// inference (no backward: the layers take it only for inputs that track no gradient).
///
/// Why: at B = 1 a conv's GEMM has B * L_out = 4 or 8 columns. Written row-major, gemm
/// computes that product transposed, with those few columns across its SIMD micro-panel
/// rows, so most lanes multiply padding, and it packs the weight anew on every call
/// (22-26 GFLOP/s at B = 1 against 62-72 at B = 8). Written column-major from a k-major
/// weight, C_out fills the lanes and the weight is read in place. Every output is still the
/// same chain of fused multiply-adds over the same k-blocks (gemm's micro-kernels accumulate
/// each output from zero in k order, and its k-blocking rule is symmetric in m and n), so the
/// outputs are bit-identical to [`Conv`]'s (tested in `tests/nn_gradients.rs`).
#[derive(Debug, Clone)]
pub(crate) struct FrozenConv(pub Conv);

impl CustomOp3 for FrozenConv {
    fn name(&self) -> &'static str {
        "fused-conv1d-frozen"
    }

    fn cpu_fwd(&self, sx: &CpuStorage, lx: &Layout, sw: &CpuStorage, lw: &Layout, sb: &CpuStorage, lb: &Layout) -> Result<(CpuStorage, Shape)> {
        let conv = &self.0;
        let &[kk, c_out] = lw.dims() else {
            candle_core::bail!("frozen conv1d of {:?} with a k-major weight of {:?}", lx.dims(), lw.dims());
        };
        if conv.kernel == 0 || kk % conv.kernel != 0 {
            candle_core::bail!("frozen conv1d weight {:?} does not fit kernel {}", lw.dims(), conv.kernel);
        }
        let g = conv.geometry_of(lx, lw, c_out, kk / conv.kernel, conv.kernel)?;
        let (x, w, bias) = (values(sx, lx)?, values(sw, lw)?, values(sb, lb)?);
        if bias.len() != c_out {
            candle_core::bail!("conv1d bias of {} values for {c_out} channels", bias.len());
        }
        let n = g.n();
        let cols = conv.columns(&g, x);
        // y column-major: y[col * C_out + o], col = b * L_out + t.
        let mut y = vec![0f32; c_out * n];
        matmul_into(c_out, n, kk, &mut y, (1, c_out), w, (1, c_out), &cols, (n, 1));
        let mut out = vec![0f32; g.batch * c_out * g.l_out];
        for (col, ys) in y.chunks(c_out.max(1)).enumerate() {
            let (b, t) = (col / g.l_out, col % g.l_out);
            for (o, (v, bo)) in ys.iter().zip(bias).enumerate() {
                out[(b * c_out + o) * g.l_out + t] = v + bo;
            }
        }
        Ok((CpuStorage::F32(out), Shape::from((g.batch, c_out, g.l_out))))
    }
}
