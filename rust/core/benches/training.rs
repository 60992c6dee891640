//! Where a training step of the shipped policy architecture spends its time: the step
//! (batch, loss, backward, AdamW, EMA) timed whole, and every GEMM in it timed by shape
//! (`fused_gemm::profile_gemms`), with the step's GEMMs on the AVX-512 kernel
//! (`nn/gemm_wide.rs`) and on gemm's kernels (`OptimConfig::wide_gemms`) in interleaved
//! rounds. `cargo bench -p prigo-core --bench training` (from the repository root or this
//! crate); `bench-training` compares the whole step with LeRobot's torch policy.

use prigo_core::nn::data::Demos;
use prigo_core::nn::fused_gemm::{gemm_flops, profile_gemms, GemmProfile};
use prigo_core::nn::gemm_wide::available;
use prigo_core::nn::params::WeightDtype;
use prigo_core::nn::policy::PolicyConfig;
use prigo_core::nn::train::{Keeping, OptimConfig};
use prigo_core::nn::train_policy::train_policy;
use prigo_core::rng::Rng;
use std::path::PathBuf;
use std::time::Instant;

const STEPS: usize = 30;
const WARMUP: usize = 5;
const BATCH: usize = 64;
const ROUNDS: usize = 6;

/// Ten episodes of 100 random steps in the shipped libero_goal shape, one instruction
/// per episode.
fn demos(obs_dim: usize, action_dim: usize) -> Demos {
    let mut rng = Rng::new(0);
    let (n_ep, len) = (10, 100);
    let obs = (0..n_ep * len * obs_dim).map(|_| rng.normal()).collect();
    let actions = (0..n_ep * len * action_dim).map(|_| (0.5 * rng.normal()).clamp(-1.0, 1.0)).collect();
    let instructions = (0..n_ep).map(|e| format!("put the object {e} on the plate and open the drawer")).collect();
    Demos::new(obs, obs_dim, actions, action_dim, (1..=n_ep).map(|e| e * len).collect(), instructions).expect("synthetic demos")
}

/// One timed training: (ms per step, GEMM FLOPs per step, the GEMMs timed by shape).
fn timed(cfg: &PolicyConfig, d: &Demos, wide: bool) -> (f64, f64, GemmProfile) {
    let opt = OptimConfig { steps: WARMUP + STEPS, batch_size: BATCH, lr: 1e-3, log_every: 1, seed: 0, wide_gemms: wide, ..Default::default() };
    let (mut stamps, mut flops_at) = (Vec::new(), Vec::new());
    let mut progress = |step: usize, _loss: f64| {
        if step == WARMUP {
            profile_gemms(true);
        }
        stamps.push(Instant::now());
        flops_at.push(gemm_flops());
        Ok(())
    };
    train_policy(d, cfg.clone(), &opt, WeightDtype::F32, &mut progress, &Keeping::default(), serde_json::Value::Null).expect("training");
    let shapes = profile_gemms(false);
    let ms = (*stamps.last().unwrap() - stamps[WARMUP - 1]).as_secs_f64() * 1e3 / STEPS as f64;
    (ms, (flops_at.last().unwrap() - flops_at[WARMUP - 1]) as f64 / STEPS as f64, shapes)
}

fn main() {
    let root = [PathBuf::from("checkpoints"), PathBuf::from("../../checkpoints")].into_iter().find(|p| p.is_dir()).expect("run from the repository root or rust/core");
    // `-- --wide-only`: the AVX-512 route alone (for `perf record` of it).
    let wide_only = std::env::args().any(|a| a == "--wide-only");
    let routes: &[(bool, &str)] = match (available(), wide_only) {
        (true, false) => &[(true, "AVX-512 kernel"), (false, "gemm's AVX2")],
        (true, true) => &[(true, "AVX-512 kernel")],
        (false, _) => &[(false, "gemm's kernels (no AVX-512F here)")],
    };
    println!("Batch {BATCH}, {STEPS} timed steps after {WARMUP} per training; {ROUNDS} rounds, the routes' order alternating; best round and median of the per-round ratios.\n");
    for name in ["dp", "fp"] {
        let meta: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(root.join("libero_goal").join(format!("{name}.json"))).expect("shipped meta")).expect("meta JSON");
        let cfg: PolicyConfig = serde_json::from_value(meta["config"].clone()).expect("shipped config");
        let d = demos(cfg.obs_dim, cfg.action_dim);
        let mut ms = vec![Vec::new(); routes.len()];
        let mut best: Vec<Option<(f64, f64, GemmProfile)>> = vec![None; routes.len()];
        for round in 0..ROUNDS {
            let mut order: Vec<usize> = (0..routes.len()).collect();
            if round % 2 == 1 {
                order.reverse();
            }
            for r in order {
                let run = timed(&cfg, &d, routes[r].0);
                ms[r].push(run.0);
                if best[r].as_ref().is_none_or(|b| run.0 < b.0) {
                    best[r] = Some(run);
                }
            }
        }
        println!("## {name}\n\n| GEMMs | best step (ms) | samples/s | GEMMs (ms) | GEMM share | GEMM GFLOP/s | steps per round (ms) |\n|---|---|---|---|---|---|---|");
        for (r, (_, label)) in routes.iter().enumerate() {
            let (step, flops, shapes) = best[r].as_ref().unwrap();
            let gemm_ms = shapes.values().map(|v| v.1).sum::<u64>() as f64 / 1e6 / STEPS as f64;
            let rounds: Vec<String> = ms[r].iter().map(|v| format!("{v:.1}")).collect();
            println!("| {label} | {step:.2} | {:.0} | {gemm_ms:.2} | {:.0}% | {:.1} | {} |", BATCH as f64 * 1e3 / step, 100.0 * gemm_ms / step, flops / (gemm_ms * 1e6), rounds.join(", "));
        }
        if routes.len() == 2 {
            let mut per_round: Vec<f64> = ms[1].iter().zip(&ms[0]).map(|(g, w)| g / w).collect();
            per_round.sort_by(f64::total_cmp);
            let median = (per_round[(ROUNDS - 1) / 2] + per_round[ROUNDS / 2]) / 2.0;
            println!("\nAVX-512 kernel speed-up of the whole step: {:.2} (best rounds), {median:.2} (median of per-round ratios).", best[1].as_ref().unwrap().0 / best[0].as_ref().unwrap().0);
        }
        for (r, (_, label)) in routes.iter().enumerate() {
            println!("\nThe 8 costliest GEMM shapes of the best round, {label}:\n\n| m | n | k | calls per step | ms per step | GFLOP/s |\n|---|---|---|---|---|---|");
            let mut rows: Vec<_> = best[r].as_ref().unwrap().2.iter().map(|(s, v)| (*s, *v)).collect();
            rows.sort_by_key(|r| std::cmp::Reverse(r.1 .1));
            for ((m, n, k), (calls, ns)) in rows.into_iter().take(8) {
                println!("| {m} | {n} | {k} | {:.0} | {:.3} | {:.1} |", calls as f64 / STEPS as f64, ns as f64 / 1e6 / STEPS as f64, 2.0 * (m * n * k) as f64 * calls as f64 / ns as f64);
            }
        }
        println!();
    }
}
