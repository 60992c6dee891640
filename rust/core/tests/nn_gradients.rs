//! Autograd of the hand-written layers against central finite differences (candle's own
//! conv1d input gradient was found wrong for kernel 5 on batches > 1).

use candle_core::{Device, Tensor, Var};
use candle_nn::Module;
use prigo_core::nn::layers::{mish, Conv1d, GroupNorm};
use prigo_core::nn::params::SeededParams;

fn check(name: &str, f: &dyn Fn(&Tensor) -> Tensor) {
    let dev = Device::Cpu;
    let shape = (2, 4, 8);
    let x0: Vec<f32> = (0..64).map(|i| ((i * 37 % 11) as f32 - 5.0) / 3.0).collect();
    let x = Var::from_tensor(&Tensor::from_vec(x0.clone(), shape, &dev).unwrap()).unwrap();
    let y = f(x.as_tensor());
    let w = Tensor::from_vec((0..y.elem_count()).map(|i| (i % 7) as f32 - 3.0).collect::<Vec<f32>>(), y.shape(), &dev).unwrap();
    let loss = |y: Tensor| (y * &w).unwrap().sum_all().unwrap();
    let auto = loss(y).backward().unwrap().get(x.as_tensor()).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
    for i in [0usize, 5, 17, 40, 63] {
        let at = |d: f32| {
            let mut v = x0.clone();
            v[i] += d;
            loss(f(&Tensor::from_vec(v, shape, &dev).unwrap())).to_scalar::<f32>().unwrap()
        };
        let num = (at(1e-2) - at(-1e-2)) / 2e-2;
        assert!((auto[i] - num).abs() < 2e-2 * num.abs().max(1.0), "{name}: d/dx[{i}] autograd {} vs numeric {num}", auto[i]);
    }
}

#[test]
fn layer_gradients_match_finite_differences() {
    let p = SeededParams::new(1);
    let vb = p.builder();
    let gn = GroupNorm::new(2, 4, vb.pp("gn")).unwrap();
    let conv = Conv1d::new(4, 4, 5, 2, 1, vb.pp("conv")).unwrap();
    let down = Conv1d::new(4, 4, 3, 1, 2, vb.pp("down")).unwrap();
    check("mish", &|x| mish(x).unwrap());
    check("group norm", &|x| gn.forward(x).unwrap());
    check("conv k5", &|x| conv.forward(x).unwrap());
    check("conv stride 2", &|x| down.forward(x).unwrap());
}
