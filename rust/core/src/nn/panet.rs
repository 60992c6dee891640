//! PANet, the primitive classifier of PriGo, at CPU size: a text encoder over the
//! instruction tokens, a state encoder that turns the observation history into a few
//! tokens, a small Q-Former (learned queries that self-attend and cross-attend to the
//! text and state tokens, after BLIP-2) and the paper's head MLP -> ReLU -> MLP -> ReLU
//! -> MLP. It outputs one primitive distribution per chunk position (H x C).

use crate::error::{Error, Result};
use crate::labels::layout::ActionLayout;
use crate::labels::primitive::{Taxonomy, Thresholds};
use crate::nn::checkpoint::{Architecture, Checkpointed};
use crate::nn::data::normalize_into;
use crate::nn::fused_attention::inference_for;
use crate::nn::layers::{Attention, FeedForward, LayerNorm, Linear};
use crate::nn::params::nn_err;
use crate::nn::text::{TokenEmbedding, Vocab};
use candle_core::{Device, Tensor, D};
use candle_nn::{Module, VarBuilder};
use serde::{Deserialize, Serialize};

pub const FORMAT: &str = "prigo-panet";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PanetConfig {
    pub obs_dim: usize,
    pub n_obs_steps: usize,
    /// Chunk positions predicted (H = 1 is the paper's single prediction).
    pub horizon: usize,
    pub taxonomy: Taxonomy,
    /// Eq. 2 as used for the training labels.
    pub thresholds: Thresholds,
    pub layout: ActionLayout,
    pub width: usize,
    pub heads: usize,
    pub text_layers: usize,
    pub state_tokens: usize,
    pub queries: usize,
    pub qformer_layers: usize,
    /// Width of the head's middle layer (the paper: 256).
    pub head_hidden: usize,
}

impl PanetConfig {
    pub fn new(obs_dim: usize, taxonomy: Taxonomy, thresholds: Thresholds) -> Self {
        PanetConfig {
            obs_dim,
            n_obs_steps: 2,
            horizon: 1,
            taxonomy,
            thresholds,
            layout: ActionLayout::default(),
            width: 64,
            heads: 4,
            text_layers: 1,
            state_tokens: 4,
            queries: 8,
            qformer_layers: 2,
            head_hidden: 256,
        }
    }

    pub fn n_classes(&self) -> usize {
        self.taxonomy.n_classes()
    }

    pub fn validate(&self) -> Result<()> {
        self.layout.validate()?;
        if self.horizon == 0 || self.n_obs_steps == 0 || self.queries == 0 || self.state_tokens == 0 {
            return Err(Error::config("PANet horizon, n_obs_steps, queries and state_tokens must be > 0"));
        }
        if self.heads == 0 || self.width % self.heads != 0 {
            return Err(Error::config(format!("PANet width {} must be a multiple of heads {}", self.width, self.heads)));
        }
        Ok(())
    }
}

/// Pre-norm transformer block over the text tokens.
#[derive(Debug, Clone)]
struct TextBlock {
    norm1: LayerNorm,
    attn: Attention,
    norm2: LayerNorm,
    ff: FeedForward,
}

impl TextBlock {
    fn new(d: usize, heads: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        Ok(TextBlock {
            norm1: LayerNorm::new(d, vb.pp("norm1"))?,
            attn: Attention::new(d, heads, vb.pp("attn"))?,
            norm2: LayerNorm::new(d, vb.pp("norm2"))?,
            ff: FeedForward::new(d, 4 * d, vb.pp("ff"))?,
        })
    }

    fn forward(&self, x: &Tensor, bias: &Tensor) -> candle_core::Result<Tensor> {
        let h = self.norm1.forward(x)?;
        let x = (x + self.attn.forward(&h, &h, Some(bias))?)?;
        &x + self.ff.forward(&self.norm2.forward(&x)?)?
    }
}

/// One Q-Former layer: query self-attention, cross-attention to the context, FFN.
#[derive(Debug, Clone)]
struct QFormerLayer {
    self_block: TextBlock,
    norm_q: LayerNorm,
    norm_ctx: LayerNorm,
    cross: Attention,
}

impl QFormerLayer {
    fn new(d: usize, heads: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        Ok(QFormerLayer {
            self_block: TextBlock::new(d, heads, vb.pp("self"))?,
            norm_q: LayerNorm::new(d, vb.pp("norm_q"))?,
            norm_ctx: LayerNorm::new(d, vb.pp("norm_ctx"))?,
            cross: Attention::new(d, heads, vb.pp("cross"))?,
        })
    }

    fn forward(&self, q: &Tensor, query_bias: &Tensor, ctx: &Tensor, ctx_bias: &Tensor) -> candle_core::Result<Tensor> {
        // Self-attention + FFN of the shared block around the cross-attention.
        let TextBlock { norm1, attn, norm2, ff } = &self.self_block;
        let h = norm1.forward(q)?;
        let q = (q + attn.forward(&h, &h, Some(query_bias))?)?;
        let q = (&q + self.cross.forward(&self.norm_q.forward(&q)?, &self.norm_ctx.forward(ctx)?, Some(ctx_bias))?)?;
        &q + ff.forward(&norm2.forward(&q)?)?
    }
}

/// The candle module; `forward` returns logits (B, H, C).
#[derive(Debug, Clone)]
pub struct PanetNet {
    cfg: PanetConfig,
    tokens: TokenEmbedding,
    text: Vec<TextBlock>,
    state_in: Linear,
    state_out: Linear,
    queries: Tensor,
    layers: Vec<QFormerLayer>,
    head: [Linear; 3],
    /// Text encodings by token ids, at inference ([`TextCache`]).
    text_cache: TextCache,
}

/// The text encoder's output per batch of token ids, kept while the weights are frozen:
/// an episode asks PANet about one instruction at every chunk, and the instruction's
/// encoding (a fifth of a prediction's FLOPs) does not depend on the observation. The
/// same ids give the same tensor the encoder would compute again, so predictions are
/// bit-identical with and without it. Bounded: cleared when it holds [`Self::CAPACITY`].
#[derive(Debug, Clone, Default)]
struct TextCache(std::sync::Arc<std::sync::Mutex<std::collections::HashMap<Vec<u32>, Tensor>>>);

impl TextCache {
    const CAPACITY: usize = 1024;

    fn get_or(&self, ids: &Tensor, encode: impl FnOnce() -> candle_core::Result<Tensor>) -> candle_core::Result<Tensor> {
        let key: Vec<u32> = ids.flatten_all()?.to_vec1()?;
        if let Some(t) = self.0.lock().ok().and_then(|m| m.get(&key).cloned()) {
            return Ok(t);
        }
        let t = encode()?;
        if let Ok(mut m) = self.0.lock() {
            if m.len() >= Self::CAPACITY {
                m.clear();
            }
            m.insert(key, t.clone());
        }
        Ok(t)
    }
}

impl PanetNet {
    pub fn new(cfg: &PanetConfig, vocab: &Vocab, vb: VarBuilder) -> candle_core::Result<Self> {
        let d = cfg.width;
        let state_in_dim = cfg.n_obs_steps * cfg.obs_dim;
        Ok(PanetNet {
            cfg: cfg.clone(),
            tokens: TokenEmbedding::new(vocab, d, vb.pp("text.embed"))?,
            text: (0..cfg.text_layers).map(|i| TextBlock::new(d, cfg.heads, vb.pp(format!("text.{i}")))).collect::<candle_core::Result<_>>()?,
            state_in: Linear::new(state_in_dim, d, vb.pp("state.0"))?,
            state_out: Linear::new(d, cfg.state_tokens * d, vb.pp("state.1"))?,
            queries: vb.get_with_hints((cfg.queries, d), "queries", candle_nn::Init::Randn { mean: 0.0, stdev: 0.02 })?,
            layers: (0..cfg.qformer_layers).map(|i| QFormerLayer::new(d, cfg.heads, vb.pp(format!("qformer.{i}")))).collect::<candle_core::Result<_>>()?,
            // Head input: pooled queries next to the pooled state tokens (the paper
            // concatenates its text and image features).
            head: [
                Linear::new(2 * d, cfg.head_hidden, vb.pp("head.0"))?,
                Linear::new(cfg.head_hidden, cfg.head_hidden, vb.pp("head.1"))?,
                Linear::new(cfg.head_hidden, cfg.horizon * cfg.n_classes(), vb.pp("head.2"))?,
            ],
            text_cache: TextCache::default(),
        })
    }

    /// `obs` (B, n_obs * obs_dim) normalised, `ids`/`bias` (B, L) -> logits (B, H, C).
    pub fn forward(&self, obs: &Tensor, ids: &Tensor, bias: &Tensor) -> candle_core::Result<Tensor> {
        let (b, d) = (obs.dim(0)?, self.cfg.width);
        let encode = || {
            let mut text = self.tokens.forward(ids)?;
            for blk in &self.text {
                text = blk.forward(&text, bias)?;
            }
            Ok(text)
        };
        // Frozen weights only: while training, the encoder's graph must be recorded anew.
        let text = if inference_for(&[&self.queries]) { self.text_cache.get_or(ids, encode)? } else { encode()? };
        let state = self.state_in.forward(obs)?.gelu()?;
        let state = self.state_out.forward(&state)?.reshape((b, self.cfg.state_tokens, d))?;
        let ctx = Tensor::cat(&[&text, &state], 1)?;
        let ctx_bias = Tensor::cat(&[bias, &Tensor::zeros((b, self.cfg.state_tokens), bias.dtype(), bias.device())?], 1)?;
        let query_bias = Tensor::zeros((b, self.cfg.queries), bias.dtype(), bias.device())?;
        let mut q = self.queries.unsqueeze(0)?.broadcast_as((b, self.cfg.queries, d))?.contiguous()?;
        for layer in &self.layers {
            q = layer.forward(&q, &query_bias, &ctx, &ctx_bias)?;
        }
        let x = Tensor::cat(&[q.mean(1)?, state.mean(1)?], 1)?;
        let x = self.head[0].forward(&x)?.relu()?;
        let x = self.head[1].forward(&x)?.relu()?;
        let logits = self.head[2].forward(&x)?.reshape((b, self.cfg.horizon, self.cfg.n_classes()))?;
        self.mask_impossible(logits)
    }

    /// Classes the action layout rules out (the rotation classes of a layout without
    /// rotation) get logit -1e9: probability 0, and no share of the training loss, which
    /// never sees them as labels. Other layouts' logits pass through untouched.
    fn mask_impossible(&self, logits: Tensor) -> candle_core::Result<Tensor> {
        let (layout, tax) = (&self.cfg.layout, self.cfg.taxonomy);
        if layout.has_rotation() {
            return Ok(logits);
        }
        let c = tax.n_classes();
        let bias: Vec<f32> = (0..c).map(|k| if tax.class_possible(&layout, k) { 0.0 } else { -1e9 }).collect();
        let bias = Tensor::from_vec(bias, (1, 1, c), logits.device())?.to_dtype(logits.dtype())?;
        logits.broadcast_add(&bias)
    }
}

/// A loaded (or trained) PANet.
pub type Panet = Checkpointed<PanetNet>;

impl Architecture for PanetNet {
    type Config = PanetConfig;
    const FORMAT: &'static str = FORMAT;
    const NAME: &'static str = "PANet";

    fn validate(config: &PanetConfig) -> Result<()> {
        config.validate()
    }

    fn build(config: &PanetConfig, vocab: &Vocab, vb: VarBuilder) -> candle_core::Result<Self> {
        PanetNet::new(config, vocab, vb)
    }
}

impl Checkpointed<PanetNet> {
    /// Primitive distributions B x H x C (row-major) for B observation histories
    /// (B x n_obs_steps x obs_dim, physical) and instructions.
    pub fn predict<S: AsRef<str>>(&self, obs: &[f64], instructions: &[S]) -> Result<Vec<f64>> {
        let cfg = self.config();
        let b = instructions.len();
        let per = cfg.n_obs_steps * cfg.obs_dim;
        if b == 0 || obs.len() != b * per {
            return Err(Error::shape("obs", format!("({b}, {}, {}) with B > 0", cfg.n_obs_steps, cfg.obs_dim), format!("{} values", obs.len())));
        }
        crate::error::check_finite("obs", obs)?;
        let mut norm = Vec::with_capacity(obs.len());
        normalize_into(&self.meta.obs_norm, obs, &mut norm);
        let instructions: Vec<&str> = instructions.iter().map(AsRef::as_ref).collect();
        let run = || -> candle_core::Result<Vec<f32>> {
            let dev = Device::Cpu;
            let (ids, bias) = self.meta.vocab.batch(&instructions, &dev)?;
            let obs = Tensor::from_vec(norm, (b, per), &dev)?;
            let logits = self.net.forward(&obs, &ids, &bias)?;
            candle_nn::ops::softmax(&logits, D::Minus1)?.flatten_all()?.to_vec1()
        };
        let probs = crate::nn::threads::inference(run).map_err(nn_err("PANet forward"))?;
        Ok(probs.into_iter().map(f64::from).collect())
    }
}
