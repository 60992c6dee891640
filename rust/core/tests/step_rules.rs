//! The guided update's step rules (issue 15 §0): a backtracking update never raises the
//! loss at the clean estimate, at any eta; a bounded one moves no action further than
//! `max_step`; the raw one (the paper's) overshoots at large eta, which is why the others
//! exist.

mod common;

use common::*;
use prigo_core::labels::layout::ActionLayout;
use prigo_core::labels::primitive::Taxonomy;
use prigo_core::labels::soft::SoftConfig;
use prigo_core::rng::Rng;
use prigo_core::sampling::ddim::Ddim;
use prigo_core::sampling::guidance::{Guidance, GuidanceConfig};
use prigo_core::sampling::sampler::sample;
use prigo_core::sampling::schedule::DiffusionConfig;
use prigo_core::sampling::step_rule::{action_step_len, StepRule};
use prigo_core::shape::{ChunkShape, Normalizer};

const SHAPE: ChunkShape = ChunkShape { batch: 3, horizon: 16, dim: 7 };
const ETAS: [f64; 7] = [1e-3, 0.05, 0.5, 2.0, 10.0, 100.0, 1e4];

fn guidance(rng: &mut Rng, rule: StepRule, eta: f64, temperature: f64, scores_i: usize, tax: Taxonomy) -> Guidance {
    let scores = variants()[scores_i];
    let cfg = SoftConfig::new(ActionLayout::default(), tax, scores, temperature).unwrap();
    let obj = random_objective(rng, cfg, SHAPE, true);
    let gcfg = GuidanceConfig { eta, step_rule: rule, max_step: 0.05, ..Default::default() };
    // A non-identity normalizer: step lengths are measured in physical units.
    let scale: Vec<f64> = (0..7).map(|j| 0.5 + 0.1 * j as f64).collect();
    Guidance::new(gcfg.check().unwrap(), obj, Normalizer::new(scale, vec![0.0; 7]).unwrap()).unwrap()
}

/// One guided update of a random chunk: (loss before, loss after, step lengths, the
/// largest per-action move of `prev` in physical units, per batch element).
fn one_update(g: &Guidance, rng: &mut Rng) -> (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>) {
    let clean = random_chunk(rng, SHAPE.len(), 0.3);
    let mut prev = random_chunk(rng, SHAPE.len(), 1.0);
    let before = prev.clone();
    let s = g.apply(0, 10, 1.0, clean, &mut prev).expect("inside the window");
    let per = SHAPE.horizon * SHAPE.dim;
    let moved = (0..SHAPE.batch)
        .map(|e| {
            let d: Vec<f64> = (e * per..(e + 1) * per).map(|k| prev[k] - before[k]).collect();
            action_step_len(&d, &g.normalizer.scale)
        })
        .collect();
    (s.loss_before, s.loss_after, s.step_len, moved)
}

#[test]
fn backtracking_never_raises_the_loss_at_any_eta() {
    let mut rng = Rng::new(11);
    let (mut cases, mut moved_cases) = (0, 0);
    for &eta in &ETAS {
        for temperature in [0.1, 0.5, 2.0] {
            for scores_i in 0..2 {
                for tax in TAXONOMIES {
                    for _ in 0..4 {
                        let g = guidance(&mut rng, StepRule::Backtracking, eta, temperature, scores_i, tax);
                        let (b, a, len, moved) = one_update(&g, &mut rng);
                        for e in 0..SHAPE.batch {
                            assert!(a[e] <= b[e], "eta {eta} T {temperature} {tax:?}: {} -> {}", b[e], a[e]);
                            assert!(moved[e] <= 0.05 * (1.0 + 1e-9), "bounded too: moved {}", moved[e]);
                            assert!((moved[e] - len[e]).abs() <= 1e-12, "step_len is the move");
                            cases += 1;
                            moved_cases += usize::from(a[e] < b[e]);
                        }
                    }
                }
            }
        }
    }
    // Not vacuous: most updates do move and lower the loss.
    assert!(moved_cases * 2 > cases, "{moved_cases} of {cases} lowered the loss");
}

#[test]
fn the_raw_step_overshoots_at_large_eta_and_the_bounded_one_moves_at_most_max_step() {
    let mut rng = Rng::new(12);
    let (mut raw_rises, mut n) = (0, 0);
    for _ in 0..20 {
        let g = guidance(&mut rng, StepRule::Raw, 100.0, 0.1, 1, Taxonomy::Full);
        let (b, a, _, moved) = one_update(&g, &mut rng);
        for e in 0..SHAPE.batch {
            raw_rises += usize::from(a[e] > b[e]);
            assert!(moved[e] > 0.05, "a raw step at eta 100 is long: {}", moved[e]);
            n += 1;
        }
    }
    assert!(raw_rises * 4 > n, "the raw step should overshoot often at eta 100: {raw_rises} of {n}");
    for &eta in &ETAS {
        let g = guidance(&mut rng, StepRule::Bounded, eta, 0.5, 0, Taxonomy::Full);
        let (_, _, len, moved) = one_update(&g, &mut rng);
        for e in 0..SHAPE.batch {
            assert!(moved[e] <= 0.05 * (1.0 + 1e-9) && (moved[e] - len[e]).abs() <= 1e-12, "eta {eta}: {}", moved[e]);
        }
    }
}

#[test]
fn a_rejected_step_leaves_the_sample_unmoved_and_is_counted() {
    let mut rng = Rng::new(13);
    // No halving allowed, a huge eta and a 1.0 bound: each step is taken whole (1.0 in
    // action units) or rejected, and at this seed both happen.
    let mut g = guidance(&mut rng, StepRule::Backtracking, 1e4, 0.1, 1, Taxonomy::Full);
    g.config.max_halvings = 0;
    g.config.max_step = 1.0;
    let (mut rejected, mut total) = (0, 0);
    for _ in 0..20 {
        let clean = random_chunk(&mut rng, SHAPE.len(), 0.3);
        let mut prev = random_chunk(&mut rng, SHAPE.len(), 1.0);
        let before = prev.clone();
        let s = g.apply(0, 10, 1.0, clean, &mut prev).unwrap();
        let per = SHAPE.horizon * SHAPE.dim;
        for e in 0..SHAPE.batch {
            let unmoved = prev[e * per..(e + 1) * per] == before[e * per..(e + 1) * per];
            assert_eq!(unmoved, s.rejected[e] == 1, "element {e}");
            assert_eq!(s.halvings[e], 0);
            if s.rejected[e] == 1 {
                assert_eq!(s.loss_after[e], s.loss_before[e]);
                assert_eq!(s.step_len[e], 0.0);
            }
            rejected += s.rejected[e];
            total += 1;
        }
    }
    assert!(rejected > 0 && rejected < total, "{rejected} of {total} rejected");
}

#[test]
fn backtracking_through_the_sampler_lowers_every_steps_loss() {
    let mut rng = Rng::new(14);
    let sched = Ddim::new(DiffusionConfig { num_inference_steps: 10, clip_sample: false, ..Default::default() }).unwrap();
    for &eta in &[0.5, 2.0, 100.0] {
        let g = guidance(&mut rng, StepRule::Backtracking, eta, 0.1, 1, Taxonomy::Full);
        let out = sample(&sched, &mut smooth_denoiser, SHAPE, None, 3, Some(&g)).unwrap();
        assert_eq!(out.stats.len(), 10);
        for s in &out.stats {
            for e in 0..SHAPE.batch {
                assert!(s.loss_after[e] <= s.loss_before[e], "eta {eta} step {}", s.step);
            }
        }
        // Repeats: each repeat is its own line search, so the loss still cannot rise.
        let mut g3 = g.clone();
        g3.config.repeats = 3;
        let out = sample(&sched, &mut smooth_denoiser, SHAPE, None, 3, Some(&g3)).unwrap();
        assert!(out.stats.iter().all(|s| s.loss_after.iter().zip(&s.loss_before).all(|(a, b)| a <= b)));
    }
}

#[test]
fn step_rule_settings_are_validated_and_named() {
    for r in [StepRule::Raw, StepRule::Bounded, StepRule::Backtracking] {
        assert_eq!(StepRule::parse(r.name()).unwrap(), r);
    }
    assert!(StepRule::parse("armijo").is_err());
    let d = GuidanceConfig::default();
    assert_eq!((d.step_rule, d.max_step, d.max_halvings), (StepRule::Raw, 0.05, 8));
    assert!(GuidanceConfig { max_step: 0.0, ..Default::default() }.validate().is_err());
    assert!(GuidanceConfig { max_step: f64::NAN, ..Default::default() }.validate().is_err());
    assert!(GuidanceConfig { max_halvings: 31, ..Default::default() }.validate().is_err());
    GuidanceConfig { max_halvings: 0, step_rule: StepRule::Backtracking, ..Default::default() }.validate().unwrap();
}
