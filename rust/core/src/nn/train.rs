//! The training loop shared by the policies and PANet: AdamW with linear warm-up and
//! cosine decay, an exponential moving average of the weights (what gets saved), and a
//! progress callback that sees the mean loss of every logging window.
//!
//! Every random draw comes from the core's seeded [`Rng`] on the host and the CPU
//! kernels are deterministic, so one seed gives the same weights bit for bit.

use crate::error::{Error, Result};
use crate::nn::checkpoint::LossPoint;
use crate::nn::params::{nn_err, SeededParams, Weights};
use crate::rng::Rng;
use candle_core::Tensor;
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct OptimConfig {
    pub steps: usize,
    pub batch_size: usize,
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub weight_decay: f64,
    pub warmup_steps: usize,
    /// Final EMA decay (ramped up from 0 as in Diffusion Policy's EMA model).
    pub ema_decay: f64,
    pub seed: u64,
    pub log_every: usize,
}

impl Default for OptimConfig {
    fn default() -> Self {
        OptimConfig {
            steps: 3000,
            batch_size: 64,
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            weight_decay: 1e-6,
            warmup_steps: 100,
            ema_decay: 0.995,
            seed: 0,
            log_every: 50,
        }
    }
}

impl OptimConfig {
    pub fn validate(&self) -> Result<()> {
        if self.steps == 0 || self.batch_size == 0 || self.log_every == 0 {
            return Err(Error::config("steps, batch_size and log_every must be > 0"));
        }
        if !(self.lr.is_finite() && self.lr > 0.0) || !(0.0..1.0).contains(&self.ema_decay) {
            return Err(Error::config(format!("need lr > 0 and ema_decay in [0, 1), got {} and {}", self.lr, self.ema_decay)));
        }
        Ok(())
    }

    fn lr_at(&self, step: usize) -> f64 {
        if step < self.warmup_steps {
            return self.lr * (step + 1) as f64 / self.warmup_steps as f64;
        }
        let span = (self.steps - self.warmup_steps.min(self.steps)).max(1) as f64;
        let p = (step - self.warmup_steps) as f64 / span;
        self.lr * 0.5 * (1.0 + (std::f64::consts::PI * p).cos())
    }
}

/// Called after each logging window with (step, mean loss); an `Err` stops training
/// (the bindings use it for Ctrl-C).
pub type Progress<'a> = &'a mut dyn FnMut(usize, f64) -> Result<()>;

/// Runs `cfg.steps` optimizer steps on `loss(step, rng)`; returns the EMA weights and
/// the loss log.
pub fn fit(params: &SeededParams, cfg: &OptimConfig, mut loss: impl FnMut(usize, &mut Rng) -> Result<Tensor>, progress: Progress) -> Result<(Weights, Vec<LossPoint>)> {
    cfg.validate()?;
    let vars = params.vars();
    let mut opt = AdamW::new(
        vars.iter().map(|(_, v)| v.clone()).collect(),
        ParamsAdamW {
            lr: cfg.lr_at(0),
            beta1: cfg.beta1,
            beta2: cfg.beta2,
            eps: 1e-8,
            weight_decay: cfg.weight_decay,
        },
    )
    .map_err(nn_err("optimizer"))?;
    // Detached: an EMA built from Var-backed tensors would otherwise keep the op graph
    // of every past update alive (memory grows with each step).
    let mut ema: Vec<Tensor> = vars.iter().map(|(_, v)| v.as_tensor().copy().map(|t| t.detach())).collect::<candle_core::Result<_>>().map_err(nn_err("ema"))?;
    let mut rng = Rng::new(cfg.seed ^ 0x7472_6169_6e00);
    let mut log = Vec::new();
    let (mut window_sum, mut window_n) = (0.0, 0usize);
    for step in 0..cfg.steps {
        opt.set_learning_rate(cfg.lr_at(step));
        let l = loss(step, &mut rng)?;
        let value = l.to_scalar::<f32>().map_err(nn_err("loss"))? as f64;
        if !value.is_finite() {
            return Err(Error::NonFinite { what: format!("training loss at step {step}"), index: 0, value });
        }
        opt.backward_step(&l).map_err(nn_err("backward"))?;
        let decay = cfg.ema_decay.min((1.0 + step as f64) / (10.0 + step as f64));
        for (e, (_, v)) in ema.iter_mut().zip(&vars) {
            *e = ((&*e * decay).map_err(nn_err("ema"))? + (v.as_tensor().detach() * (1.0 - decay)).map_err(nn_err("ema"))?).map_err(nn_err("ema"))?.detach();
        }
        window_sum += value;
        window_n += 1;
        if window_n == cfg.log_every || step + 1 == cfg.steps {
            let mean = window_sum / window_n as f64;
            log.push(LossPoint { step: step + 1, loss: mean });
            progress(step + 1, mean)?;
            (window_sum, window_n) = (0.0, 0);
        }
    }
    let weights = vars.iter().zip(ema).map(|((k, _), t)| (k.clone(), t)).collect();
    Ok((weights, log))
}

/// Draws `n` indices uniformly from 0..len (with replacement).
pub fn draw_batch(rng: &mut Rng, len: usize, n: usize) -> Vec<usize> {
    (0..n).map(|_| ((rng.uniform() * len as f64) as usize).min(len - 1)).collect()
}
