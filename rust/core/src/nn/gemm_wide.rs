//! A GEMM on AVX-512 registers for training steps; the gemm crate (0.19, as candle builds
//! it) runs on 256-bit AVX2 kernels only.
//!
//! Why a kernel of our own: a training step of the reference U-Net is about half GEMMs
//! (`cargo bench --bench training` times them by shape), and this CPU (an AMD EPYC with
//! full-width AVX-512) does twice the FLOPs per cycle on 512-bit registers. gemm has
//! AVX-512 kernels behind its `x86-v4` feature, but that feature switches every gemm call
//! in the process (candle's too) at once, and those kernels sum in other k-blocks: every
//! sampled chunk, and so every record, would change in its last bits. So inference keeps
//! gemm's kernels, bit for bit as before, and only a training step ([`training_gemms`])
//! takes this one. Inside a training step its GEMMs ran at 1.5-1.7x gemm's AVX2 rate
//! (152-176 against 93-110 GFLOP/s), the whole step 1.23-1.29x
//! (`results/bench/training_profile.md`).
//!
//! The layout is the usual packed one (Goto / BLIS): C += A_panel · B_panel over k-blocks
//! of [`KC`], A packed into zero-padded panels of [`MR`] rows, B read in place when it is
//! row-major and packed into panels of [`NR`] columns otherwise (both by [`pack`]), with an [`MR`] x [`NR`]
//! micro-kernel of 16 zmm accumulators whose loads and stores are masked at the right
//! edge. Each output is a sum of FMAs in k order within a block, the blocks added in
//! order: deterministic for a given shape.

use std::cell::{Cell, RefCell};

/// Rows of A per micro-panel.
const MR: usize = 8;
/// Columns of B per micro-panel: two zmm registers.
const NR: usize = 32;
/// k per block: an A panel (8 KB) and a B panel (32 KB) stay in L1 / L2.
const KC: usize = 256;
/// Rows of A packed at once (64 KB).
const MC: usize = 64;
/// Columns of B packed at once (512 KB at KC).
const NC: usize = 512;

thread_local! {
    /// Whether this thread's GEMMs take [`gemm`] (see [`training_gemms`]).
    static WIDE: Cell<bool> = const { Cell::new(false) };
    /// Packing buffers, reused across calls (A panels, B panels).
    static PACKS: RefCell<(Vec<f32>, Vec<f32>)> = const { RefCell::new((Vec::new(), Vec::new())) };
}

/// Whether this CPU runs the kernel (AVX-512F, detected once).
pub fn available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The route a training with `wide_gemms = on` takes on this CPU, as checkpoints record it
/// (`TrainReport::gemm`).
pub fn training_route(on: bool) -> &'static str {
    if on && available() {
        "avx512"
    } else {
        "gemm"
    }
}

/// Whether a GEMM on this thread should take [`gemm`] now.
pub fn wide() -> bool {
    WIDE.with(Cell::get)
}

/// Routes this thread's row-major GEMMs ([`crate::nn::fused_gemm::matmul`]) to [`gemm`]
/// while the guard lives, when `on` and the CPU has AVX-512F (otherwise it keeps gemm's
/// kernels): what a training step holds (`OptimConfig::wide_gemms`). Inference never takes
/// it, so sampled chunks keep gemm's kernels and their exact values.
pub fn training_gemms(on: bool) -> WideGuard {
    WideGuard(WIDE.with(|c| c.replace(on && available())))
}

/// Restores the previous routing when dropped (see [`training_gemms`]).
pub struct WideGuard(bool);

impl Drop for WideGuard {
    fn drop(&mut self) {
        WIDE.with(|c| c.set(self.0));
    }
}

/// dst (m, n), row-major, = lhs (m, k) · rhs (k, n), the operands given by (row, column)
/// strides. Call only where [`available`] is true.
///
/// # Safety
/// The CPU must have AVX-512F; dst must hold m * n values and every index the strides
/// reach must lie inside lhs and rhs (the caller asserts both).
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn gemm(m: usize, n: usize, k: usize, dst: &mut [f32], lhs: &[f32], ls: (usize, usize), rhs: &[f32], rs: (usize, usize)) {
    if k == 0 {
        dst[..m * n].fill(0.0);
        return;
    }
    // A row-major B is read in place (its rows are the micro-panel's rows, at stride
    // rs.0); any other B is packed into panels of NR columns first.
    let direct = rs.1 == 1;
    PACKS.with(|p| {
        let (ap, bp) = &mut *p.borrow_mut();
        ap.resize(MC.div_ceil(MR) * MR * KC, 0.0);
        if !direct {
            bp.resize(NC.div_ceil(NR) * NR * KC, 0.0);
        }
        for jc in (0..n).step_by(NC) {
            let nc = NC.min(n - jc);
            for pc in (0..k).step_by(KC) {
                let kc = KC.min(k - pc);
                if !direct {
                    pack_b(bp, rhs, rs, pc, kc, jc, nc);
                }
                for ic in (0..m).step_by(MC) {
                    let mc = MC.min(m - ic);
                    pack_a(ap, lhs, ls, ic, mc, pc, kc);
                    for jr in (0..nc).step_by(NR) {
                        let (b, ldb) = if direct { (rhs[pc * rs.0 + jc + jr..].as_ptr(), rs.0) } else { (bp[jr * kc..].as_ptr(), NR) };
                        for ir in (0..mc).step_by(MR) {
                            let a = &ap[ir * kc..][..MR * kc];
                            let at = (ic + ir) * n + jc + jr;
                            // SAFETY: the A panel holds kc steps; B's kc rows of the panel's
                            // columns lie inside rhs or the packed panel, and the kernel reads
                            // and writes only the first `cols` columns of each (masked) and
                            // `rows` rows of dst.
                            kernel(kc, a, b, ldb, dst[at..].as_mut_ptr(), n, MR.min(mc - ir), NR.min(nc - jr), pc > 0);
                        }
                    }
                }
            }
        }
    });
}

/// B[pc.., jc..] (kc x nc) into panels of NR columns, each kc rows of NR values.
fn pack_b(bp: &mut [f32], rhs: &[f32], (r0, r1): (usize, usize), pc: usize, kc: usize, jc: usize, nc: usize) {
    pack::<NR>(bp, rhs, pc * r0 + jc * r1, nc, r1, kc, r0);
}

/// A[ic.., pc..] (mc x kc) into panels of MR rows, each kc columns of MR values.
fn pack_a(ap: &mut [f32], lhs: &[f32], (l0, l1): (usize, usize), ic: usize, mc: usize, pc: usize, kc: usize) {
    pack::<MR>(ap, lhs, ic * l0 + pc * l1, mc, l0, kc, l1);
}

/// `lanes` vectors of `kc` values (lane q's value p at src[origin + q * lane_stride + p *
/// k_stride]) into panels of W lanes, each kc steps of W values (lanes past the last zero).
/// Lane by lane, so that an operand stored k-contiguous is read in order.
fn pack<const W: usize>(out: &mut [f32], src: &[f32], origin: usize, lanes: usize, lane_stride: usize, kc: usize, k_stride: usize) {
    assert!(out.len() >= lanes.div_ceil(W) * W * kc);
    assert!(kc > 0 && lanes > 0 && src.len() > origin + (lanes - 1) * lane_stride + (kc - 1) * k_stride);
    let (from, to) = (src.as_ptr(), out.as_mut_ptr());
    for (panel, q0) in (0..lanes).step_by(W).enumerate() {
        let width = W.min(lanes - q0);
        for q in 0..W {
            // SAFETY: the asserts bound every index: q0 + q < lanes for the reads (q < width),
            // p < kc, and the panel's W * kc values for the writes.
            unsafe {
                let dst = to.add(panel * W * kc + q);
                if q < width {
                    let lane = from.add(origin + (q0 + q) * lane_stride);
                    for p in 0..kc {
                        *dst.add(p * W) = *lane.add(p * k_stride);
                    }
                } else {
                    for p in 0..kc {
                        *dst.add(p * W) = 0.0;
                    }
                }
            }
        }
    }
}

/// C[rows, cols] (+)= A_panel · B over kc steps: A packed (MR values per step), B's rows
/// at stride `ldb` from `b` (only the first `cols` values of each read), C at `c` with row
/// stride `ldc`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
unsafe fn kernel(kc: usize, a: &[f32], b: *const f32, ldb: usize, c: *mut f32, ldc: usize, rows: usize, cols: usize, accumulate: bool) {
    use std::arch::x86_64::*;
    let lanes = |from: usize| -> __mmask16 {
        let w = cols.saturating_sub(from).min(16);
        ((1u32 << w) - 1) as __mmask16
    };
    let (m0, m1) = (lanes(0), lanes(16));
    let mut acc = [_mm512_setzero_ps(); 2 * MR];
    let pa = a.as_ptr();
    // Masked-off lanes are never read or written, so a row of <= 16 columns may point
    // past its slice (hence wrapping_add).
    for p in 0..kc {
        let row = b.wrapping_add(p * ldb);
        let b0 = _mm512_maskz_loadu_ps(m0, row);
        let b1 = _mm512_maskz_loadu_ps(m1, row.wrapping_add(16));
        for i in 0..MR {
            let ai = _mm512_set1_ps(*pa.add(p * MR + i));
            acc[2 * i] = _mm512_fmadd_ps(ai, b0, acc[2 * i]);
            acc[2 * i + 1] = _mm512_fmadd_ps(ai, b1, acc[2 * i + 1]);
        }
    }
    for i in 0..rows {
        let row = c.add(i * ldc);
        let (mut v0, mut v1) = (acc[2 * i], acc[2 * i + 1]);
        if accumulate {
            v0 = _mm512_add_ps(v0, _mm512_maskz_loadu_ps(m0, row));
            v1 = _mm512_add_ps(v1, _mm512_maskz_loadu_ps(m1, row.wrapping_add(16)));
        }
        _mm512_mask_storeu_ps(row, m0, v0);
        _mm512_mask_storeu_ps(row.wrapping_add(16), m1, v1);
    }
}

#[cfg(not(target_arch = "x86_64"))]
#[allow(clippy::too_many_arguments)]
unsafe fn kernel(_: usize, _: &[f32], _: *const f32, _: usize, _: *mut f32, _: usize, _: usize, _: usize, _: bool) {
    unreachable!("the wide GEMM runs only where available() is true")
}
