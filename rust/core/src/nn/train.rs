//! The training loop shared by the policies and PANet: AdamW with linear warm-up and
//! cosine decay, an exponential moving average of the weights (what gets saved), a
//! progress callback that sees the mean loss of every logging window, and a resumable
//! state ([`crate::nn::train_state`]) so that a killed run goes on where it stopped.
//!
//! Every random draw comes from the core's seeded [`Rng`] on the host and the CPU
//! kernels are deterministic, so one seed gives the same weights bit for bit.

use crate::error::{Error, Result};
use crate::nn::checkpoint::LossPoint;
use crate::nn::gemm_wide::training_gemms;
use crate::nn::params::{nn_err, SeededParams, Weights};
use crate::nn::train_state::{ParamState, StateHeader, TrainState};
use crate::rng::Rng;
use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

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
    /// The step's GEMMs on the AVX-512 kernel where the CPU has AVX-512F
    /// ([`crate::nn::gemm_wide`], 1.2-1.3x faster per step here); false keeps gemm's
    /// kernels, as every training before 2026-12-22 ran, to retrain a checkpoint of then
    /// bit for bit or to time the two side by side. No effect on other CPUs.
    pub wide_gemms: bool,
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
            wide_gemms: true,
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

/// Called every [`Session::snapshot_every`] steps with (step, EMA weights, loss log).
/// A snapshot's consumer: (step, EMA weights, loss log, training seconds so far, over
/// every session of a resumed run).
pub type Snapshot<'a> = &'a mut dyn FnMut(usize, &Weights, &[LossPoint], f64) -> Result<()>;

/// What a run keeps between sessions and hands out on the way; the default keeps and
/// hands out nothing.
#[derive(Default)]
pub struct Session<'a> {
    /// File of the resumable state ([`TrainState`]): resumed from when it exists (and
    /// was written by the same run), saved every `state_every` steps and when training
    /// is stopped, removed when the run finishes.
    pub state: Option<PathBuf>,
    pub state_every: usize,
    /// Everything that decides the result (data hash, network and optimizer configs).
    pub fingerprint: String,
    pub snapshot_every: usize,
    pub on_snapshot: Option<Snapshot<'a>>,
}

/// How a trainer keeps its run: the resumable state and snapshots of the EMA weights as
/// checkpoints (`<snapshot_dir>/step_<k>.json` + `.safetensors`, for learning curves and
/// checkpoint selection by rollouts).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Keeping {
    pub state: Option<PathBuf>,
    pub state_every: usize,
    pub snapshot_every: usize,
    pub snapshot_dir: Option<PathBuf>,
}

impl Keeping {
    /// The snapshot checkpoint of step `k`.
    pub fn snapshot_path(&self, k: usize) -> Option<PathBuf> {
        self.snapshot_dir.as_ref().map(|d| d.join(format!("step_{k:06}")))
    }

    /// A [`Session`] of this keeping: `fingerprint` names the run, `on_snapshot` saves one.
    pub fn session<'a>(&self, fingerprint: String, on_snapshot: Option<Snapshot<'a>>) -> Session<'a> {
        Session { state: self.state.clone(), state_every: self.state_every, fingerprint, snapshot_every: if self.snapshot_dir.is_some() { self.snapshot_every } else { 0 }, on_snapshot }
    }
}

/// FNV-1a of the JSON of everything that decides a run's result: a run's fingerprint.
pub fn fingerprint<T: Serialize>(parts: &T) -> String {
    let text = serde_json::to_string(parts).unwrap_or_default();
    let h = text.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3));
    format!("fnv1a64:{h:016x}")
}

/// The result of [`fit`]: EMA weights, the loss log and the wall time of all sessions.
pub struct Fitted {
    pub weights: Weights,
    pub losses: Vec<LossPoint>,
    pub seconds: f64,
}

fn tensor_err(e: candle_core::Error) -> Error {
    Error::Checkpoint(format!("training: {e}"))
}

/// AdamW (decoupled weight decay, bias-corrected moments, as PyTorch's and candle's) on
/// host-side f32 buffers: the moments are plain data, so a run can save and resume them.
fn adamw_update(p: &mut ParamState, g: &[f32], cfg: &OptimConfig, lr: f64, t: usize) {
    let (b1, b2) = (cfg.beta1 as f32, cfg.beta2 as f32);
    let scale_m = (1.0 / (1.0 - cfg.beta1.powi(t as i32))) as f32;
    let scale_v = (1.0 / (1.0 - cfg.beta2.powi(t as i32))) as f32;
    let decay = (1.0 - lr * cfg.weight_decay) as f32;
    let (lr, eps) = (lr as f32, 1e-8f32);
    for i in 0..g.len() {
        p.m[i] = b1 * p.m[i] + (1.0 - b1) * g[i];
        p.v[i] = b2 * p.v[i] + (1.0 - b2) * g[i] * g[i];
        p.theta[i] = p.theta[i] * decay - lr * (p.m[i] * scale_m) / ((p.v[i] * scale_v).sqrt() + eps);
    }
}

fn ema_weights(params: &[ParamState]) -> Result<Weights> {
    params.iter().map(|p| Ok((p.name.clone(), Tensor::from_slice(&p.ema, p.shape.as_slice(), &Device::Cpu).map_err(tensor_err)?))).collect()
}

/// Runs `cfg.steps` optimizer steps on `loss(step, rng)` (resuming from `session.state`
/// when it holds a state of this run); returns the EMA weights and the loss log. A run
/// resumed from a saved state ends with exactly the weights of an uninterrupted one:
/// every input of a step (weights, moments, EMA, generator) is restored bit for bit.
pub fn fit(params: &SeededParams, cfg: &OptimConfig, mut loss: impl FnMut(usize, &mut Rng) -> Result<Tensor>, progress: Progress, mut session: Session) -> Result<Fitted> {
    cfg.validate()?;
    let start = Instant::now();
    let vars = params.vars();
    let names: Vec<(String, Vec<usize>)> = vars.iter().map(|(k, v)| (k.clone(), v.dims().to_vec())).collect();
    let resumed = match &session.state {
        Some(path) if path.exists() => Some(TrainState::load(path, &session.fingerprint, &names)?),
        _ => None,
    };
    let (mut state, mut rng) = match resumed {
        Some(s) => {
            if s.header.step > cfg.steps {
                return Err(Error::config(format!("the training state is at step {}, past this run's {} steps", s.header.step, cfg.steps)));
            }
            for (p, (_, v)) in s.params.iter().zip(&vars) {
                v.set(&Tensor::from_slice(&p.theta, p.shape.as_slice(), &Device::Cpu).map_err(tensor_err)?).map_err(tensor_err)?;
            }
            let rng = Rng::from_state(s.header.rng, s.header.rng_spare.map(f64::from_bits));
            (s, rng)
        }
        None => {
            let mut ps = Vec::with_capacity(vars.len());
            for (name, v) in &vars {
                let theta = v.as_tensor().flatten_all().and_then(|t| t.to_vec1::<f32>()).map_err(tensor_err)?;
                let n = theta.len();
                ps.push(ParamState { name: name.clone(), shape: v.dims().to_vec(), ema: theta.clone(), theta, m: vec![0.0; n], v: vec![0.0; n] });
            }
            let header = StateHeader { fingerprint: session.fingerprint.clone(), step: 0, rng: [0; 4], rng_spare: None, log: Vec::new(), window_sum: 0f64.to_bits(), window_n: 0, seconds: 0.0 };
            (TrainState { header, params: ps }, Rng::new(cfg.seed ^ 0x7472_6169_6e00))
        }
    };
    let before = state.header.seconds;
    let save = |state: &mut TrainState, rng: &Rng, path: &Path| -> Result<()> {
        let (s, spare) = rng.state();
        state.header.rng = s;
        state.header.rng_spare = spare.map(f64::to_bits);
        state.header.seconds = before + start.elapsed().as_secs_f64();
        state.save(path)
    };
    for step in state.header.step..cfg.steps {
        // The step's GEMMs on AVX-512 where the CPU has it; snapshots and progress callbacks
        // (which may sample) keep inference's kernels.
        let wide = training_gemms(cfg.wide_gemms);
        let l = loss(step, &mut rng)?;
        let value = l.to_scalar::<f32>().map_err(nn_err("loss"))? as f64;
        if !value.is_finite() {
            return Err(Error::NonFinite { what: format!("training loss at step {step}"), index: 0, value });
        }
        let grads = l.backward().map_err(nn_err("backward"))?;
        drop(wide);
        let lr = cfg.lr_at(step);
        // The EMA decay ramps up as in Diffusion Policy's EMA model.
        let decay = cfg.ema_decay.min((1.0 + step as f64) / (10.0 + step as f64));
        let (d, keep) = (decay as f32, (1.0 - decay) as f32);
        for (p, (_, v)) in state.params.iter_mut().zip(&vars) {
            if let Some(g) = grads.get(v.as_tensor()) {
                let g = g.flatten_all().and_then(|t| t.to_vec1::<f32>()).map_err(tensor_err)?;
                adamw_update(p, &g, cfg, lr, step + 1);
                v.set(&Tensor::from_slice(&p.theta, p.shape.as_slice(), &Device::Cpu).map_err(tensor_err)?).map_err(tensor_err)?;
            }
            for (e, t) in p.ema.iter_mut().zip(&p.theta) {
                *e = d * *e + keep * *t;
            }
        }
        let h = &mut state.header;
        h.step = step + 1;
        h.window_sum = (f64::from_bits(h.window_sum) + value).to_bits();
        h.window_n += 1;
        if h.window_n == cfg.log_every || step + 1 == cfg.steps {
            let mean = f64::from_bits(h.window_sum) / h.window_n as f64;
            h.log.push((step + 1, mean.to_bits()));
            (h.window_sum, h.window_n) = (0f64.to_bits(), 0);
            if let Err(e) = progress(step + 1, mean) {
                if let Some(path) = &session.state {
                    save(&mut state, &rng, path)?; // stopped (Ctrl-C): the next run resumes here
                }
                return Err(e);
            }
        }
        if session.snapshot_every > 0 && (step + 1) % session.snapshot_every == 0 && step + 1 < cfg.steps {
            if let Some(cb) = session.on_snapshot.as_mut() {
                cb(step + 1, &ema_weights(&state.params)?, &state.header.losses(), before + start.elapsed().as_secs_f64())?;
            }
        }
        if let Some(path) = &session.state {
            if session.state_every > 0 && (step + 1) % session.state_every == 0 && step + 1 < cfg.steps {
                save(&mut state, &rng, path)?;
            }
        }
    }
    if let Some(path) = &session.state {
        std::fs::remove_file(path).ok(); // finished: the checkpoint is the result
    }
    Ok(Fitted { weights: ema_weights(&state.params)?, losses: state.header.losses(), seconds: before + start.elapsed().as_secs_f64() })
}

/// Draws `n` indices uniformly from 0..len (with replacement).
pub fn draw_batch(rng: &mut Rng, len: usize, n: usize) -> Vec<usize> {
    (0..n).map(|_| ((rng.uniform() * len as f64) as usize).min(len - 1)).collect()
}
