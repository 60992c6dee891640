//! Checkpoint files: `<stem>.safetensors` (weights, f16 or f32) next to `<stem>.json`
//! (format, architecture, vocabulary, normalizers, data hash, training report).
//! Every way a checkpoint can be bad (missing, truncated, corrupt JSON, another format
//! or architecture) is an [`Error::Checkpoint`].

use crate::error::{Error, Result};
use crate::nn::params::{check_names, frozen_builder, load_weights, nn_err, save_weights, SeededParams, WeightDtype, Weights};
use crate::nn::text::Vocab;
use crate::shape::Normalizer;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use candle_nn::VarBuilder;
use std::path::{Path, PathBuf};

pub const FORMAT_VERSION: u32 = 1;

/// One logged point of a training run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LossPoint {
    pub step: usize,
    pub loss: f64,
}

/// What a training run did; stored with the weights and reported by `build-reference`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct TrainReport {
    pub steps: usize,
    pub batch_size: usize,
    pub lr: f64,
    pub seed: u64,
    pub seconds: f64,
    pub n_params: usize,
    pub n_episodes: usize,
    pub n_samples: usize,
    /// Mean training loss over each logging window.
    pub losses: Vec<LossPoint>,
    /// Held-out metrics (PANet: accuracy, confusion, ...); free-form.
    #[serde(default)]
    pub eval: serde_json::Value,
    /// The kernels the training steps' GEMMs ran on: "avx512" ([`crate::nn::gemm_wide`]) or
    /// "gemm" (gemm's own, as every checkpoint trained before 2026-12-22 was): the two round
    /// differently, so a retraining matches a checkpoint bit for bit only on its route.
    #[serde(default = "gemm_route_before")]
    pub gemm: String,
}

fn gemm_route_before() -> String {
    "gemm".into()
}

/// The JSON half of a checkpoint; `C` is the network's config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Meta<C> {
    /// "prigo-policy" or "prigo-panet".
    pub format: String,
    pub version: u32,
    pub config: C,
    pub vocab: Vocab,
    pub obs_norm: Normalizer,
    pub data_hash: String,
    pub dtype: WeightDtype,
    pub training: TrainReport,
    /// Free-form provenance (suite, tasks, demo files).
    #[serde(default)]
    pub info: serde_json::Value,
}

/// A network whose checkpoint is a [`Meta`] of its config plus named weights: the
/// reference policies and PANet, loaded, checked and saved the same way.
pub trait Architecture: Sized {
    type Config: Serialize + DeserializeOwned;
    /// The checkpoint's format tag ([`Meta::format`]).
    const FORMAT: &'static str;
    /// What error messages call it.
    const NAME: &'static str;
    fn validate(config: &Self::Config) -> Result<()>;
    fn build(config: &Self::Config, vocab: &Vocab, vb: VarBuilder) -> candle_core::Result<Self>;
}

/// A loaded (or freshly trained) network with frozen weights and its metadata.
pub struct Checkpointed<A: Architecture> {
    pub meta: Meta<A::Config>,
    pub weights: Weights,
    pub(crate) net: A,
}

impl<A: Architecture> Checkpointed<A> {
    /// The network of `weights`, after checking that they are exactly the parameters the
    /// config's architecture has (names and shapes, from a fresh seeded build).
    pub fn new(meta: Meta<A::Config>, weights: Weights) -> Result<Self> {
        A::validate(&meta.config)?;
        let fresh = SeededParams::new(0);
        A::build(&meta.config, &meta.vocab, fresh.builder()).map_err(nn_err(&format!("{} architecture", A::NAME)))?;
        check_names(&weights, &fresh, A::NAME)?;
        let net = A::build(&meta.config, &meta.vocab, frozen_builder(&weights)).map_err(nn_err(&format!("{} weights", A::NAME)))?;
        Ok(Checkpointed { meta, weights, net })
    }

    pub fn load(path: &Path) -> Result<Self> {
        let (meta, weights) = load(path, A::FORMAT)?;
        Self::new(meta, weights)
    }

    pub fn save(&self, path: &Path) -> Result<()> {
        save(path, &self.meta, &self.weights)
    }

    pub fn config(&self) -> &A::Config {
        &self.meta.config
    }
}

/// `<stem>.json` and `<stem>.safetensors` for a path given with either extension or none.
pub fn paths(path: &Path) -> (PathBuf, PathBuf) {
    let stem = match path.extension().and_then(|e| e.to_str()) {
        Some("json") | Some("safetensors") => path.with_extension(""),
        _ => path.to_path_buf(),
    };
    let with = |ext: &str| {
        let mut s = stem.clone().into_os_string();
        s.push(ext);
        PathBuf::from(s)
    };
    (with(".json"), with(".safetensors"))
}

pub fn save<C: Serialize>(path: &Path, meta: &Meta<C>, weights: &Weights) -> Result<()> {
    let (json, st) = paths(path);
    if let Some(dir) = json.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| Error::Checkpoint(format!("cannot create {}: {e}", dir.display())))?;
    }
    save_weights(weights, meta.dtype, &st)?;
    let text = serde_json::to_string_pretty(meta).map_err(|e| Error::Checkpoint(format!("cannot encode checkpoint metadata: {e}")))?;
    std::fs::write(&json, text + "\n").map_err(|e| Error::Checkpoint(format!("cannot write {}: {e}", json.display())))
}

/// Reads both files; `format` must match the JSON's.
pub fn load<C: DeserializeOwned>(path: &Path, format: &str) -> Result<(Meta<C>, Weights)> {
    let (json, st) = paths(path);
    let text = std::fs::read_to_string(&json).map_err(|e| Error::Checkpoint(format!("cannot read {}: {e}", json.display())))?;
    let head: serde_json::Value = serde_json::from_str(&text).map_err(|e| Error::Checkpoint(format!("{} is not valid JSON: {e}", json.display())))?;
    let got = head.get("format").and_then(|f| f.as_str()).unwrap_or("<none>");
    if got != format {
        return Err(Error::Checkpoint(format!("{} holds a {got:?} checkpoint, expected {format:?}", json.display())));
    }
    let version = head.get("version").and_then(|v| v.as_u64()).unwrap_or(0);
    if version != FORMAT_VERSION as u64 {
        return Err(Error::Checkpoint(format!("{} has format version {version}, this build reads {FORMAT_VERSION}", json.display())));
    }
    let meta: Meta<C> = serde_json::from_value(head).map_err(|e| Error::Checkpoint(format!("{}: bad checkpoint metadata: {e}", json.display())))?;
    Ok((meta, load_weights(&st)?))
}
