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
//! 0.68 ms with it at 1 (`results/bench/kernels.md` has the figures since PANet's own fused
//! ops).
//!
//! How: inference runs inside a one-thread rayon pool that this module owns, so every
//! rayon fan-out candle makes (its matmul's and its row-parallel ops') stays on that one
//! thread whatever the environment says. Each calling thread has its own such pool
//! (started on its first call), so callers on several threads still run side by side.
//! Training does not go through here: it keeps candle's defaults (one thread per core
//! unless `RAYON_NUM_THREADS` says otherwise), where the batch is large enough for a pool
//! to pay.

use crate::nn::fused::{kernels, with_kernels};

thread_local! {
    static POOL: Option<rayon::ThreadPool> =
        rayon::ThreadPoolBuilder::new().num_threads(1).thread_name(|_| "prigo-inference".into()).build().ok();
}

/// Runs `f` with every rayon fan-out inside it on one thread. Nested calls run inline;
/// the caller's kernel choice ([`crate::nn::fused::with_kernels`]) goes with it. If the
/// pool cannot be started (no thread to spare), `f` runs as the environment decides.
pub fn inference<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    if rayon::current_thread_index().is_some() && rayon::current_num_threads() == 1 {
        return f(); // already on a one-thread pool (a nested call)
    }
    let k = kernels();
    POOL.with(|pool| match pool {
        Some(p) => p.install(move || {
            let _guard = with_kernels(k);
            f()
        }),
        None => f(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::fused::Kernels;

    #[test]
    fn inference_fans_out_to_one_thread_and_keeps_the_callers_kernels() {
        assert_eq!(inference(rayon::current_num_threads), 1);
        assert_eq!(inference(|| inference(rayon::current_num_threads)), 1, "a nested call runs inline");
        let _g = with_kernels(Kernels::Graph);
        assert_eq!(inference(kernels), Kernels::Graph);
        // Threads of their own: two callers do not wait on one pool.
        let other = std::thread::spawn(|| inference(|| std::thread::current().id())).join().unwrap();
        assert_ne!(other, inference(|| std::thread::current().id()));
    }
}
