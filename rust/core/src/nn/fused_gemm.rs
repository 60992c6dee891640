//! The GEMM every fused layer calls ([`matmul`]: gemm on the calling thread, FLOPs
//! counted, timed by shape on request), and the dense layer and FiLM as single custom ops
//! with hand-written backward passes (the convs are in [`crate::nn::fused_conv`]).
//!
//! Why: profiling training here put most of a step outside the GEMMs, in candle's strided
//! copies and broadcasts, and a sampled chunk is ~1,500 such ops on tiny tensors.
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

/// dst (m, n) = lhs (m, k) · rhs (k, n), each given by (row, column) strides; dst row-major.
#[allow(clippy::too_many_arguments)]
pub fn matmul(m: usize, n: usize, k: usize, dst: &mut [f32], lhs: &[f32], lhs_s: (usize, usize), rhs: &[f32], rhs_s: (usize, usize)) {
    matmul_into(m, n, k, dst, (n, 1), lhs, lhs_s, rhs, rhs_s);
}

/// [`matmul`] into a dst of any (row, column) strides (`(1, m)`: column-major).
#[allow(clippy::too_many_arguments)]
pub fn matmul_into(m: usize, n: usize, k: usize, dst: &mut [f32], dst_s: (usize, usize), lhs: &[f32], lhs_s: (usize, usize),
                   rhs: &[f32], rhs_s: (usize, usize)) {
    let start = PROFILE.load(Ordering::Relaxed).then(Instant::now);
    gemm_call(m, n, k, dst, dst_s, lhs, lhs_s, rhs, rhs_s);
    if let Some(t) = start {
        let ns = t.elapsed().as_nanos() as u64;
        let mut shapes = SHAPES.lock().unwrap_or_else(|e| e.into_inner());
        let e = shapes.entry((m, n, k)).or_default();
        e.0 += 1;
        e.1 += ns;
    }
}

#[allow(clippy::too_many_arguments)]
fn gemm_call(m: usize, n: usize, k: usize, dst: &mut [f32], dst_s: (usize, usize), lhs: &[f32], lhs_s: (usize, usize),
             rhs: &[f32], rhs_s: (usize, usize)) {
    // The strides must reach m * n distinct places, all inside dst (a row-major or
    // column-major dst: one stride 1, the other the length of that run).
    assert!(dst_s == (n, 1) || dst_s == (1, m));
    assert!(dst.len() >= m * n);
    FLOPS.fetch_add(2 * (m * n * k) as u64, Ordering::Relaxed);
    assert!(m == 0 || k == 0 || lhs.len() > (m - 1) * lhs_s.0 + (k - 1) * lhs_s.1);
    assert!(n == 0 || k == 0 || rhs.len() > (k - 1) * rhs_s.0 + (n - 1) * rhs_s.1);
    if dst_s == (n, 1) && crate::nn::gemm_wide::wide() {
        // SAFETY: as below; wide() is true only where the CPU has AVX-512F.
        unsafe { crate::nn::gemm_wide::gemm(m, n, k, dst, lhs, lhs_s, rhs, rhs_s) };
        return;
    }
    // SAFETY: the asserts above keep every index the strides reach inside the slices;
    // dst does not alias lhs or rhs (a &mut beside two &).
    unsafe {
        gemm::gemm(
            m, n, k,
            dst.as_mut_ptr(), dst_s.1 as isize, dst_s.0 as isize, false,
            lhs.as_ptr(), lhs_s.1 as isize, lhs_s.0 as isize,
            rhs.as_ptr(), rhs_s.1 as isize, rhs_s.0 as isize,
            0.0, 1.0, false, false, false,
            gemm::Parallelism::None,
        );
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
