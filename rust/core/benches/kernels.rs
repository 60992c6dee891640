//! The reference policies' chunk sampling on the fused kernels against the op graph they
//! replaced, interleaved in one run, with the GEMM FLOPs per chunk and the share of this
//! core's GEMM peak they reach.
//! `cargo bench -p prigo-core --bench kernels` prints one section of
//! results/bench/kernels.md (run from the repository root or this crate; the file holds
//! one section without RAYON_NUM_THREADS and one with it set to 1).

use prigo_core::nn::fused::{with_kernels, Kernels};
use prigo_core::nn::fused_gemm::{gemm_flops, matmul, profile_gemms};
use prigo_core::nn::panet::Panet;
use prigo_core::nn::policy::{Policy, SamplerKind};
use std::hint::black_box;
use std::path::PathBuf;
use std::time::Instant;

/// Best over `rounds` of the mean time per call of `f` over `iters` calls, in ms.
fn best_ms(rounds: usize, iters: usize, mut f: impl FnMut()) -> f64 {
    (0..rounds)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..iters {
                f();
            }
            t.elapsed().as_secs_f64() * 1e3 / iters as f64
        })
        .fold(f64::INFINITY, f64::min)
}

/// The best of 5 interleaved rounds of `iters` calls on each kernel set of `sets`
/// (`Kernels::Fused`, the default, last), in ms, in the order given.
fn interleaved<const N: usize>(iters: usize, sets: [Kernels; N], mut f: impl FnMut()) -> [f64; N] {
    let mut best = [f64::INFINITY; N];
    for _ in 0..5 {
        for (b, &k) in best.iter_mut().zip(&sets) {
            let _g = with_kernels(k);
            *b = b.min(best_ms(1, iters, &mut f));
        }
    }
    best
}

/// (graph, fused): [`interleaved`] on the op graph and the default fused kernels.
fn graph_and_fused(iters: usize, f: impl FnMut()) -> (f64, f64) {
    let [graph, fused] = interleaved(iters, [Kernels::Graph, Kernels::Fused], f);
    (graph, fused)
}

/// GFLOP/s of one 256 x 256 x 256 GEMM on this thread: the peak the chunks are held to.
fn gemm_peak() -> f64 {
    let n = 256;
    let (a, b) = (vec![0.5f32; n * n], vec![0.25f32; n * n]);
    let mut c = vec![0f32; n * n];
    let ms = best_ms(5, 20, || matmul(n, n, n, black_box(&mut c), &a, (n, 1), &b, (n, 1)));
    2.0 * (n * n * n) as f64 / (ms * 1e6)
}

fn main() {
    let root = [PathBuf::from("checkpoints"), PathBuf::from("../../checkpoints")].into_iter().find(|p| p.is_dir()).expect("run from the repository root or rust/core");
    let peak = gemm_peak();
    let threads = std::env::var("RAYON_NUM_THREADS").map_or("unset (candle's default: one thread per core)".to_string(), |v| v);
    println!("## RAYON_NUM_THREADS {threads}\n");
    println!("Best of 5 interleaved rounds of 10 chunks. GEMM peak of this core: {peak:.1} GFLOP/s (one 256^3 GEMM).\n");
    println!("Fused, trainable convs: the fused kernels with every conv on its trainable op (`Kernels::FusedTrainable`, how chunks were sampled before the frozen k-major convs of `nn/fused_conv.rs`, bit-identical to them); fused: the default.\n");
    println!("| suite | policy-sampler | B | graph (ms) | fused, trainable convs (ms) | fused (ms) | graph / fused | trainable convs / fused | GEMM MFLOP per chunk | share of peak (fused) |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    each_chunk(&root, |suite, _, label, batch, chunk| {
        let before = gemm_flops();
        chunk();
        let flops = (gemm_flops() - before) as f64;
        let [graph, trainable, fused] = interleaved(10, [Kernels::Graph, Kernels::FusedTrainable, Kernels::Fused], chunk);
        let share = flops / (fused * 1e6) / peak;
        println!("| {suite} | {label} | {batch} | {graph:.2} | {trainable:.2} | {fused:.2} | {:.2} | {:.2} | {:.1} | {:.0}% |",
                 graph / fused, trainable / fused, flops / 1e6, 100.0 * share);
    });
    panets(&root);
    gemm_share(&root, peak);
}

/// How much of a fused chunk its GEMMs take and at which rate, per suite and B, then the
/// GEMM shapes of one chunk (libero_goal FP, B = 1) with their rates: whether a faster
/// chunk needs faster small GEMMs or less around them.
fn gemm_share(root: &std::path::Path, peak: f64) {
    println!("\n### Where a fused chunk's time goes: its GEMMs and the rest\n");
    println!("10 chunks with every GEMM timed (`fused_gemm::profile_gemms`); GEMM GFLOP/s: the chunk's GEMM FLOPs over the time inside its GEMMs.\n");
    println!("| suite | policy-sampler | B | chunk (ms) | in GEMMs (ms) | GEMM share | GEMM GFLOP/s | share of peak | rest (ms) |");
    println!("|---|---|---|---|---|---|---|---|---|");
    let mut shapes_of_one = None;
    each_chunk(root, |suite, name, label, batch, chunk| {
        chunk();
        profile_gemms(true);
        let (before, ms) = (gemm_flops(), best_ms(1, 10, &mut *chunk));
        let shapes = profile_gemms(false);
        let flops = (gemm_flops() - before) as f64 / 10.0;
        let gemm_ms = shapes.values().map(|&(_, ns)| ns as f64).sum::<f64>() / 10.0 / 1e6;
        let rate = flops / (gemm_ms * 1e6);
        println!("| {suite} | {label} | {batch} | {ms:.2} | {gemm_ms:.2} | {:.0}% | {rate:.1} | {:.0}% | {:.2} |", 100.0 * gemm_ms / ms, 100.0 * rate / peak, ms - gemm_ms);
        if suite == "libero_goal" && name == "fp" && batch == 1 {
            shapes_of_one = Some(shapes);
        }
    });
    let Some(shapes) = shapes_of_one else { return };
    println!("\nThe GEMMs of one libero_goal FP chunk (Euler-10, B = 1), by time: m x n x k (dst m x n; a conv's m is C_out, n is B x L_out, k is C_in x kernel), from the same 10 chunks.\n");
    println!("| m x n x k | calls per chunk | us per call | GFLOP/s | share of the chunk's GEMM time |");
    println!("|---|---|---|---|---|");
    let total: u64 = shapes.values().map(|&(_, ns)| ns).sum();
    let mut rows: Vec<_> = shapes.into_iter().collect();
    rows.sort_by_key(|&(_, (_, ns))| std::cmp::Reverse(ns));
    for ((m, n, k), (calls, ns)) in rows {
        let us = ns as f64 / calls as f64 / 1e3;
        println!("| {m} x {n} x {k} | {} | {us:.2} | {:.1} | {:.1}% |", calls / 10, 2.0 * (m * n * k) as f64 / (us * 1e3), 100.0 * ns as f64 / total as f64);
    }
}

/// Calls `f(suite, policy, label, B, chunk)` for every shipped DP (DDIM-10) and FP
/// (Euler-10) of the benchmarked suites at B = 1 and 8, `chunk` sampling one unguided chunk.
fn each_chunk(root: &std::path::Path, mut f: impl FnMut(&str, &str, &str, usize, &mut dyn FnMut())) {
    for suite in ["libero_goal", "libero_long", "chains", "metaworld_mt10"] {
        for (name, sampler, label) in [("dp", SamplerKind::Ddim(10), "DP-DDIM10"), ("fp", SamplerKind::Euler(10), "FP-EULER10")] {
            let Ok(p) = Policy::load(&root.join(suite).join(format!("{name}.json"))) else { continue };
            let cfg = p.config().clone();
            let text = p.meta.vocab.words.join(" ");
            for batch in [1usize, 8] {
                let obs = vec![0.1f64; batch * cfg.n_obs_steps * cfg.obs_dim];
                let texts = vec![text.as_str(); batch];
                let mut chunk = || {
                    black_box(p.sample_chunk(&obs, &texts, sampler, None, 1, None).unwrap());
                };
                f(suite, name, label, batch, &mut chunk);
            }
        }
    }
}

/// PANet's prediction (one per guided chunk) on the forward-only fused LayerNorm and
/// attention ops against the op graph, beside the FP chunk it guides.
fn panets(root: &std::path::Path) {
    println!("\n### PANet prediction (full taxonomy), once per guided chunk\n");
    println!("Best of 5 interleaved rounds of 50 predictions; the last column divides the fused prediction by the suite's fused FP chunk (Euler-10) at the same B.\n");
    println!("| suite | B | graph (ms) | fused (ms) | graph / fused | share of an FP chunk |");
    println!("|---|---|---|---|---|---|");
    for suite in ["libero_goal", "libero_long", "chains", "metaworld_mt10"] {
        let (Ok(p), Ok(fp)) = (Panet::load(&root.join(suite).join("panet_full.json")), Policy::load(&root.join(suite).join("fp.json"))) else { continue };
        let cfg = p.config().clone();
        let text = p.meta.vocab.words.join(" ");
        for batch in [1usize, 8] {
            let obs = vec![0.1f64; batch * cfg.n_obs_steps * cfg.obs_dim];
            let texts = vec![text.as_str(); batch];
            let mut predict = || {
                black_box(p.predict(&obs, &texts).unwrap());
            };
            let fcfg = fp.config().clone();
            let fobs = vec![0.1f64; batch * fcfg.n_obs_steps * fcfg.obs_dim];
            let chunk = best_ms(5, 5, || {
                black_box(fp.sample_chunk(&fobs, &texts, SamplerKind::Euler(10), None, 1, None).unwrap());
            });
            let (graph, fused) = graph_and_fused(50, &mut predict);
            println!("| {suite} | {batch} | {graph:.3} | {fused:.3} | {:.2} | {:.1}% |", graph / fused, 100.0 * fused / chunk);
        }
    }
}
