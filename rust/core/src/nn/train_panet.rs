//! Training and held-out evaluation of PANet. Labels are the core's hard labels (Eq. 2,
//! projected to the taxonomy) of the demonstration actions; the split is by episode.

use crate::error::{Error, Result};
use crate::labels::primitive::hard_labels;
use crate::nn::checkpoint::{Meta, TrainReport, FORMAT_VERSION};
use crate::nn::data::{fit_minmax, normalize_into, Demos};
use crate::nn::panet::{Panet, PanetConfig, PanetNet, FORMAT};
use crate::nn::params::{nn_err, SeededParams, WeightDtype};
use crate::nn::text::Vocab;
use crate::nn::train::{draw_batch, fingerprint, fit, Keeping, OptimConfig, Progress};
use crate::rng::Rng;
use candle_core::{Device, Tensor, D};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PanetTrainConfig {
    /// Every `holdout_every`-th episode (in the given order) is held out; 0 = none.
    pub holdout_every: usize,
    /// Weight classes by (N / (C n_c))^power; 0 = unweighted.
    pub class_weight_power: f64,
    /// An error between push and pull (alone or with rotation) counts as ambiguous when
    /// the forward component is below this fraction of the translation norm.
    pub ambiguous_fraction: f64,
    /// Grasp and release are single-step events of Eq. 2 (the step whose gripper command
    /// switches): label also the `event_window` steps before and after each one with it
    /// (never over another event), so the classes are learnable; 0 = Eq. 2 as it is.
    pub event_window: usize,
}

impl Default for PanetTrainConfig {
    fn default() -> Self {
        PanetTrainConfig {
            holdout_every: 5,
            class_weight_power: 0.0,
            ambiguous_fraction: 0.2,
            event_window: 0,
        }
    }
}

/// Held-out metrics, position 0 of the chunk (the paper's single prediction).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PanetEval {
    pub n: usize,
    pub accuracy: f64,
    /// confusion[true][predicted], counts.
    pub confusion: Vec<Vec<usize>>,
    pub class_names: Vec<String>,
    pub errors: usize,
    /// Errors that swap push and pull on a move with a near-zero forward component.
    pub ambiguous_errors: usize,
    /// Accuracy when those ambiguous errors count as correct.
    pub accuracy_ambiguity_forgiven: f64,
    pub train_accuracy: f64,
}

/// Labels of every step (N x horizon), each step followed by its next horizon - 1.
fn labels(demos: &Demos, cfg: &PanetConfig, event_window: usize) -> Result<Vec<u8>> {
    let names = cfg.taxonomy.class_names();
    let events: Vec<u8> = ["grasp", "release"].iter().filter_map(|n| names.iter().position(|c| c == n)).map(|i| i as u8).collect();
    let mut per_step = Vec::with_capacity(demos.n_steps());
    for e in 0..demos.n_episodes() {
        let r = demos.episode(e);
        let acts = &demos.actions[r.start * demos.action_dim..r.end * demos.action_dim];
        let mut ep = hard_labels(&cfg.layout, &cfg.thresholds, cfg.taxonomy, acts, 1, r.len(), None)?;
        widen_events(&mut ep, &events, event_window);
        per_step.extend(ep);
    }
    let mut out = Vec::with_capacity(demos.n_steps() * cfg.horizon);
    for e in 0..demos.n_episodes() {
        for k in demos.episode(e) {
            out.extend(demos.future(e, k, cfg.horizon).map(|s| per_step[s]));
        }
    }
    Ok(out)
}

/// Gives the `w` steps on each side of every event label (grasp, release) that label,
/// never across another event; where two windows overlap, the later event's label wins.
fn widen_events(labels: &mut [u8], events: &[u8], w: usize) {
    if w == 0 {
        return;
    }
    let orig = labels.to_vec();
    let is_event = |l: u8| events.contains(&l);
    for (t, &l) in orig.iter().enumerate() {
        if !is_event(l) {
            continue;
        }
        // Outwards from the event, up to w steps, not across another event.
        let before = (t.saturating_sub(w)..t).rev().take_while(|&s| !is_event(orig[s]));
        let after = (t + 1..(t + w + 1).min(orig.len())).take_while(|&s| !is_event(orig[s]));
        for s in before.chain(after).collect::<Vec<_>>() {
            labels[s] = l;
        }
    }
}

/// Whether confusing `t` and `p` is the push/pull sign ambiguity of Eq. 2 for `action`.
fn ambiguous(cfg: &PanetConfig, frac: f64, t: usize, p: usize, action: &[f64]) -> bool {
    let names = cfg.taxonomy.class_names();
    let swap = |a: &str, b: &str| (names[t] == a && names[p] == b) || (names[t] == b && names[p] == a);
    if !(swap("push", "pull") || swap("push+rotation", "pull+rotation")) {
        return false;
    }
    let x = cfg.layout.x(action);
    let norm = (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt();
    x[cfg.layout.forward].abs() < frac * norm
}

/// Trains one PANet; the held-out evaluation goes to `training.eval` of the result.
/// `keeping.state` makes the run resumable (PANets take no snapshots).
pub fn train_panet(demos: &Demos, cfg: PanetConfig, tcfg: &PanetTrainConfig, opt: &OptimConfig, dtype: WeightDtype, progress: Progress, keeping: &Keeping) -> Result<(Panet, PanetEval)> {
    if cfg.obs_dim != demos.obs_dim || cfg.layout.dim != demos.action_dim {
        return Err(Error::shape("demos", format!("obs_dim {}, action_dim {}", cfg.obs_dim, cfg.layout.dim), format!("obs_dim {}, action_dim {}", demos.obs_dim, demos.action_dim)));
    }
    cfg.validate()?;
    let labels = labels(demos, &cfg, tcfg.event_window)?;
    let (held, train): (Vec<usize>, Vec<usize>) = (0..demos.n_episodes()).partition(|e| tcfg.holdout_every > 0 && e % tcfg.holdout_every == tcfg.holdout_every - 1);
    if train.is_empty() {
        return Err(Error::config("no training episodes left after the held-out split"));
    }
    let train_idx = demos.steps_of(&train);
    let c = cfg.n_classes();
    let mut counts = vec![0usize; c];
    for &(_, k) in &train_idx {
        counts[labels[k * cfg.horizon] as usize] += 1;
    }
    let class_weight: Vec<f32> = counts
        .iter()
        .map(|&n| if n == 0 || tcfg.class_weight_power == 0.0 { 1.0 } else { ((train_idx.len() as f64 / (c * n) as f64).powf(tcfg.class_weight_power)) as f32 })
        .collect();
    let vocab = Vocab::build(&demos.instructions);
    let obs_norm = fit_minmax(&demos.obs, demos.obs_dim, 1e-2);
    let params = SeededParams::new(opt.seed);
    let net = PanetNet::new(&cfg, &vocab, params.builder()).map_err(nn_err("PANet architecture"))?;
    let tokens: Vec<Vec<u32>> = demos.instructions.iter().map(|s| vocab.encode(s)).collect();
    let dev = Device::Cpu;
    let batch = |idx: &[(usize, usize)]| -> Result<(Tensor, Tensor, Tensor)> {
        let mut obs = Vec::new();
        let mut window = Vec::new();
        let mut ids = Vec::new();
        for &(e, k) in idx {
            window.clear();
            demos.obs_window(e, k, cfg.n_obs_steps, &mut window);
            normalize_into(&obs_norm, &window, &mut obs);
            ids.extend_from_slice(&tokens[e]);
        }
        let f = || -> candle_core::Result<_> {
            let ids = Tensor::from_vec(ids, (idx.len(), vocab.max_len), &dev)?;
            let bias = ids.eq(crate::nn::text::PAD)?.to_dtype(candle_core::DType::F32)?.affine(-1e9, 0.0)?;
            Ok((Tensor::from_vec(obs, (idx.len(), cfg.n_obs_steps * cfg.obs_dim), &dev)?, ids, bias))
        };
        f().map_err(nn_err("PANet batch"))
    };
    let loss = |_step: usize, rng: &mut Rng| -> Result<Tensor> {
        let picks: Vec<(usize, usize)> = draw_batch(rng, train_idx.len(), opt.batch_size).into_iter().map(|p| train_idx[p]).collect();
        let (obs, ids, bias) = batch(&picks)?;
        let y: Vec<u32> = picks.iter().flat_map(|&(_, k)| labels[k * cfg.horizon..(k + 1) * cfg.horizon].iter().map(|&l| l as u32)).collect();
        let w: Vec<f32> = y.iter().map(|&l| class_weight[l as usize]).collect();
        let f = || -> candle_core::Result<Tensor> {
            let n = y.len();
            let logp = candle_nn::ops::log_softmax(&net.forward(&obs, &ids, &bias)?.reshape((n, c))?, D::Minus1)?;
            let y = Tensor::from_vec(y, (n, 1), &dev)?;
            let w = Tensor::from_vec(w, n, &dev)?;
            let nll = logp.gather(&y, 1)?.squeeze(1)?.neg()?;
            (nll * &w)?.sum_all()? / w.sum_all()?.to_scalar::<f32>()? as f64
        };
        f().map_err(nn_err("PANet training step"))
    };
    let print = fingerprint(&(demos.hash(), &cfg, tcfg, opt, dtype));
    let fitted = fit(&params, opt, loss, progress, keeping.session(print, None))?;
    let (weights, losses, seconds) = (fitted.weights, fitted.losses, fitted.seconds);
    let meta = Meta {
        format: FORMAT.to_string(),
        version: FORMAT_VERSION,
        config: cfg,
        vocab,
        obs_norm,
        data_hash: demos.hash(),
        dtype,
        training: TrainReport {
            steps: opt.steps,
            batch_size: opt.batch_size,
            lr: opt.lr,
            seed: opt.seed,
            seconds,
            n_params: params.n_params(),
            n_episodes: demos.n_episodes(),
            n_samples: train_idx.len(),
            losses,
            eval: serde_json::Value::Null,
            gemm: crate::nn::gemm_wide::training_route(opt.wide_gemms).into(),
        },
        info: serde_json::Value::Null,
    };
    let mut panet = Panet::new(meta, weights)?;
    let eval = evaluate(&panet, demos, &labels, &held, &train, tcfg)?;
    panet.meta.training.eval = serde_json::to_value(&eval).map_err(|e| Error::Checkpoint(e.to_string()))?;
    Ok((panet, eval))
}

/// Argmax predictions at chunk position 0 for the given steps, in batches.
fn predict_labels(panet: &Panet, demos: &Demos, idx: &[(usize, usize)]) -> Result<Vec<usize>> {
    let cfg = panet.config();
    let (h, c) = (cfg.horizon, cfg.n_classes());
    let mut out = Vec::with_capacity(idx.len());
    for chunk in idx.chunks(512) {
        let mut obs = Vec::new();
        for &(e, k) in chunk {
            demos.obs_window(e, k, cfg.n_obs_steps, &mut obs);
        }
        let texts: Vec<&str> = chunk.iter().map(|&(e, _)| demos.instructions[e].as_str()).collect();
        let p = panet.predict(&obs, &texts)?;
        out.extend(p.chunks(h * c).map(|row| (0..c).max_by(|&a, &b| row[a].total_cmp(&row[b])).unwrap_or(0)));
    }
    Ok(out)
}

fn evaluate(panet: &Panet, demos: &Demos, labels: &[u8], held: &[usize], train: &[usize], tcfg: &PanetTrainConfig) -> Result<PanetEval> {
    let cfg = panet.config();
    let c = cfg.n_classes();
    let h = cfg.horizon;
    let accuracy_on = |idx: &[(usize, usize)]| -> Result<(Vec<usize>, f64)> {
        let pred = predict_labels(panet, demos, idx)?;
        let hits = idx.iter().zip(&pred).filter(|(&(_, k), &p)| labels[k * h] as usize == p).count();
        Ok((pred, hits as f64 / idx.len().max(1) as f64))
    };
    // Training accuracy on a fixed subsample keeps evaluation cheap.
    let train_idx: Vec<(usize, usize)> = demos.steps_of(train).into_iter().step_by(4).collect();
    let (_, train_accuracy) = accuracy_on(&train_idx)?;
    let held_idx = demos.steps_of(held);
    let (pred, accuracy) = accuracy_on(&held_idx)?;
    let mut confusion = vec![vec![0usize; c]; c];
    let mut ambiguous_errors = 0;
    for (&(_, k), &p) in held_idx.iter().zip(&pred) {
        let t = labels[k * h] as usize;
        confusion[t][p] += 1;
        let action = &demos.actions[k * demos.action_dim..(k + 1) * demos.action_dim];
        if t != p && ambiguous(cfg, tcfg.ambiguous_fraction, t, p, action) {
            ambiguous_errors += 1;
        }
    }
    let n = held_idx.len();
    let errors = n - (accuracy * n as f64).round() as usize;
    Ok(PanetEval {
        n,
        accuracy,
        confusion,
        class_names: cfg.taxonomy.class_names().iter().map(|s| s.to_string()).collect(),
        errors,
        ambiguous_errors,
        accuracy_ambiguity_forgiven: if n == 0 { 0.0 } else { (n - errors + ambiguous_errors) as f64 / n as f64 },
        train_accuracy,
    })
}

#[cfg(test)]
mod tests {
    use super::widen_events;

    #[test]
    fn event_windows_widen_without_overwriting_events() {
        // 3 = push, 1 = grasp, 2 = release.
        let mut l = vec![3, 3, 3, 1, 3, 3, 3, 3, 2, 3];
        widen_events(&mut l, &[1, 2], 0);
        assert_eq!(l, vec![3, 3, 3, 1, 3, 3, 3, 3, 2, 3]);
        widen_events(&mut l, &[1, 2], 2);
        assert_eq!(l, vec![3, 1, 1, 1, 1, 1, 2, 2, 2, 2]);
        // Adjacent events keep their own steps.
        let mut l = vec![0, 1, 2, 0];
        widen_events(&mut l, &[1, 2], 3);
        assert_eq!(l, vec![1, 1, 2, 2]);
    }
}
