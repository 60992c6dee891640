//! The analytic guidance gradient against central finite differences in f64.

mod common;

use common::*;
use prigo_core::labels::soft::{loss_grad, SoftConfig};
use prigo_core::rng::Rng;
use prigo_core::sampling::guidance::{Guidance, GuidanceConfig};
use prigo_core::shape::{ChunkShape, Normalizer};

fn total_loss(f: &dyn Fn(&[f64]) -> Vec<f64>, x: &[f64]) -> f64 {
    f(x).iter().sum()
}

/// Norm-wise relative error of `g` against central differences of `f` at `x`.
fn fd_rel_error(f: &dyn Fn(&[f64]) -> Vec<f64>, x: &[f64], g: &[f64]) -> f64 {
    let h = 1e-6;
    let mut num = 0.0;
    let mut den = 0.0;
    let mut xp = x.to_vec();
    for i in 0..x.len() {
        xp[i] = x[i] + h;
        let up = total_loss(f, &xp);
        xp[i] = x[i] - h;
        let dn = total_loss(f, &xp);
        xp[i] = x[i];
        let fd = (up - dn) / (2.0 * h);
        num += (fd - g[i]).powi(2);
        den += g[i].powi(2);
    }
    (num / den.max(1e-30)).sqrt()
}

#[test]
fn analytic_gradient_matches_finite_differences() {
    let mut rng = Rng::new(11);
    let mut worst: f64 = 0.0;
    for layout in layouts() {
        for scores in variants() {
            for tax in TAXONOMIES {
                for case in 0..6 {
                    let temperature = 0.3 + 1.5 * rng.uniform();
                    let cfg = SoftConfig::new(layout.clone(), tax, scores, temperature).unwrap();
                    let shape = ChunkShape { batch: 2, horizon: 5, dim: layout.dim };
                    let obj = random_objective(&mut rng, cfg, shape, case % 2 == 0);
                    let x = random_chunk(&mut rng, shape.len(), 0.3);
                    let (_, g) = loss_grad(&obj, &x).unwrap();
                    let f = |c: &[f64]| obj.loss_grad(c, None);
                    let err = fd_rel_error(&f, &x, &g);
                    assert!(err < 1e-5, "{:?} {:?} {:?}: relative error {err:e}", layout.gripper_convention, scores.name(), tax);
                    worst = worst.max(err);
                }
            }
        }
    }
    eprintln!("worst relative error {worst:e}");
}

#[test]
fn gradient_through_the_normalizer_and_mask() {
    let mut rng = Rng::new(5);
    for scores in variants() {
        for tax in TAXONOMIES {
            let layout = prigo_core::labels::layout::ActionLayout::default();
            let cfg = SoftConfig::new(layout, tax, scores, 0.7).unwrap();
            let shape = ChunkShape { batch: 3, horizon: 4, dim: 7 };
            let obj = random_objective(&mut rng, cfg, shape, true);
            let scale: Vec<f64> = (0..7).map(|_| 0.05 + rng.uniform()).collect();
            let offset: Vec<f64> = (0..7).map(|_| 0.1 * rng.normal()).collect();
            let norm = Normalizer::new(scale, offset).unwrap();
            let mut gcfg = GuidanceConfig::default();
            gcfg.dim_mask = Some(vec![true, true, true, true, false, true, true]);
            let guid = Guidance::new(gcfg.check().unwrap(), obj, norm).unwrap();
            let x = random_chunk(&mut rng, shape.len(), 1.0);
            let mut g = vec![0.0; x.len()];
            guid.loss_grad_normalized(&x, Some(&mut g));
            // The masked dim (4) gets no gradient; compare the rest with finite
            // differences of the loss in normalized units.
            assert!(g.iter().skip(4).step_by(7).all(|v| *v == 0.0));
            let mut unmasked = GuidanceConfig::default();
            unmasked.dim_mask = None;
            let full = Guidance::new(unmasked.check().unwrap(), guid.objective.clone(), guid.normalizer.clone()).unwrap();
            let mut gf = vec![0.0; x.len()];
            full.loss_grad_normalized(&x, Some(&mut gf));
            let f = |c: &[f64]| full.loss_grad_normalized(c, None);
            let err = fd_rel_error(&f, &x, &gf);
            assert!(err < 1e-5, "{} {:?}: {err:e}", scores.name(), tax);
        }
    }
}

#[test]
fn gradient_is_finite_at_zero_motion() {
    let layout = prigo_core::labels::layout::ActionLayout::default();
    for scores in variants() {
        for tax in TAXONOMIES {
            let cfg = SoftConfig::new(layout.clone(), tax, scores, 1.0).unwrap();
            let shape = ChunkShape { batch: 1, horizon: 3, dim: 7 };
            let c = cfg.n_classes();
            let obj = prigo_core::labels::soft::Objective::new(cfg, shape, vec![1.0 / c as f64; c], vec![0.0]).unwrap();
            // All-zero translation/rotation with the width equal to prev_width (g = 1).
            let mut x = vec![0.0; 21];
            for k in 0..3 {
                x[k * 7 + 6] = 1.0;
            }
            let (l, g) = loss_grad(&obj, &x).unwrap();
            assert!(l.iter().chain(&g).all(|v| v.is_finite()));
        }
    }
}

/// Meta-World's layout has no rotation: the rotation classes get probability exactly 0,
/// a target's mass on them changes neither the gradient nor (beyond a constant) the
/// loss, and the loss stays finite, for every taxonomy and both score variants.
#[test]
fn without_rotation_the_rotation_classes_are_out() {
    use prigo_core::labels::layout::ActionLayout;
    use prigo_core::labels::soft::{soft_distribution, Objective};
    let layout = ActionLayout::metaworld();
    let mut rng = Rng::new(21);
    for scores in variants() {
        for tax in TAXONOMIES {
            let cfg = SoftConfig::new(layout.clone(), tax, scores, 0.5).unwrap();
            let shape = ChunkShape { batch: 2, horizon: 6, dim: 4 };
            let x = random_chunk(&mut rng, shape.len(), 0.5);
            let prev = [1.0, 0.0];
            let p = soft_distribution(&cfg, shape, &x, &prev).unwrap();
            let c = cfg.n_classes();
            for row in p.chunks(c) {
                assert!((row.iter().sum::<f64>() - 1.0).abs() < 1e-12);
                for (k, v) in row.iter().enumerate() {
                    assert_eq!(*v == 0.0, !tax.class_possible(&layout, k), "{tax:?} {} class {k}: {v}", scores.name());
                }
            }
            // A target with and without mass on the impossible classes: same gradient.
            let base = common::random_target(&mut rng, shape.batch * shape.horizon, c);
            let mut extra = base.clone();
            for (i, v) in extra.iter_mut().enumerate() {
                if !tax.class_possible(&layout, i % c) {
                    *v += 0.5;
                }
            }
            let a = Objective::new(cfg.clone(), shape, base, prev.to_vec()).unwrap();
            let b = Objective::new(cfg.clone(), shape, extra, prev.to_vec()).unwrap();
            let (la, ga) = loss_grad(&a, &x).unwrap();
            let (lb, gb) = loss_grad(&b, &x).unwrap();
            assert_eq!(ga, gb);
            assert_eq!(la, lb);
            assert!(la.iter().all(|v| v.is_finite()));
        }
    }
}
