//! The resumable state of a training run: after step `step`, the weights, AdamW's two
//! moments, the EMA, the random generator and the loss log, in one safetensors file
//! (f32 tensors `theta.<name>`, `m.<name>`, `v.<name>`, `ema.<name>` and the JSON
//! header as a `u8` tensor `state`), so that one rename makes a save atomic: a run
//! killed at any moment leaves the previous state or the new one, never half of each.
//!
//! A state records the fingerprint of the run that wrote it (data hash, network and
//! optimizer configs): a state of another run is refused rather than resumed, because
//! it would silently give another network.

use crate::error::{Error, Result};
use crate::nn::checkpoint::LossPoint;
use candle_core::{DType, Device, Tensor};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// The JSON part of a state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StateHeader {
    pub fingerprint: String,
    /// Optimizer steps done.
    pub step: usize,
    /// xoshiro256++ words and the spare Gaussian (as f64 bits) of the batch generator.
    pub rng: [u64; 4],
    pub rng_spare: Option<u64>,
    /// The loss log as (step, f64 bits) and the open logging window (sum of its losses as
    /// f64 bits, count): bits, because JSON text need not round-trip a float exactly.
    pub log: Vec<(usize, u64)>,
    pub window_sum: u64,
    pub window_n: usize,
    /// Wall time of all earlier sessions of this run.
    pub seconds: f64,
}

/// Per parameter (in the optimizer's name order): weights, first and second moment, EMA.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamState {
    pub name: String,
    pub shape: Vec<usize>,
    pub theta: Vec<f32>,
    pub m: Vec<f32>,
    pub v: Vec<f32>,
    pub ema: Vec<f32>,
}

impl StateHeader {
    pub fn losses(&self) -> Vec<LossPoint> {
        self.log.iter().map(|&(step, bits)| LossPoint { step, loss: f64::from_bits(bits) }).collect()
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct TrainState {
    pub header: StateHeader,
    pub params: Vec<ParamState>,
}

fn err(path: &Path, what: impl std::fmt::Display) -> Error {
    Error::Checkpoint(format!("training state {}: {what}", path.display()))
}

fn tmp_path(path: &Path) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(".tmp");
    PathBuf::from(s)
}

impl TrainState {
    /// Writes the state to a temporary file, then renames it over `path`.
    pub fn save(&self, path: &Path) -> Result<()> {
        let header = serde_json::to_vec(&self.header).map_err(|e| err(path, e))?;
        let dev = Device::Cpu;
        let mut tensors: HashMap<String, Tensor> = HashMap::new();
        let n = header.len();
        tensors.insert("state".into(), Tensor::from_vec(header, n, &dev).map_err(|e| err(path, e))?);
        for p in &self.params {
            for (prefix, data) in [("theta", &p.theta), ("m", &p.m), ("v", &p.v), ("ema", &p.ema)] {
                let t = Tensor::from_slice(data, p.shape.as_slice(), &dev).map_err(|e| err(path, e))?;
                tensors.insert(format!("{prefix}.{}", p.name), t);
            }
        }
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| err(path, e))?;
        }
        let tmp = tmp_path(path);
        candle_core::safetensors::save(&tensors, &tmp).map_err(|e| err(path, e))?;
        std::fs::rename(&tmp, path).map_err(|e| err(path, e))
    }

    /// Reads a state; `names` are the run's parameters in order (a state with other
    /// parameters, or another fingerprint, is an error naming the difference).
    pub fn load(path: &Path, fingerprint: &str, names: &[(String, Vec<usize>)]) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|e| err(path, e))?;
        let mut raw = candle_core::safetensors::load_buffer(&bytes, &Device::Cpu).map_err(|e| err(path, format!("not a valid safetensors file: {e}")))?;
        let head = raw.remove("state").ok_or_else(|| err(path, "no state header"))?;
        let head = head.to_dtype(DType::U8).and_then(|t| t.to_vec1::<u8>()).map_err(|e| err(path, e))?;
        let header: StateHeader = serde_json::from_slice(&head).map_err(|e| err(path, format!("bad header: {e}")))?;
        if header.fingerprint != fingerprint {
            return Err(err(path, format!("written by another training run (fingerprint {}, this run {fingerprint}); delete it to start afresh", header.fingerprint)));
        }
        let mut take = |key: String, shape: &[usize]| -> Result<Vec<f32>> {
            let t = raw.remove(&key).ok_or_else(|| err(path, format!("lacks {key}")))?;
            if t.dims() != shape {
                return Err(err(path, format!("{key} has shape {:?}, the network {shape:?}", t.dims())));
            }
            t.flatten_all().and_then(|t| t.to_vec1::<f32>()).map_err(|e| err(path, e))
        };
        let mut params = Vec::with_capacity(names.len());
        for (name, shape) in names {
            params.push(ParamState {
                name: name.clone(),
                shape: shape.clone(),
                theta: take(format!("theta.{name}"), shape)?,
                m: take(format!("m.{name}"), shape)?,
                v: take(format!("v.{name}"), shape)?,
                ema: take(format!("ema.{name}"), shape)?,
            });
        }
        if let Some(extra) = raw.keys().next() {
            return Err(err(path, format!("holds {extra}, which this network does not have")));
        }
        Ok(TrainState { header, params })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state() -> TrainState {
        TrainState {
            header: StateHeader { fingerprint: "f".into(), step: 3, rng: [1, 2, 3, 4], rng_spare: Some(0.5f64.to_bits()), log: vec![(2, 0.1f64.to_bits())], window_sum: 0.3f64.to_bits(), window_n: 1, seconds: 1.5 },
            params: vec![ParamState { name: "a.w".into(), shape: vec![2, 1], theta: vec![1.0, -2.0], m: vec![0.1, 0.2], v: vec![0.3, 0.4], ema: vec![0.9, f32::MIN_POSITIVE] }],
        }
    }

    #[test]
    fn a_state_round_trips_bit_for_bit_and_refuses_another_run() {
        let dir = std::env::temp_dir().join(format!("prigo-state-{}", std::process::id()));
        let path = dir.join("s.safetensors");
        let s = state();
        s.save(&path).unwrap();
        let names = vec![("a.w".to_string(), vec![2, 1])];
        assert_eq!(TrainState::load(&path, "f", &names).unwrap(), s);
        let e = TrainState::load(&path, "g", &names).unwrap_err().to_string();
        assert!(e.contains("another training run"), "{e}");
        let e = TrainState::load(&path, "f", &[("b".to_string(), vec![2, 1])]).unwrap_err().to_string();
        assert!(e.contains("lacks theta.b"), "{e}");
        std::fs::write(&path, b"garbage").unwrap();
        assert!(TrainState::load(&path, "f", &names).is_err());
        std::fs::remove_dir_all(dir).ok();
    }
}
