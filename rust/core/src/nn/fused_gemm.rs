//! The layers around one GEMM as single custom ops with hand-written backward passes:
//! Conv1d (with an optional nearest upsampling in front), dense layers, and FiLM, which
//! the U-Net applies between them.
//!
//! Why: spelled in candle ops, one Conv1d is a pad, k narrows, a cat, a matmul, a bias
//! add and a transposed copy, and its backward walks each of them back (narrow's
//! gradient is a zero-padded copy per tap). Profiling training here put most of a step
//! outside the GEMMs, in those strided copies and broadcasts, and a sampled chunk is
//! ~1,500 such ops on tiny tensors. Here a conv is one im2col pass, one GEMM and one
//! scatter forward, and two GEMMs plus one col2im pass backward.
//!
//! Every GEMM here runs on the calling thread ([`gemm::Parallelism::None`]): the
//! networks are small (a chunk at B = 1 is ~10 MFLOP), a thread pool's hand-off costs
//! more than it saves (2.6x slower on two threads, measured), and parallelism comes from
//! one worker process per core. So sampling is single-threaded in every path (serial,
//! pool, server, a user's script) without an environment variable.
//!
//! The sums run in another order than the op graph's: outputs agree with
//! [`crate::nn::fused::Kernels::Graph`] within float rounding (~1e-6), checked in
//! `tests/nn_gradients.rs` (per layer, values and gradients, and against finite
//! differences) and `tests/nn_models.rs` (whole policies).

use crate::nn::fused::{unpack, values};
use candle_core::{CpuStorage, CustomOp2, CustomOp3, Layout, Result, Shape, Tensor};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::Instant;

/// y = conv1d(upsample(x)) + bias over (B, C_in, L) inputs and (C_out, C_in, k) weights:
/// `upsample` repeats each input position (nearest), then `padding` zeros each side,
/// then every `stride`-th window of `kernel` taps.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Conv {
    pub kernel: usize,
    pub padding: usize,
    pub stride: usize,
    pub upsample: usize,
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
    fn geometry(&self, lx: &Layout, lw: &Layout) -> Result<Geometry> {
        let (&[batch, c_in, len], &[c_out, wc, wk]) = (lx.dims(), lw.dims()) else {
            candle_core::bail!("conv1d of {:?} with a weight of {:?}", lx.dims(), lw.dims());
        };
        if wc != c_in || wk != self.kernel || self.stride == 0 || self.upsample == 0 {
            candle_core::bail!("conv1d weight {:?} does not fit an input of {c_in} channels and kernel {}", lw.dims(), self.kernel);
        }
        let padded = len * self.upsample + 2 * self.padding;
        if padded < self.kernel {
            candle_core::bail!("conv1d input of length {len} is shorter than its kernel {}", self.kernel);
        }
        let l_out = (padded - self.kernel) / self.stride + 1;
        Ok(Geometry { batch, c_in, len, c_out, l_out })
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
    /// weight's own (C_in, k) order), column b * L_out + t; padding taps are 0.
    fn columns(&self, g: &Geometry, x: &[f32]) -> Vec<f32> {
        let n = g.n();
        let mut cols = vec![0f32; g.c_in * self.kernel * n];
        self.for_each_row(g, |row, b, ts, base| {
            let j = row % self.kernel;
            let dst = &mut cols[row * n + b * g.l_out..][ts.clone()];
            if self.dense() && !ts.is_empty() {
                let from = self.source(base, ts.start, j);
                dst.copy_from_slice(&x[from..from + ts.len()]);
            } else {
                dst.iter_mut().zip(ts).for_each(|(d, t)| *d = x[self.source(base, t, j)]);
            }
        });
        cols
    }

    /// dx += col2im(dcols): each im2col entry's gradient back to the input it read.
    fn add_columns(&self, g: &Geometry, dcols: &[f32], dx: &mut [f32]) {
        let n = g.n();
        self.for_each_row(g, |row, b, ts, base| {
            let j = row % self.kernel;
            let src = &dcols[row * n + b * g.l_out..][ts.clone()];
            if self.dense() && !ts.is_empty() {
                let from = self.source(base, ts.start, j);
                dx[from..from + ts.len()].iter_mut().zip(src).for_each(|(d, v)| *d += v);
            } else {
                src.iter().zip(ts).for_each(|(v, t)| dx[self.source(base, t, j)] += v);
            }
        });
    }
}

/// Floating-point operations of every [`matmul`] so far (2 m n k each), process-wide:
/// what `benches/kernels.rs` counts per chunk.
static FLOPS: AtomicU64 = AtomicU64::new(0);

/// The GEMM FLOPs counted since the process started (see [`FLOPS`]).
pub fn gemm_flops() -> u64 {
    FLOPS.load(Ordering::Relaxed)
}

/// Whether [`matmul`] times its calls by shape (see [`profile_gemms`]); off unless a
/// benchmark turns it on, so a call costs one relaxed load for it.
static PROFILE: AtomicBool = AtomicBool::new(false);
/// What [`profile_gemms`] returns: (m, n, k) -> (calls, nanoseconds).
pub type GemmProfile = BTreeMap<(usize, usize, usize), (u64, u64)>;
/// The calls timed while [`PROFILE`] is on.
static SHAPES: Mutex<GemmProfile> = Mutex::new(BTreeMap::new());

/// Turns the per-shape timing of [`matmul`] on or off, process-wide, and returns what was
/// timed since it was last turned on: (m, n, k) -> (calls, nanoseconds). For benchmarks
/// (`benches/kernels.rs`: how much of a chunk its GEMMs take, at which rate per shape).
pub fn profile_gemms(on: bool) -> GemmProfile {
    let mut shapes = SHAPES.lock().unwrap_or_else(|e| e.into_inner());
    PROFILE.store(on, Ordering::Relaxed);
    std::mem::take(&mut *shapes)
}

/// dst (m, n) = lhs (m, k) · rhs (k, n), each given by (row, column) strides.
#[allow(clippy::too_many_arguments)]
pub fn matmul(m: usize, n: usize, k: usize, dst: &mut [f32], lhs: &[f32], lhs_s: (usize, usize), rhs: &[f32], rhs_s: (usize, usize)) {
    let start = PROFILE.load(Ordering::Relaxed).then(Instant::now);
    gemm_call(m, n, k, dst, lhs, lhs_s, rhs, rhs_s);
    if let Some(t) = start {
        let ns = t.elapsed().as_nanos() as u64;
        let mut shapes = SHAPES.lock().unwrap_or_else(|e| e.into_inner());
        let e = shapes.entry((m, n, k)).or_default();
        e.0 += 1;
        e.1 += ns;
    }
}

#[allow(clippy::too_many_arguments)]
fn gemm_call(m: usize, n: usize, k: usize, dst: &mut [f32], lhs: &[f32], lhs_s: (usize, usize), rhs: &[f32], rhs_s: (usize, usize)) {
    assert!(dst.len() >= m * n);
    FLOPS.fetch_add(2 * (m * n * k) as u64, Ordering::Relaxed);
    assert!(m == 0 || k == 0 || lhs.len() > (m - 1) * lhs_s.0 + (k - 1) * lhs_s.1);
    assert!(n == 0 || k == 0 || rhs.len() > (k - 1) * rhs_s.0 + (n - 1) * rhs_s.1);
    // SAFETY: the asserts above keep every index the strides reach inside the slices;
    // dst does not alias lhs or rhs (a &mut beside two &).
    unsafe {
        gemm::gemm(
            m, n, k,
            dst.as_mut_ptr(), 1, n as isize, false,
            lhs.as_ptr(), lhs_s.1 as isize, lhs_s.0 as isize,
            rhs.as_ptr(), rhs_s.1 as isize, rhs_s.0 as isize,
            0.0, 1.0, false, false, false,
            gemm::Parallelism::None,
        );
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
        let packed = x.contiguous()?.apply_op3_no_bwd(&w.contiguous()?, &grad.contiguous()?, &ConvGrad(*self))?;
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
        let cols = conv.columns(&geo, x);
        matmul(co, kk, n, dw, &gm, (n, 1), &cols, (1, n));
        let mut dcols = vec![0f32; kk * n];
        matmul(kk, n, co, &mut dcols, w, (1, kk), &gm, (n, 1));
        conv.add_columns(&geo, &dcols, dx);
        Ok((CpuStorage::F32(out), Shape::from(nx + nw + co)))
    }
}

/// FiLM: y[b, c, l] = x[b, c, l] * film[b, c] + film[b, C + c] over (B, C, L) inputs and
/// (B, 2C) conditions (scale first, then bias, as the U-Net's linear layer emits them).
pub(crate) struct Film;

fn film_dims(lx: &Layout, lf: &Layout) -> Result<(usize, usize, usize)> {
    match (lx.dims(), lf.dims()) {
        (&[b, c, l], &[fb, fc]) if fb == b && fc == 2 * c => Ok((b, c, l)),
        (x, f) => candle_core::bail!("FiLM of an input {x:?} by a condition {f:?}"),
    }
}

impl CustomOp2 for Film {
    fn name(&self) -> &'static str {
        "fused-film"
    }

    fn cpu_fwd(&self, sx: &CpuStorage, lx: &Layout, sf: &CpuStorage, lf: &Layout) -> Result<(CpuStorage, Shape)> {
        let (_, c, l) = film_dims(lx, lf)?;
        let (x, f) = (values(sx, lx)?, values(sf, lf)?);
        let mut out = Vec::with_capacity(x.len());
        for (rows, fb) in x.chunks(c * l).zip(f.chunks(2 * c)) {
            for (ch, row) in rows.chunks(l).enumerate() {
                let (s, b) = (fb[ch], fb[c + ch]);
                out.extend(row.iter().map(|v| v * s + b));
            }
        }
        Ok((CpuStorage::F32(out), lx.shape().clone()))
    }

    fn bwd(&self, x: &Tensor, film: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let packed = x.contiguous()?.apply_op3_no_bwd(&film.contiguous()?, &grad.contiguous()?, &FilmGrad)?;
        let [dx, dfilm] = unpack(&packed, [x, film])?;
        Ok((dx, dfilm))
    }
}

/// [dx, dfilm]: dx = g * scale, dscale = Σ_l g x, dbias = Σ_l g.
struct FilmGrad;

impl CustomOp3 for FilmGrad {
    fn name(&self) -> &'static str {
        "fused-film-grad"
    }

    fn cpu_fwd(&self, sx: &CpuStorage, lx: &Layout, sf: &CpuStorage, lf: &Layout, sg: &CpuStorage, lg: &Layout) -> Result<(CpuStorage, Shape)> {
        let (_, c, l) = film_dims(lx, lf)?;
        let (x, f, g) = (values(sx, lx)?, values(sf, lf)?, values(sg, lg)?);
        if g.len() != x.len() {
            candle_core::bail!("FiLM gradient of {} values for an input of {}", g.len(), x.len());
        }
        let mut out = vec![0f32; x.len() + f.len()];
        let (dx, df) = out.split_at_mut(x.len());
        for (b, fb) in f.chunks(2 * c).enumerate() {
            for ch in 0..c {
                let at = (b * c + ch) * l;
                let (xs, gs) = (&x[at..at + l], &g[at..at + l]);
                dx[at..at + l].iter_mut().zip(gs).for_each(|(d, gv)| *d = gv * fb[ch]);
                df[b * 2 * c + ch] = xs.iter().zip(gs).map(|(a, b)| a * b).sum();
                df[b * 2 * c + c + ch] = gs.iter().sum();
            }
        }
        Ok((CpuStorage::F32(out), Shape::from(x.len() + f.len())))
    }
}

/// y = x wᵀ + b over (rows, K) inputs, (N, K) weights (torch's layout) and (N) biases.
pub(crate) struct Dense;

fn dense_dims(lx: &Layout, lw: &Layout) -> Result<(usize, usize, usize)> {
    match (lx.dims(), lw.dims()) {
        (&[rows, k], &[n, wk]) if wk == k => Ok((rows, k, n)),
        (x, w) => candle_core::bail!("dense layer of {x:?} by a weight of {w:?}"),
    }
}

impl CustomOp3 for Dense {
    fn name(&self) -> &'static str {
        "fused-dense"
    }

    fn cpu_fwd(&self, sx: &CpuStorage, lx: &Layout, sw: &CpuStorage, lw: &Layout, sb: &CpuStorage, lb: &Layout) -> Result<(CpuStorage, Shape)> {
        let (rows, k, n) = dense_dims(lx, lw)?;
        let (x, w, b) = (values(sx, lx)?, values(sw, lw)?, values(sb, lb)?);
        if b.len() != n {
            candle_core::bail!("dense bias of {} values for {n} outputs", b.len());
        }
        let mut y = vec![0f32; rows * n];
        matmul(rows, n, k, &mut y, x, (k, 1), w, (1, k));
        for row in y.chunks_mut(n.max(1)) {
            row.iter_mut().zip(b).for_each(|(v, bv)| *v += bv);
        }
        Ok((CpuStorage::F32(y), Shape::from((rows, n))))
    }

    fn bwd(&self, x: &Tensor, w: &Tensor, b: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let packed = x.contiguous()?.apply_op3_no_bwd(&w.contiguous()?, &grad.contiguous()?, &DenseGrad)?;
        let [dx, dw, db] = unpack(&packed, [x, w, b])?;
        Ok((dx, dw, db))
    }
}

/// [dx, dw, db] of [`Dense`]: dx = g w, dw = gᵀ x, db = g's column sums.
struct DenseGrad;

impl CustomOp3 for DenseGrad {
    fn name(&self) -> &'static str {
        "fused-dense-grad"
    }

    fn cpu_fwd(&self, sx: &CpuStorage, lx: &Layout, sw: &CpuStorage, lw: &Layout, sg: &CpuStorage, lg: &Layout) -> Result<(CpuStorage, Shape)> {
        let (rows, k, n) = dense_dims(lx, lw)?;
        let (x, w, g) = (values(sx, lx)?, values(sw, lw)?, values(sg, lg)?);
        if g.len() != rows * n {
            candle_core::bail!("dense gradient of {} values for an output of {}", g.len(), rows * n);
        }
        let mut out = vec![0f32; rows * k + n * k + n];
        let (dx, rest) = out.split_at_mut(rows * k);
        let (dw, db) = rest.split_at_mut(n * k);
        matmul(rows, k, n, dx, g, (n, 1), w, (k, 1));
        matmul(n, k, rows, dw, g, (1, n), x, (k, 1));
        for row in g.chunks(n.max(1)) {
            db.iter_mut().zip(row).for_each(|(d, v)| *d += v);
        }
        Ok((CpuStorage::F32(out), Shape::from(rows * k + n * k + n)))
    }
}
