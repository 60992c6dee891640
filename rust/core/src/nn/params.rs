//! Seeded parameter creation and (de)serialisation of named weights.
//!
//! candle's `VarMap` draws initial weights from the thread RNG, which cannot be seeded
//! on the CPU; [`SeededParams`] is a `VarBuilder` backend that draws each tensor from
//! the core's [`Rng`] seeded by (seed, name), so a training run is reproducible and
//! independent of the order in which layers are built.

use crate::error::{Error, Result};
use crate::rng::Rng;
use candle_core::{DType, Device, Shape, Tensor, Var};
use candle_nn::init::NormalOrUniform;
use candle_nn::var_builder::SimpleBackend;
use candle_nn::{Init, VarBuilder};
use std::collections::{BTreeMap, HashMap};
use std::path::Path;
use std::sync::{Arc, Mutex};

/// Turns a candle error into a core error with context (a candle error in a forward or
/// backward pass is a bug or a shape mismatch of the checkpoint, never user input).
pub(crate) fn nn_err(what: &str) -> impl Fn(candle_core::Error) -> Error + '_ {
    move |e| Error::Checkpoint(format!("{what}: {e}"))
}

/// The trainable parameters of one network, by name, created on first request.
#[derive(Clone)]
pub struct SeededParams {
    seed: u64,
    vars: Arc<Mutex<BTreeMap<String, Var>>>,
}

impl SeededParams {
    pub fn new(seed: u64) -> Self {
        SeededParams {
            seed,
            vars: Arc::new(Mutex::new(BTreeMap::new())),
        }
    }

    /// A builder whose `get`s create (or return) the parameters of this store.
    pub fn builder(&self) -> VarBuilder<'static> {
        VarBuilder::from_backend(Box::new(self.clone()), DType::F32, Device::Cpu)
    }

    /// All parameters in name order (the optimizer's and EMA's order).
    pub fn vars(&self) -> Vec<(String, Var)> {
        self.vars.lock().expect("params lock").iter().map(|(k, v)| (k.clone(), v.clone())).collect()
    }

    pub fn n_params(&self) -> usize {
        self.vars().iter().map(|(_, v)| v.elem_count()).sum()
    }

    fn draw(&self, shape: &Shape, name: &str, init: Init) -> Vec<f32> {
        // FNV-1a of the name, mixed with the seed: one independent stream per tensor.
        let h = name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3));
        let mut rng = Rng::new(self.seed ^ h);
        let n = shape.elem_count();
        let uniform = |rng: &mut Rng, lo: f64, hi: f64| (0..n).map(|_| (lo + (hi - lo) * rng.uniform()) as f32).collect();
        match init {
            Init::Const(c) => vec![c as f32; n],
            Init::Uniform { lo, up } => uniform(&mut rng, lo, up),
            Init::Randn { mean, stdev } => (0..n).map(|_| (mean + stdev * rng.normal()) as f32).collect(),
            Init::Kaiming { dist, fan, non_linearity } => {
                let fan = fan.for_shape(shape);
                let std = non_linearity.gain() / (fan.max(1) as f64).sqrt();
                match dist {
                    NormalOrUniform::Uniform => uniform(&mut rng, -(3f64.sqrt()) * std, 3f64.sqrt() * std),
                    NormalOrUniform::Normal => (0..n).map(|_| (std * rng.normal()) as f32).collect(),
                }
            }
        }
    }
}

impl SimpleBackend for SeededParams {
    fn get(&self, s: Shape, name: &str, h: Init, dtype: DType, dev: &Device) -> candle_core::Result<Tensor> {
        let mut vars = self.vars.lock().expect("params lock");
        if let Some(v) = vars.get(name) {
            if v.shape() != &s {
                candle_core::bail!("parameter {name} requested with shape {s:?}, exists with {:?}", v.shape());
            }
            return Ok(v.as_tensor().clone());
        }
        let t = Tensor::from_vec(self.draw(&s, name, h), s, dev)?.to_dtype(dtype)?;
        let var = Var::from_tensor(&t)?;
        let out = var.as_tensor().clone();
        vars.insert(name.to_string(), var);
        Ok(out)
    }

    fn get_unchecked(&self, name: &str, _dtype: DType, _dev: &Device) -> candle_core::Result<Tensor> {
        candle_core::bail!("parameter {name} has no shape hint")
    }

    fn contains_tensor(&self, name: &str) -> bool {
        self.vars.lock().expect("params lock").contains_key(name)
    }
}

/// Storage precision of a checkpoint's weights.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WeightDtype {
    F32,
    F16,
}

impl WeightDtype {
    fn candle(self) -> DType {
        match self {
            WeightDtype::F32 => DType::F32,
            WeightDtype::F16 => DType::F16,
        }
    }
}

/// Named f32 weights: what a trained network is, independent of candle's `Var`s.
pub type Weights = HashMap<String, Tensor>;

/// A builder that reads `weights` (f32) and fails on a missing name or a shape mismatch.
pub fn frozen_builder(weights: &Weights) -> VarBuilder<'static> {
    VarBuilder::from_tensors(weights.clone(), DType::F32, &Device::Cpu)
}

pub fn save_weights(weights: &Weights, dtype: WeightDtype, path: &Path) -> Result<()> {
    let cast: Result<HashMap<String, Tensor>> = weights
        .iter()
        .map(|(k, t)| Ok((k.clone(), t.to_dtype(dtype.candle()).map_err(nn_err("casting weights"))?)))
        .collect();
    candle_core::safetensors::save(&cast?, path).map_err(|e| Error::Checkpoint(format!("cannot write {}: {e}", path.display())))
}

/// Loads safetensors weights as f32; every failure (missing file, truncated or corrupt
/// data) is a [`Error::Checkpoint`].
pub fn load_weights(path: &Path) -> Result<Weights> {
    let bytes = std::fs::read(path).map_err(|e| Error::Checkpoint(format!("cannot read {}: {e}", path.display())))?;
    let raw = candle_core::safetensors::load_buffer(&bytes, &Device::Cpu)
        .map_err(|e| Error::Checkpoint(format!("{} is not a valid safetensors file: {e}", path.display())))?;
    raw.into_iter()
        .map(|(k, t)| {
            let t = t.to_dtype(DType::F32).map_err(nn_err("casting weights"))?;
            Ok((k, t))
        })
        .collect()
}

/// Checks that `weights` holds exactly the parameter names of a freshly built network
/// (shapes are checked by the builder itself).
pub fn check_names(weights: &Weights, expected: &SeededParams, what: &str) -> Result<()> {
    let want: Vec<String> = expected.vars().into_iter().map(|(k, _)| k).collect();
    let mut extra: Vec<&String> = weights.keys().filter(|k| !want.contains(k)).collect();
    extra.sort();
    let missing: Vec<&String> = want.iter().filter(|k| !weights.contains_key(*k)).collect();
    if !extra.is_empty() || !missing.is_empty() {
        return Err(Error::Checkpoint(format!(
            "{what}: weights do not match the configured architecture (missing {missing:?}, unexpected {extra:?})"
        )));
    }
    Ok(())
}
