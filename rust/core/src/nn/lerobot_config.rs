//! What a LeRobot `DiffusionPolicy` checkpoint folder (`from_pretrained` layout:
//! `config.json`, `model.safetensors`, `policy_preprocessor.json` /
//! `policy_postprocessor.json` and their normaliser state files) says, read without
//! torch: the architecture, the diffusers scheduler it was trained with (mapped onto the
//! core's DDPM / DDIM) and the normalisation of every feature.
//!
//! Anything the native path does not implement exactly is refused with
//! [`Error::Checkpoint`] naming the option, never approximated: image features (they
//! need LeRobot's ResNet encoder: use the policy server), schedulers other than DDPM /
//! DDIM, other prediction types or beta schedules, normalisation modes without an
//! affine form.

use crate::error::{Error, Result};
use crate::nn::lerobot_unet::{LeRobotUnetConfig, FINAL_GROUPS};
use crate::nn::params::load_weights;
use crate::sampling::schedule::{BetaSchedule, DiffusionConfig, PredictionType};
use crate::shape::Normalizer;
use serde::Deserialize;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;

pub const STATE: &str = "observation.state";
pub const ENV_STATE: &str = "observation.environment_state";
pub const ACTION: &str = "action";

/// Where to go with a checkpoint the native path cannot run.
const USE_SERVER: &str = "run it through the policy server instead (`run --policies NAME=lerobot-server:DIR`, or `serve --lerobot DIR` in .venv-policy)";

#[derive(Debug, Clone, Deserialize)]
struct Feature {
    #[serde(rename = "type")]
    kind: String,
    shape: Vec<usize>,
}

/// The fields of LeRobot's `DiffusionConfig` that decide sampling (the vision and
/// training fields are not read).
#[derive(Debug, Clone, Deserialize)]
struct RawConfig {
    #[serde(rename = "type")]
    kind: String,
    n_obs_steps: usize,
    horizon: usize,
    n_action_steps: usize,
    input_features: BTreeMap<String, Feature>,
    output_features: BTreeMap<String, Feature>,
    down_dims: Vec<usize>,
    kernel_size: usize,
    n_groups: usize,
    diffusion_step_embed_dim: usize,
    use_film_scale_modulation: bool,
    noise_scheduler_type: String,
    num_train_timesteps: usize,
    beta_schedule: String,
    beta_start: f64,
    beta_end: f64,
    prediction_type: String,
    clip_sample: bool,
    clip_sample_range: f64,
    num_inference_steps: Option<usize>,
}

/// The diffusers scheduler class LeRobot builds (`noise_scheduler_type`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SchedulerType {
    Ddpm,
    Ddim,
}

/// A checkpoint's config, checked against what the native path implements.
#[derive(Debug, Clone, PartialEq)]
pub struct LeRobotConfig {
    pub n_obs_steps: usize,
    pub horizon: usize,
    pub n_action_steps: usize,
    /// `observation.state` width.
    pub state_dim: usize,
    /// `observation.environment_state` width (0 without it).
    pub env_dim: usize,
    pub unet: LeRobotUnetConfig,
    pub scheduler: SchedulerType,
    /// The training schedule; `num_inference_steps` is the checkpoint's own.
    pub diffusion: DiffusionConfig,
}

fn read_json(path: &Path) -> Result<Value> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::Checkpoint(format!("cannot read {}: {e}", path.display())))?;
    serde_json::from_str(&text).map_err(|e| Error::Checkpoint(format!("{} is not valid JSON: {e}", path.display())))
}

fn vector(what: &str, f: &Feature) -> Result<usize> {
    match f.shape.as_slice() {
        [d] if *d > 0 => Ok(*d),
        s => Err(Error::Checkpoint(format!("{what} must be a non-empty vector feature, the checkpoint has shape {s:?}"))),
    }
}

impl LeRobotConfig {
    /// Reads and checks `<dir>/config.json`.
    pub fn load(dir: &Path) -> Result<Self> {
        let path = dir.join("config.json");
        let raw: RawConfig = serde_json::from_value(read_json(&path)?)
            .map_err(|e| Error::Checkpoint(format!("{}: not a LeRobot DiffusionPolicy config: {e}", path.display())))?;
        Self::from_raw(raw).map_err(|e| match e {
            Error::Checkpoint(m) => Error::Checkpoint(format!("{}: {m}", path.display())),
            other => other,
        })
    }

    fn from_raw(raw: RawConfig) -> Result<Self> {
        if raw.kind != "diffusion" {
            return Err(Error::Checkpoint(format!("type = {:?}: only LeRobot's DiffusionPolicy (\"diffusion\") runs natively; {USE_SERVER}", raw.kind)));
        }
        let images: Vec<&String> = raw.input_features.iter().filter(|(_, f)| f.kind == "VISUAL").map(|(k, _)| k).collect();
        if !images.is_empty() {
            return Err(Error::Checkpoint(format!("image features {images:?} need LeRobot's vision encoder, which the native path does not implement; {USE_SERVER}")));
        }
        for (name, f) in &raw.input_features {
            let known = (name == STATE && f.kind == "STATE") || (name == ENV_STATE && f.kind == "ENV");
            if !known {
                return Err(Error::Checkpoint(format!("input feature {name:?} of type {}: the native path feeds only {STATE} (STATE) and {ENV_STATE} (ENV); {USE_SERVER}", f.kind)));
            }
        }
        let state_dim = vector(STATE, raw.input_features.get(STATE).ok_or_else(|| Error::Checkpoint(format!("input_features lacks {STATE}")))?)?;
        let env_dim = raw.input_features.get(ENV_STATE).map(|f| vector(ENV_STATE, f)).transpose()?.unwrap_or(0);
        if raw.output_features.len() != 1 || !raw.output_features.contains_key(ACTION) {
            return Err(Error::Checkpoint(format!("output_features must be exactly {{{ACTION:?}}}, got {:?}", raw.output_features.keys().collect::<Vec<_>>())));
        }
        let action_dim = vector(ACTION, &raw.output_features[ACTION])?;
        let levels = raw.down_dims.len();
        if levels == 0 || raw.down_dims.contains(&0) {
            return Err(Error::Checkpoint(format!("down_dims = {:?}: need at least one positive width", raw.down_dims)));
        }
        let factor = 1usize << (levels - 1);
        if raw.horizon == 0 || raw.horizon % factor != 0 {
            return Err(Error::Checkpoint(format!("horizon = {} is not a positive multiple of the U-Net's downsampling factor {factor}", raw.horizon)));
        }
        if raw.n_obs_steps == 0 || raw.n_action_steps == 0 || raw.n_obs_steps - 1 + raw.n_action_steps > raw.horizon {
            return Err(Error::Checkpoint(format!(
                "n_obs_steps = {}, n_action_steps = {}: need both > 0 and n_obs_steps - 1 + n_action_steps <= horizon = {}",
                raw.n_obs_steps, raw.n_action_steps, raw.horizon
            )));
        }
        if raw.kernel_size % 2 == 0 {
            return Err(Error::Checkpoint(format!("kernel_size = {}: only odd kernels keep the chunk's length", raw.kernel_size)));
        }
        if let Some(d) = raw.down_dims.iter().find(|d| raw.n_groups == 0 || *d % raw.n_groups != 0) {
            return Err(Error::Checkpoint(format!("n_groups = {} does not divide the width {d} of down_dims", raw.n_groups)));
        }
        if raw.down_dims[0] % FINAL_GROUPS != 0 {
            return Err(Error::Checkpoint(format!("down_dims[0] = {} must be a multiple of {FINAL_GROUPS} (the GroupNorm of LeRobot's final_conv)", raw.down_dims[0])));
        }
        if raw.diffusion_step_embed_dim < 4 || raw.diffusion_step_embed_dim % 2 != 0 {
            return Err(Error::Checkpoint(format!("diffusion_step_embed_dim = {}: need an even width >= 4", raw.diffusion_step_embed_dim)));
        }
        let scheduler = match raw.noise_scheduler_type.as_str() {
            "DDPM" => SchedulerType::Ddpm,
            "DDIM" => SchedulerType::Ddim,
            other => return Err(Error::Checkpoint(format!("noise_scheduler_type = {other:?}: the core implements DDPM and DDIM"))),
        };
        let option = |name: &str, e: Error| Error::Checkpoint(format!("{name}: {e}"));
        let beta_schedule = BetaSchedule::parse(&raw.beta_schedule).map_err(|e| option("beta_schedule", e))?;
        let prediction_type = PredictionType::parse(&raw.prediction_type).map_err(|e| option("prediction_type", e))?;
        let steps = raw.num_inference_steps.unwrap_or(raw.num_train_timesteps);
        let diffusion = DiffusionConfig {
            num_train_timesteps: raw.num_train_timesteps,
            beta_schedule,
            beta_start: raw.beta_start,
            beta_end: raw.beta_end,
            prediction_type,
            clip_sample: raw.clip_sample,
            clip_sample_range: raw.clip_sample_range,
            num_inference_steps: steps,
        };
        let unet = LeRobotUnetConfig {
            action_dim,
            global_cond_dim: raw.n_obs_steps * (state_dim + env_dim),
            down_dims: raw.down_dims,
            kernel_size: raw.kernel_size,
            n_groups: raw.n_groups,
            diffusion_step_embed_dim: raw.diffusion_step_embed_dim,
            use_film_scale_modulation: raw.use_film_scale_modulation,
        };
        Ok(LeRobotConfig { n_obs_steps: raw.n_obs_steps, horizon: raw.horizon, n_action_steps: raw.n_action_steps, state_dim, env_dim, unet, scheduler, diffusion })
    }
}

/// One normaliser step of a processor pipeline: its modes and its statistics.
struct NormalizerStep {
    eps: f64,
    /// feature -> its type (STATE, ENV, ACTION), from the step's `features`.
    types: BTreeMap<String, String>,
    /// type -> mode (MEAN_STD, MIN_MAX, QUANTILES, QUANTILE10, IDENTITY).
    modes: BTreeMap<String, String>,
    /// "<feature>.<stat>" -> values.
    stats: BTreeMap<String, Vec<f64>>,
}

impl NormalizerStep {
    /// The step `registry` of `<dir>/<pipeline>.json`, with its state file.
    fn load(dir: &Path, pipeline: &str, registry: &str) -> Result<Self> {
        let path = dir.join(format!("{pipeline}.json"));
        let json = read_json(&path)?;
        let bad = |what: &str| Error::Checkpoint(format!("{}: {what}", path.display()));
        let steps = json.get("steps").and_then(Value::as_array).ok_or_else(|| bad("no \"steps\" list"))?;
        let found: Vec<&Value> = steps.iter().filter(|s| s.get("registry_name").and_then(Value::as_str) == Some(registry)).collect();
        let step = match found.as_slice() {
            [s] => *s,
            _ => return Err(bad(&format!("expected one {registry} step, found {}", found.len()))),
        };
        let cfg = step.get("config").ok_or_else(|| bad(&format!("{registry} has no config")))?;
        let eps = cfg.get("eps").and_then(Value::as_f64).ok_or_else(|| bad(&format!("{registry}.eps is missing")))?;
        let types = cfg
            .get("features")
            .and_then(Value::as_object)
            .ok_or_else(|| bad(&format!("{registry}.features is missing")))?
            .iter()
            .map(|(k, v)| Ok((k.clone(), v.get("type").and_then(Value::as_str).ok_or_else(|| bad(&format!("feature {k} has no type")))?.to_string())))
            .collect::<Result<_>>()?;
        let modes = cfg
            .get("norm_map")
            .and_then(Value::as_object)
            .ok_or_else(|| bad(&format!("{registry}.norm_map is missing")))?
            .iter()
            .map(|(k, v)| Ok((k.clone(), v.as_str().ok_or_else(|| bad(&format!("norm_map.{k} is not a string")))?.to_string())))
            .collect::<Result<_>>()?;
        let file = step.get("state_file").and_then(Value::as_str).ok_or_else(|| bad(&format!("{registry} has no state_file")))?;
        let stats = load_weights(&dir.join(file))?
            .into_iter()
            .map(|(k, t)| {
                let v = t.flatten_all().and_then(|t| t.to_vec1::<f32>()).map_err(|e| Error::Checkpoint(format!("{file}: {k}: {e}")))?;
                Ok((k, v.into_iter().map(f64::from).collect()))
            })
            .collect::<Result<_>>()?;
        Ok(NormalizerStep { eps, types, modes, stats })
    }

    fn stat(&self, feature: &str, name: &str, dim: usize) -> Result<&[f64]> {
        let key = format!("{feature}.{name}");
        match self.stats.get(&key) {
            Some(v) if v.len() == dim => Ok(v),
            Some(v) => Err(Error::Checkpoint(format!("normaliser statistic {key} has {} values, the feature {dim}", v.len()))),
            None => Err(Error::Checkpoint(format!("normaliser statistic {key} is missing"))),
        }
    }

    /// physical = normalised * scale + offset for `feature` (`dim` values), as LeRobot's
    /// (un)normaliser computes it. `inverse` is the unnormaliser's form: MEAN_STD maps
    /// back with std alone, forward divides by std + eps (LeRobot's asymmetry).
    fn affine(&self, feature: &str, dim: usize, inverse: bool) -> Result<Normalizer> {
        let kind = self.types.get(feature).ok_or_else(|| Error::Checkpoint(format!("the normaliser does not list the feature {feature}")))?;
        let mode = self.modes.get(kind).map(String::as_str).unwrap_or("IDENTITY");
        let (scale, offset) = match mode {
            "IDENTITY" => (vec![1.0; dim], vec![0.0; dim]),
            "MEAN_STD" => {
                let (mean, std) = (self.stat(feature, "mean", dim)?, self.stat(feature, "std", dim)?);
                let scale = std.iter().map(|s| if inverse { *s } else { s + self.eps }).collect();
                (scale, mean.to_vec())
            }
            "MIN_MAX" | "QUANTILES" | "QUANTILE10" => {
                let (lo, hi) = match mode {
                    "MIN_MAX" => ("min", "max"),
                    "QUANTILES" => ("q01", "q99"),
                    _ => ("q10", "q90"),
                };
                let (lo, hi) = (self.stat(feature, lo, dim)?, self.stat(feature, hi, dim)?);
                let denom: Vec<f64> = lo.iter().zip(hi).map(|(l, h)| if h - l == 0.0 { self.eps } else { h - l }).collect();
                (denom.iter().map(|d| d / 2.0).collect(), lo.iter().zip(&denom).map(|(l, d)| l + d / 2.0).collect())
            }
            other => return Err(Error::Checkpoint(format!("normalisation mode {other} of {kind} features has no affine form the native path implements"))),
        };
        Normalizer::new(scale, offset).map_err(|e| Error::Checkpoint(format!("{feature} ({mode}): {e}")))
    }
}

/// The affine maps of a checkpoint: each input feature's normaliser (normalised =
/// (physical - offset) / scale) and the action's unnormaliser.
#[derive(Debug, Clone, PartialEq)]
pub struct LeRobotNormalizers {
    pub state: Normalizer,
    pub env: Option<Normalizer>,
    pub action: Normalizer,
}

impl LeRobotNormalizers {
    pub fn load(dir: &Path, cfg: &LeRobotConfig) -> Result<Self> {
        let pre = NormalizerStep::load(dir, "policy_preprocessor", "normalizer_processor")?;
        let post = NormalizerStep::load(dir, "policy_postprocessor", "unnormalizer_processor")?;
        Ok(LeRobotNormalizers {
            state: pre.affine(STATE, cfg.state_dim, false)?,
            env: if cfg.env_dim > 0 { Some(pre.affine(ENV_STATE, cfg.env_dim, false)?) } else { None },
            action: post.affine(ACTION, cfg.unet.action_dim, true)?,
        })
    }
}
