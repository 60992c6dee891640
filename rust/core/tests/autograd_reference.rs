//! The hand-written guidance gradient against candle's autograd on the same loss
//! (paper scores, full taxonomy, LIBERO layout), including the previous-width coupling.

use candle_core::{DType, Device, Tensor, Var, D};
use prigo_core::labels::layout::ActionLayout;
use prigo_core::labels::primitive::Taxonomy;
use prigo_core::labels::scores::ScoreVariant;
use prigo_core::labels::soft::{loss_grad, Objective, SoftConfig, DEFAULT_EPS};
use prigo_core::rng::Rng;
use prigo_core::shape::ChunkShape;

fn smooth_norm(v: &Tensor, eps: f64) -> candle_core::Result<Tensor> {
    v.sqr()?.sum_keepdim(D::Minus1)?.affine(1.0, eps * eps)?.sqrt()
}

/// L_b = mean_k CE(y, softmax(f / T)) written with tensor ops, summed over b.
fn candle_loss(a: &Tensor, y: &Tensor, prev: &Tensor, temperature: f64) -> candle_core::Result<Tensor> {
    let (_, h, _) = a.dims3()?;
    let x = a.narrow(2, 0, 3)?;
    let r = a.narrow(2, 3, 3)?;
    let w = a.narrow(2, 6, 1)?.affine(-0.5, 0.5)?; // (1 - g) / 2
    let w_prev = Tensor::cat(&[prev, &w.narrow(1, 0, h - 1)?], 1)?;
    let dw = (&w - &w_prev)?;
    let nx = smooth_norm(&x, DEFAULT_EPS)?;
    let nr = smooth_norm(&r, DEFAULT_EPS)?;
    let adw = dw.sqr()?.affine(1.0, DEFAULT_EPS * DEFAULT_EPS)?.sqrt()?;
    let x1 = x.narrow(2, 0, 1)?;
    let f0 = ((&nx + &nr)? + &adw)?.neg()?;
    let f = Tensor::cat(
        &[&f0, &dw.neg()?, &dw, &x1, &x1.neg()?, &(&nr - &nx)?, &(&x1 + &nr)?, &(&nr - &x1)?],
        2,
    )?;
    let logp = candle_nn::ops::log_softmax(&f.affine(1.0 / temperature, 0.0)?, D::Minus1)?;
    (y * logp)?.sum_all()?.affine(-1.0 / h as f64, 0.0)
}

#[test]
fn analytic_gradient_equals_autograd() {
    let dev = Device::Cpu;
    let mut rng = Rng::new(21);
    for case in 0..5 {
        let (b, h) = (3, 16);
        let chunk: Vec<f64> = (0..b * h * 7).map(|_| 0.4 * rng.normal()).collect();
        let target: Vec<f64> = common_target(&mut rng, b * h);
        let prev: Vec<f64> = (0..b).map(|_| rng.uniform()).collect();
        let temperature = 0.3 + 0.4 * case as f64;
        let cfg = SoftConfig::new(ActionLayout::default(), Taxonomy::Full, ScoreVariant::Paper, temperature).unwrap();
        let obj = Objective::new(cfg, ChunkShape { batch: b, horizon: h, dim: 7 }, target.clone(), prev.clone()).unwrap();
        let (losses, grad) = loss_grad(&obj, &chunk).unwrap();

        let a = Var::from_slice(&chunk, (b, h, 7), &dev).unwrap();
        let y = Tensor::from_slice(&target, (b, h, 8), &dev).unwrap();
        let p = Tensor::from_slice(&prev, (b, 1, 1), &dev).unwrap();
        let l = candle_loss(a.as_tensor(), &y, &p, temperature).unwrap();
        let total = l.to_dtype(DType::F64).unwrap().to_scalar::<f64>().unwrap();
        assert!((total - losses.iter().sum::<f64>()).abs() < 1e-10, "loss {total} vs {losses:?}");
        let g = l.backward().unwrap().get(&a).unwrap().flatten_all().unwrap().to_vec1::<f64>().unwrap();
        let err = g.iter().zip(&grad).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
        assert!(err < 1e-10, "case {case}: max |autograd - analytic| = {err:e}");
    }
}

fn common_target(rng: &mut Rng, rows: usize) -> Vec<f64> {
    let mut t = Vec::new();
    for _ in 0..rows {
        let row: Vec<f64> = (0..8).map(|_| rng.normal().exp()).collect();
        let s: f64 = row.iter().sum();
        t.extend(row.iter().map(|v| v / s));
    }
    t
}
