//! A policy network as a core [`Denoiser`], so the samplers call it without leaving
//! Rust: the condition is computed once per chunk, each step runs one forward pass.

use crate::sampling::sampler::{Denoiser, DenoiserFailure};
use crate::shape::ChunkShape;
use candle_core::{Device, Tensor};

/// A network that predicts from a sample (B, H, A), times (B,) and a condition (B, G).
pub trait ChunkNet {
    fn forward(&self, sample: &Tensor, t: &Tensor, cond: &Tensor) -> candle_core::Result<Tensor>;
}

/// A [`ChunkNet`] and its batch's condition: what the samplers step (the reference
/// policies' U-Net, `nn/policy.rs`, and the LeRobot port, `nn/lerobot_policy.rs`).
pub struct NativeDenoiser<'a, N: ChunkNet + ?Sized> {
    pub net: &'a N,
    /// (B, G) global condition of the batch.
    pub cond: Tensor,
}

impl<N: ChunkNet + ?Sized> NativeDenoiser<'_, N> {
    fn run(&self, sample: &[f64], shape: ChunkShape, t: f64) -> candle_core::Result<Vec<f32>> {
        let dev = Device::Cpu;
        let x: Vec<f32> = sample.iter().map(|&v| v as f32).collect();
        let x = Tensor::from_vec(x, (shape.batch, shape.horizon, shape.dim), &dev)?;
        let t = Tensor::full(t as f32, shape.batch, &dev)?;
        self.net.forward(&x, &t, &self.cond)?.flatten_all()?.to_vec1::<f32>()
    }
}

impl<N: ChunkNet + ?Sized> Denoiser for NativeDenoiser<'_, N> {
    fn predict(&mut self, sample: &[f64], shape: ChunkShape, t: f64, out: &mut [f64]) -> Result<(), DenoiserFailure> {
        let y = self.run(sample, shape, t).map_err(|e| DenoiserFailure::Failed(format!("native network: {e}")))?;
        if y.len() != out.len() {
            return Err(DenoiserFailure::Shape(format!("{} values", y.len())));
        }
        out.iter_mut().zip(y).for_each(|(o, v)| *o = v as f64);
        Ok(())
    }
}
