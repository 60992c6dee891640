//! The training GEMM (`nn/gemm_wide.rs`, AVX-512) against a float64 reference, over edge
//! shapes and every operand layout the layers use, and its routing: on only inside
//! `training_gemms()`, and only where the CPU has AVX-512F.

use prigo_core::nn::fused_gemm::matmul;
use prigo_core::nn::gemm_wide::{available, training_gemms, wide};
use prigo_core::rng::Rng;

fn reference(m: usize, n: usize, k: usize, a: &[f32], ls: (usize, usize), b: &[f32], rs: (usize, usize)) -> Vec<f64> {
    let mut c = vec![0f64; m * n];
    for i in 0..m {
        for j in 0..n {
            c[i * n + j] = (0..k).map(|p| a[i * ls.0 + p * ls.1] as f64 * b[p * rs.0 + j * rs.1] as f64).sum();
        }
    }
    c
}

#[test]
fn training_gemm_matches_a_float64_reference() {
    let mut rng = Rng::new(11);
    let sizes = [1usize, 7, 8, 9, 31, 32, 33, 65, 130];
    let ks = [1usize, 5, 255, 256, 257, 600];
    let mut checked = 0;
    for (t, &m) in sizes.iter().enumerate() {
        for (u, &n) in sizes.iter().rev().enumerate() {
            let k = ks[(t + u) % ks.len()];
            for (lt, rt) in [(false, false), (true, false), (false, true), (true, true)] {
                let a: Vec<f32> = (0..m * k).map(|_| rng.normal() as f32).collect();
                let b: Vec<f32> = (0..k * n).map(|_| rng.normal() as f32).collect();
                let ls = if lt { (1, m) } else { (k, 1) };
                let rs = if rt { (1, k) } else { (n, 1) };
                let want = reference(m, n, k, &a, ls, &b, rs);
                let mut got = vec![f32::NAN; m * n];
                {
                    let _g = training_gemms(true);
                    matmul(m, n, k, &mut got, &a, ls, &b, rs);
                }
                let tol = 1e-5 * (k as f64).sqrt() * 4.0;
                for (i, (g, w)) in got.iter().zip(&want).enumerate() {
                    assert!((*g as f64 - w).abs() <= tol * (1.0 + w.abs()), "({m}, {n}, {k}) lt {lt} rt {rt}: [{i}] {g} vs {w}");
                }
                checked += 1;
            }
        }
    }
    assert_eq!(checked, sizes.len() * sizes.len() * 4);
    if !available() {
        eprintln!("this CPU has no AVX-512F: the shapes ran on gemm's kernels");
    }
}

#[test]
fn training_gemms_are_scoped_to_the_guard() {
    assert!(!wide());
    {
        let _g = training_gemms(true);
        assert_eq!(wide(), available());
        {
            let _inner = training_gemms(false);
            assert!(!wide());
        }
        {
            let _inner = training_gemms(true);
            assert_eq!(wide(), available());
        }
        assert_eq!(wide(), available());
    }
    assert!(!wide());
    // Another thread starts with inference's kernels.
    let _g = training_gemms(true);
    assert!(!std::thread::spawn(wide).join().unwrap());
}
