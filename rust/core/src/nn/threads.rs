//! The thread policy of inference, owned here so that no caller has to set
//! `RAYON_NUM_THREADS`: every forward pass of a policy or a PANet runs on one thread.
//!
//! Why: the networks are small (a PANet prediction is ~1 MFLOP, a chunk at B = 1
//! ~100 MFLOP of GEMMs spread over ~1,000 ops), so handing each op's work to a pool
//! costs more than it saves, and a run gets its parallelism from one worker process per
//! core. The fused U-Net ops already run their GEMMs on the calling thread; what is left
//! is candle's own ops (attention's batched matmuls, softmax, layer norm), which split
//! their work over `RAYON_NUM_THREADS` threads, one per core when it is unset. Measured
//! on a PANet prediction (libero_goal, B = 1, 2 cores): 1.2 ms with the variable unset,
//! 0.68 ms with it at 1 (see `results/bench/models.md` for the current figures).
//!
//! How: inference runs inside a one-thread rayon pool that this module owns, so every
//! rayon fan-out candle makes (its matmul's and its row-parallel ops') stays on that one
//! thread whatever the environment says. Training does not go through here: it keeps
//! candle's defaults (one thread per core unless `RAYON_NUM_THREADS` says otherwise),
//! where the batch is large enough for a pool to pay.

use crate::nn::fused::{kernels, with_kernels};
use std::sync::OnceLock;

static POOL: OnceLock<Option<rayon::ThreadPool>> = OnceLock::new();

/// Runs `f` with every rayon fan-out inside it on one thread. Nested calls run inline;
/// the caller's kernel choice ([`crate::nn::fused::with_kernels`]) goes with it. If the
/// pool cannot be started (no thread to spare), `f` runs as the environment decides.
pub fn inference<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    let pool = POOL.get_or_init(|| {
        rayon::ThreadPoolBuilder::new().num_threads(1).thread_name(|_| "prigo-inference".into()).build().ok()
    });
    match pool {
        Some(p) if p.current_thread_index().is_none() => {
            let k = kernels();
            p.install(move || {
                let _guard = with_kernels(k);
                f()
            })
        }
        _ => f(),
    }
}

/// Threads candle's ops would use outside [`inference`] (`RAYON_NUM_THREADS`, else one
/// per core): what training runs on.
pub fn training_threads() -> usize {
    candle_core::utils::get_num_threads()
}
