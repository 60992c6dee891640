//! Random test cases shared by the integration tests.
#![allow(dead_code)]

use prigo_core::labels::layout::{ActionLayout, GripperConvention};
use prigo_core::labels::primitive::{Taxonomy, Thresholds};
use prigo_core::labels::scores::ScoreVariant;
use prigo_core::labels::soft::{Objective, SoftConfig};
use prigo_core::rng::Rng;
use prigo_core::shape::ChunkShape;

pub const TAXONOMIES: [Taxonomy; 3] = [Taxonomy::Full, Taxonomy::NoPushPull, Taxonomy::NoHybrid];

pub fn thresholds() -> Thresholds {
    Thresholds::new(0.15, 0.12, 0.2).unwrap()
}

pub fn variants() -> [ScoreVariant; 2] {
    [ScoreVariant::Paper, ScoreVariant::Calibrated(thresholds())]
}

/// A non-default layout (A = 8, permuted indices, forward = y) to catch index mix-ups.
pub fn odd_layout(g: GripperConvention) -> ActionLayout {
    ActionLayout {
        dim: 8,
        translation: [7, 0, 2],
        rotation: Some([1, 5, 3]),
        gripper: 4,
        forward: 1,
        gripper_convention: g,
    }
}

pub fn layouts() -> Vec<ActionLayout> {
    vec![
        ActionLayout::with_gripper(GripperConvention::ClosePositive),
        ActionLayout::with_gripper(GripperConvention::Width),
        odd_layout(GripperConvention::ClosePositive),
        // Meta-World's 4-D layout without rotation.
        ActionLayout::metaworld(),
    ]
}

/// Random target distributions, rows of `c`.
pub fn random_target(rng: &mut Rng, rows: usize, c: usize) -> Vec<f64> {
    let mut t = Vec::with_capacity(rows * c);
    for _ in 0..rows {
        let row: Vec<f64> = (0..c).map(|_| (2.0 * rng.normal()).exp()).collect();
        let s: f64 = row.iter().sum();
        t.extend(row.iter().map(|v| v / s));
    }
    t
}

pub fn random_objective(rng: &mut Rng, cfg: SoftConfig, shape: ChunkShape, per_step: bool) -> Objective {
    let c = cfg.n_classes();
    let rows = if per_step { shape.batch * shape.horizon } else { shape.batch };
    let target = random_target(rng, rows, c);
    let prev: Vec<f64> = (0..shape.batch).map(|_| rng.uniform()).collect();
    Objective::new(cfg, shape, target, prev).unwrap()
}

pub fn random_chunk(rng: &mut Rng, n: usize, scale: f64) -> Vec<f64> {
    (0..n).map(|_| scale * rng.normal()).collect()
}

/// A smooth, deterministic stand-in denoiser for sampler-loop properties.
pub fn smooth_denoiser(x: &[f64], t: f64) -> Vec<f64> {
    x.iter().enumerate().map(|(i, v)| 0.5 * v.tanh() + 0.1 * (t * 0.01 + i as f64).sin()).collect()
}
