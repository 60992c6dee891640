//! Pure-Rust timings of the guidance math and the sampling loop (no Python).
//! `cargo bench -p prigo-core --bench core` prints one JSON object; the Python
//! benchmark (`python -m prigo_harness bench-core`) folds it into results/bench/core.md.

use prigo_core::labels::layout::ActionLayout;
use prigo_core::labels::primitive::Taxonomy;
use prigo_core::labels::scores::ScoreVariant;
use prigo_core::labels::soft::{Objective, SoftConfig};
use prigo_core::rng::Rng;
use prigo_core::sampling::ddpm::Ddpm;
use prigo_core::sampling::guidance::{Guidance, GuidanceConfig};
use prigo_core::sampling::sampler::{sample, Denoiser, DenoiserFailure};
use prigo_core::sampling::schedule::DiffusionConfig;
use prigo_core::shape::{ChunkShape, Normalizer};
use std::hint::black_box;
use std::time::Instant;

/// Best over `rounds` of the mean time per call of `f` over `iters` calls, in us (the
/// round least disturbed by other load).
fn time_us(rounds: usize, iters: usize, mut f: impl FnMut()) -> f64 {
    let v: Vec<f64> = (0..rounds)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..iters {
                f();
            }
            t.elapsed().as_secs_f64() * 1e6 / iters as f64
        })
        .collect();
    v.iter().copied().fold(f64::INFINITY, f64::min)
}

fn objective(batch: usize, rng: &mut Rng) -> Objective {
    let cfg = SoftConfig::new(ActionLayout::default(), Taxonomy::Full, ScoreVariant::Paper, 1.0).unwrap();
    let shape = ChunkShape { batch, horizon: 16, dim: 7 };
    let target: Vec<f64> = (0..batch * 16 * 8).map(|_| 0.125).collect();
    let prev: Vec<f64> = (0..batch).map(|_| rng.uniform()).collect();
    Objective::new(cfg, shape, target, prev).unwrap()
}

/// A denoiser that does no work, so the loop's own cost is what is timed.
struct Zero;

impl Denoiser for Zero {
    fn predict(&mut self, _: &[f64], _: ChunkShape, _: f64, out: &mut [f64]) -> Result<(), DenoiserFailure> {
        out.fill(0.0);
        Ok(())
    }
}

fn main() {
    let mut rng = Rng::new(0);
    let mut loss_grad = Vec::new();
    for batch in [1usize, 8, 64] {
        let obj = objective(batch, &mut rng);
        let chunk = rng.normals(batch * 16 * 7);
        let mut grad = vec![0.0; chunk.len()];
        let iters = 20_000 / batch;
        let us = time_us(11, iters, || {
            black_box(obj.loss_grad(black_box(&chunk), Some(&mut grad)));
        });
        loss_grad.push(format!("\"{batch}\": {us:.3}"));
    }
    let ddpm = Ddpm::new(DiffusionConfig::default()).unwrap();
    let shape = ChunkShape { batch: 1, horizon: 16, dim: 7 };
    // eta fixed here (the default was 0.1 until the project defaults moved to the core)
    // so that timings stay comparable across versions.
    let gcfg = GuidanceConfig { eta: 0.1, ..Default::default() };
    let guid = Guidance::new(gcfg.check().unwrap(), objective(1, &mut rng), Normalizer::identity(7)).unwrap();
    let unguided = time_us(11, 20, || {
        black_box(sample(&ddpm, &mut Zero, shape, None, 0, None).unwrap());
    }) / 100.0;
    let guided = time_us(11, 20, || {
        black_box(sample(&ddpm, &mut Zero, shape, None, 0, Some(&guid)).unwrap());
    }) / 100.0;
    let mut lean = guid.clone();
    lean.config.track_loss_after = false;
    let guided_lean = time_us(11, 20, || {
        black_box(sample(&ddpm, &mut Zero, shape, None, 0, Some(&lean)).unwrap());
    }) / 100.0;
    println!(
        "{{\"loss_grad_us\": {{{}}}, \"ddpm_step_us\": {{\"unguided\": {unguided:.3}, \"guided\": {guided:.3}, \"guided_no_loss_after\": {guided_lean:.3}}}}}",
        loss_grad.join(", ")
    );
}
