//! Autograd of the hand-written layers (fused ops with their own backward, see
//! `nn::fused`) against central finite differences, for the inputs and for every
//! parameter (candle's own conv1d input gradient was found wrong for kernel 5 on
//! batches > 1).

use candle_core::{Device, Tensor, Var};
use candle_nn::Module;
use prigo_core::nn::layers::{mish, Conv1d, GroupNorm, Linear};
use prigo_core::nn::params::SeededParams;

/// Compares d(sum(w * f(x)))/dv with central differences for v = x and each of `params`.
fn check(name: &str, params: &[(String, Var)], shape: &[usize], f: &dyn Fn(&Tensor) -> Tensor) {
    let dev = Device::Cpu;
    let n: usize = shape.iter().product();
    let x0: Vec<f32> = (0..n).map(|i| ((i * 37 % 11) as f32 - 5.0) / 3.0).collect();
    let x = Var::from_tensor(&Tensor::from_vec(x0.clone(), shape, &dev).unwrap()).unwrap();
    let y = f(x.as_tensor());
    let w = Tensor::from_vec((0..y.elem_count()).map(|i| (i % 7) as f32 - 3.0).collect::<Vec<f32>>(), y.shape(), &dev).unwrap();
    let loss = |y: Tensor| (y * &w).unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap();
    let grads = (f(x.as_tensor()) * &w).unwrap().sum_all().unwrap().backward().unwrap();
    let mut vars = vec![("x".to_string(), x.clone())];
    vars.extend(params.iter().cloned());
    for (vname, v) in &vars {
        let auto = grads.get(v.as_tensor()).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let v0 = v.as_tensor().flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let picks: Vec<usize> = (0..v0.len()).step_by((v0.len() / 5).max(1)).take(6).collect();
        for i in picks {
            let at = |d: f32| {
                let mut p = v0.clone();
                p[i] += d;
                v.set(&Tensor::from_vec(p, v.shape(), &dev).unwrap()).unwrap();
                let out = loss(f(x.as_tensor()));
                v.set(&Tensor::from_vec(v0.clone(), v.shape(), &dev).unwrap()).unwrap();
                out
            };
            let num = (at(1e-2) - at(-1e-2)) / 2e-2;
            assert!((auto[i] - num).abs() < 2e-2 * num.abs().max(1.0), "{name}: d/d{vname}[{i}] autograd {} vs numeric {num}", auto[i]);
        }
    }
}

#[test]
fn layer_gradients_match_finite_differences() {
    let layer = |pre: &str, make: &dyn Fn(candle_nn::VarBuilder) -> Box<dyn Module>| {
        let p = SeededParams::new(1);
        let m = make(p.builder().pp(pre));
        (p.vars(), m)
    };
    let (gp, gn) = layer("gn", &|vb| Box::new(GroupNorm::new(2, 4, vb).unwrap()));
    // A non-trivial affine part, so that the weight's gradient is not the bias's.
    for (i, (_, v)) in gp.iter().enumerate() {
        v.set(&((v.as_tensor() * (1.5 + i as f64)).unwrap() + 0.3).unwrap()).unwrap();
    }
    let (cp, conv) = layer("conv", &|vb| Box::new(Conv1d::new(4, 3, 5, 2, 1, vb).unwrap()));
    let (dp, down) = layer("down", &|vb| Box::new(Conv1d::new(4, 4, 3, 1, 2, vb).unwrap()));
    let (lp, lin) = layer("lin", &|vb| Box::new(Linear::new(8, 5, vb).unwrap()));
    check("mish", &[], &[2, 4, 8], &|x| mish(x).unwrap());
    check("group norm", &gp, &[2, 4, 8], &|x| gn.forward(x).unwrap());
    check("conv k5", &cp, &[2, 4, 8], &|x| conv.forward(x).unwrap());
    check("conv stride 2", &dp, &[2, 4, 8], &|x| down.forward(x).unwrap());
    check("linear 3-d", &lp, &[2, 4, 8], &|x| lin.forward(x).unwrap());
}

/// Mish's value and gradient stay finite where the naive formula overflows.
#[test]
fn mish_is_finite_for_large_inputs() {
    let x = Var::from_tensor(&Tensor::new(&[-200f32, -20.0, 0.0, 20.0, 200.0], &Device::Cpu).unwrap()).unwrap();
    let y = mish(x.as_tensor()).unwrap();
    let g = y.sum_all().unwrap().backward().unwrap().get(x.as_tensor()).unwrap().to_vec1::<f32>().unwrap();
    let y = y.to_vec1::<f32>().unwrap();
    assert!(y.iter().chain(&g).all(|v| v.is_finite()), "{y:?} {g:?}");
    assert!((y[4] - 200.0).abs() < 1e-3 && (g[4] - 1.0).abs() < 1e-4 && g[0].abs() < 1e-6);
}

/// The fused Mish against x tanh(ln(1 + e^x)) in f64.
#[test]
fn mish_matches_its_definition() {
    let xs: Vec<f32> = (-300..=300).map(|i| i as f32 / 10.0).collect();
    let y = mish(&Tensor::new(xs.as_slice(), &Device::Cpu).unwrap()).unwrap().to_vec1::<f32>().unwrap();
    for (x, y) in xs.iter().zip(y) {
        let x = *x as f64;
        let want = x * x.exp().ln_1p().tanh();
        assert!((y as f64 - want).abs() < 1e-5 * want.abs().max(1.0), "mish({x}) = {y}, want {want}");
    }
}

/// Mish's gradient against its definition in f64, d/dx x tanh(sp(x)) =
/// tanh(sp) + x (1 - tanh(sp)^2) sigmoid(x), over the whole range the networks see.
#[test]
fn mish_gradient_matches_its_definition() {
    let xs: Vec<f32> = (-400..=400).map(|i| i as f32 / 10.0).collect();
    let x = Var::from_tensor(&Tensor::new(xs.as_slice(), &Device::Cpu).unwrap()).unwrap();
    let g = mish(x.as_tensor()).unwrap().sum_all().unwrap().backward().unwrap().get(x.as_tensor()).unwrap().to_vec1::<f32>().unwrap();
    for (x, g) in xs.iter().zip(g) {
        let x = *x as f64;
        let t = x.exp().ln_1p().tanh();
        let want = t + x * (1.0 - t * t) / (1.0 + (-x).exp());
        assert!((g as f64 - want).abs() < 2e-6 * want.abs().max(1.0), "mish'({x}) = {g}, want {want}");
    }
}

/// The fused kernels' Mish (one exp) within 1e-6 of libm's (`Kernels::Graph`), and libm's
/// again, exactly, whenever the graph is asked for.
#[test]
fn fused_mish_is_close_and_scoped() {
    use prigo_core::nn::fused::{with_kernels, Kernels};
    let xs: Vec<f32> = (-400..=400).map(|i| i as f32 / 10.0).collect();
    let x = Tensor::new(xs.as_slice(), &Device::Cpu).unwrap();
    let graph = || {
        let _g = with_kernels(Kernels::Graph);
        mish(&x).unwrap().to_vec1::<f32>().unwrap()
    };
    let exact = graph();
    let fast = mish(&x).unwrap().to_vec1::<f32>().unwrap();
    for ((x, a), b) in xs.iter().zip(&exact).zip(&fast) {
        assert!((a - b).abs() <= 1e-6 * a.abs().max(1.0), "mish({x}): {a} vs {b}");
    }
    assert_eq!(graph(), exact);
}

/// The single-op Conv1d (any kernel, padding, stride, nearest upsampling), FiLM and dense
/// layers (`nn::fused_gemm`, the default kernels): the same values and
/// the same gradients as the op graph they replace (`Kernels::Graph`), within float
/// rounding; the graph again, exactly, whenever it is asked for.
#[test]
fn fused_layers_match_the_graph() {
    use prigo_core::nn::fused::{with_kernels, Kernels};
    use prigo_core::nn::layers::film;
    let dev = Device::Cpu;
    let close = |name: &str, a: &Tensor, b: &Tensor| {
        let (a, b) = (a.flatten_all().unwrap().to_vec1::<f32>().unwrap(), b.flatten_all().unwrap().to_vec1::<f32>().unwrap());
        assert_eq!(a.len(), b.len(), "{name}");
        for (i, (u, v)) in a.iter().zip(&b).enumerate() {
            assert!((u - v).abs() <= 1e-5 * u.abs().max(1.0), "{name}[{i}]: {u} vs {v}");
        }
    };
    // Values and gradients of sum(w * f(x)) for x and every parameter, under `k`.
    let run = |k: Kernels, x: &Var, params: &[(String, Var)], f: &dyn Fn(&Tensor) -> Tensor| {
        let _g = with_kernels(k);
        let y = f(x.as_tensor());
        let w = (0..y.elem_count()).map(|i| ((i * 13 % 7) as f32 - 3.0) / 2.0).collect::<Vec<_>>();
        let grads = (&y * Tensor::from_vec(w, y.shape(), &dev).unwrap()).unwrap().sum_all().unwrap().backward().unwrap();
        let mut out = vec![y, grads.get(x.as_tensor()).unwrap().clone()];
        out.extend(params.iter().map(|(_, v)| grads.get(v.as_tensor()).unwrap().clone()));
        out
    };
    let compare = |name: &str, x: &Var, params: &[(String, Var)], f: &dyn Fn(&Tensor) -> Tensor| {
        let graph = run(Kernels::Graph, x, params, f);
        let fused = run(Kernels::Fused, x, params, f);
        assert_eq!(graph[0].dims(), fused[0].dims(), "{name}");
        for (i, (a, b)) in graph.iter().zip(&fused).enumerate() {
            close(&format!("{name} output/gradient {i}"), a, b);
        }
        let again = run(Kernels::Graph, x, params, f);
        assert_eq!(again[0].flatten_all().unwrap().to_vec1::<f32>().unwrap(), graph[0].flatten_all().unwrap().to_vec1::<f32>().unwrap(), "{name}");
    };
    // (c_in, c_out, kernel, padding, stride, upsample, length)
    for &(ci, co, k, p, s, up, len) in &[(5, 3, 5, 2, 1, 1, 9), (4, 6, 3, 1, 2, 1, 8), (6, 2, 1, 0, 1, 1, 4), (3, 4, 3, 1, 1, 2, 5), (2, 3, 5, 0, 2, 1, 11)] {
        let params = SeededParams::new(3);
        let conv = Conv1d::new(ci, co, k, p, s, params.builder().pp("c")).unwrap();
        let x = Var::from_tensor(&Tensor::randn(0f32, 1.0, (3, ci, len), &dev).unwrap()).unwrap();
        compare(&format!("conv {ci}->{co} k{k} p{p} s{s} up{up}"), &x, &params.vars(), &|x| conv.forward_upsampled(x, up).unwrap());
    }
    let params = SeededParams::new(4);
    let lin = Linear::new(6, 5, params.builder().pp("lin")).unwrap();
    let x = Var::from_tensor(&Tensor::randn(0f32, 1.0, (2, 3, 6), &dev).unwrap()).unwrap();
    compare("dense", &x, &params.vars(), &|x| lin.forward(x).unwrap());
    let x = Var::from_tensor(&Tensor::randn(0f32, 1.0, (2, 3, 4), &dev).unwrap()).unwrap();
    let cond = Var::from_tensor(&Tensor::randn(0f32, 1.0, (2, 6), &dev).unwrap()).unwrap();
    compare("film", &x, &[("cond".into(), cond.clone())], &|x| film(x, cond.as_tensor()).unwrap());
}

/// The fused ops against finite differences too (not only against the graph), and the
/// graph's conv likewise.
#[test]
fn fused_and_graph_conv_gradients_match_finite_differences() {
    use prigo_core::nn::fused::{with_kernels, Kernels};
    for k in [Kernels::Fused, Kernels::Graph] {
        let _g = with_kernels(k);
        let p = SeededParams::new(1);
        let conv = Conv1d::new(4, 3, 5, 2, 1, p.builder().pp("conv")).unwrap();
        check(&format!("conv k5 ({k:?})"), &p.vars(), &[2, 4, 8], &|x| conv.forward(x).unwrap());
        let q = SeededParams::new(2);
        let up = Conv1d::new(4, 4, 3, 1, 1, q.builder().pp("up")).unwrap();
        check(&format!("upsampling conv ({k:?})"), &q.vars(), &[2, 4, 4], &|x| up.forward_upsampled(x, 2).unwrap());
        let r = SeededParams::new(3);
        let lin = Linear::new(8, 5, r.builder().pp("lin")).unwrap();
        check(&format!("dense ({k:?})"), &r.vars(), &[3, 8], &|x| lin.forward(x).unwrap());
    }
}

/// A frozen conv (inference: loaded weights, an input without gradient) at the small batches
/// sampling runs takes `FrozenConv`, another GEMM layout (`nn::fused_conv`), below 16 GEMM
/// columns and the trainable op from there: its outputs are bit-identical to the trainable
/// conv's on the same weights, for the U-Net's own shapes (kernels 5 and 3, strided
/// downsampling, upsampling, 7-256 channels) on both sides of that threshold.
#[test]
fn frozen_conv_is_bit_identical_to_the_trainable_one() {
    let dev = Device::Cpu;
    // (c_in, c_out, kernel, padding, stride, upsample, length)
    let shapes = [(7, 32, 5, 2, 1, 1, 16), (32, 64, 5, 2, 1, 1, 8), (64, 64, 3, 1, 2, 1, 8), (64, 128, 5, 2, 1, 1, 4),
                  (128, 128, 5, 2, 1, 1, 4), (256, 128, 5, 2, 1, 1, 4), (128, 64, 3, 1, 1, 2, 4), (64, 32, 5, 2, 1, 1, 16),
                  (32, 7, 1, 0, 1, 1, 16), (128, 256, 1, 0, 1, 1, 4)];
    for &(ci, co, k, p, s, up, len) in &shapes {
        let params = SeededParams::new(11);
        let trainable = Conv1d::new(ci, co, k, p, s, params.builder().pp("c")).unwrap();
        let weights: std::collections::HashMap<String, Tensor> =
            params.vars().into_iter().map(|(name, v)| (name, v.as_tensor().detach())).collect();
        let frozen = Conv1d::new(ci, co, k, p, s, candle_nn::VarBuilder::from_tensors(weights, candle_core::DType::F32, &dev).pp("c")).unwrap();
        for batch in [1, 2, 3, 8] {
            let x = Tensor::randn(0f32, 1.0, (batch, ci, len), &dev).unwrap();
            let bits = |t: Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap().into_iter().map(f32::to_bits).collect::<Vec<_>>();
            let a = bits(trainable.forward_upsampled(&x, up).unwrap());
            let b = bits(frozen.forward_upsampled(&x, up).unwrap());
            assert_eq!(a, b, "conv {ci}->{co} k{k} p{p} s{s} up{up} B{batch} L{len}");
        }
    }
}
