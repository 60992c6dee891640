//! Training of the reference policies on demonstrations: epsilon prediction over the
//! squaredcos_cap_v2 schedule (DP) or flow matching with a_t = t a + (1 - t) z and
//! target velocity a - z (FP, the paper's convention).

use crate::error::{Error, Result};
use crate::nn::checkpoint::{LossPoint, Meta, TrainReport, FORMAT_VERSION};
use crate::nn::data::{fit_minmax, normalize_into, Demos};
use crate::nn::params::{nn_err, SeededParams, WeightDtype, Weights};
use crate::nn::policy::{Policy, PolicyConfig, PolicyKind, PolicyNet, FORMAT};
use crate::nn::text::Vocab;
use crate::nn::train::{draw_batch, fingerprint, fit, Keeping, OptimConfig, Progress};
use crate::sampling::schedule::NoiseSchedule;
use candle_core::{Device, Tensor};

/// Scale floors of the min-max statistics: below them a dimension counts as constant.
const OBS_FLOOR: f64 = 1e-2;
const ACTION_FLOOR: f64 = 1e-2;

/// Trains a policy of `cfg.kind` (its `obs_dim`, `action_dim` must match `demos`;
/// `action_norm` is refitted from the data) and returns it with EMA weights.
/// `keeping` names the resumable state and the snapshots; `info` is the checkpoint's
/// provenance (suite, demo file, the init states it learned from), in every snapshot too.
pub fn train_policy(demos: &Demos, mut cfg: PolicyConfig, opt: &OptimConfig, dtype: WeightDtype, progress: Progress, keeping: &Keeping, info: serde_json::Value) -> Result<Policy> {
    if cfg.obs_dim != demos.obs_dim || cfg.action_dim != demos.action_dim {
        return Err(Error::shape("demos", format!("obs_dim {}, action_dim {}", cfg.obs_dim, cfg.action_dim), format!("obs_dim {}, action_dim {}", demos.obs_dim, demos.action_dim)));
    }
    cfg.action_norm = fit_minmax(&demos.actions, demos.action_dim, ACTION_FLOOR);
    cfg.validate()?;
    let vocab = Vocab::build(&demos.instructions);
    let obs_norm = fit_minmax(&demos.obs, demos.obs_dim, OBS_FLOOR);
    let params = SeededParams::new(opt.seed);
    let net = PolicyNet::new(&cfg, &vocab, params.builder()).map_err(nn_err("policy architecture"))?;
    let schedule = NoiseSchedule::new(cfg.diffusion.beta_schedule, cfg.diffusion.num_train_timesteps, cfg.diffusion.beta_start, cfg.diffusion.beta_end)?;
    let episodes: Vec<usize> = (0..demos.n_episodes()).collect();
    let index = demos.steps_of(&episodes);
    let tokens: Vec<Vec<u32>> = demos.instructions.iter().map(|s| vocab.encode(s)).collect();
    let (h, a, b) = (cfg.horizon, cfg.action_dim, opt.batch_size);
    let per_obs = cfg.n_obs_steps * cfg.obs_dim;
    let dev = Device::Cpu;

    let loss = |_step: usize, rng: &mut crate::rng::Rng| -> Result<Tensor> {
        let picks = draw_batch(rng, index.len(), b);
        let (mut obs, mut x0, mut ids) = (Vec::with_capacity(b * per_obs), Vec::with_capacity(b * h * a), Vec::with_capacity(b * vocab.max_len));
        let mut window = Vec::with_capacity(per_obs);
        let mut acts = Vec::with_capacity(h * a);
        for &p in &picks {
            let (e, k) = index[p];
            window.clear();
            demos.obs_window(e, k, cfg.n_obs_steps, &mut window);
            normalize_into(&obs_norm, &window, &mut obs);
            acts.clear();
            for s in demos.future(e, k, h) {
                acts.extend_from_slice(&demos.actions[s * a..(s + 1) * a]);
            }
            normalize_into(&cfg.action_norm, &acts, &mut x0);
            ids.extend_from_slice(&tokens[e]);
        }
        let noise: Vec<f32> = (0..b * h * a).map(|_| rng.normal() as f32).collect();
        let (xt, t, target): (Vec<f32>, Vec<f32>, Vec<f32>) = match cfg.kind {
            PolicyKind::Diffusion => {
                let steps: Vec<i64> = (0..b).map(|_| ((rng.uniform() * schedule.num_train_timesteps() as f64) as i64).min(schedule.num_train_timesteps() as i64 - 1)).collect();
                let xt = (0..b * h * a)
                    .map(|i| {
                        let ab = schedule.alphabar(steps[i / (h * a)]);
                        (ab.sqrt() as f32) * x0[i] + ((1.0 - ab).sqrt() as f32) * noise[i]
                    })
                    .collect();
                (xt, steps.iter().map(|&s| s as f32).collect(), noise)
            }
            PolicyKind::Flow => {
                let times: Vec<f32> = (0..b).map(|_| rng.uniform() as f32).collect();
                let xt = (0..b * h * a).map(|i| times[i / (h * a)] * x0[i] + (1.0 - times[i / (h * a)]) * noise[i]).collect();
                let v = x0.iter().zip(&noise).map(|(x, z)| x - z).collect();
                (xt, times, v)
            }
        };
        let f = || -> candle_core::Result<Tensor> {
            let obs = Tensor::from_vec(obs, (b, per_obs), &dev)?;
            let ids = Tensor::from_vec(ids, (b, vocab.max_len), &dev)?;
            let bias = ids.eq(crate::nn::text::PAD)?.to_dtype(candle_core::DType::F32)?.affine(-1e9, 0.0)?;
            let cond = net.condition(&obs, &ids, &bias)?;
            let xt = Tensor::from_vec(xt, (b, h, a), &dev)?;
            let t = Tensor::from_vec(t, b, &dev)?;
            let target = Tensor::from_vec(target, (b, h, a), &dev)?;
            (net.forward(&xt, &t, &cond)? - target)?.sqr()?.mean_all()
        };
        f().map_err(nn_err("policy training step"))
    };
    let data_hash = demos.hash();
    let meta = |steps: usize, seconds: f64, losses: Vec<LossPoint>| Meta {
        format: FORMAT.to_string(),
        version: FORMAT_VERSION,
        config: cfg.clone(),
        vocab: vocab.clone(),
        obs_norm: obs_norm.clone(),
        data_hash: data_hash.clone(),
        dtype,
        training: TrainReport { steps, batch_size: b, lr: opt.lr, seed: opt.seed, seconds, n_params: params.n_params(), n_episodes: demos.n_episodes(), n_samples: index.len(), losses, eval: serde_json::Value::Null, gemm: crate::nn::gemm_wide::training_route(opt.wide_gemms).into() },
        info: info.clone(),
    };
    // A snapshot records the training time of all the run's sessions (a resumed run
    // counts the time before its restart too), as the final checkpoint does.
    let mut snapshot = |k: usize, w: &Weights, log: &[LossPoint], seconds: f64| -> Result<()> {
        let path = keeping.snapshot_path(k).expect("snapshots are taken only with a folder");
        Policy::new(meta(k, seconds, log.to_vec()), w.clone())?.save(&path)
    };
    let print = fingerprint(&(&data_hash, &cfg, opt, dtype));
    let fitted = fit(&params, opt, loss, progress, keeping.session(print, Some(&mut snapshot)))?;
    Policy::new(meta(opt.steps, fitted.seconds, fitted.losses), fitted.weights)
}
