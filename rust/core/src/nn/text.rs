//! The instruction vocabulary and token embeddings.
//!
//! Instructions are lower-cased and split on anything that is not a letter or digit.
//! Id 0 pads, 1 stands for a word outside the vocabulary (an unseen word embeds as
//! "unknown" instead of failing) and 2 opens every instruction, so even an empty
//! instruction has one real token to attend to.

use crate::nn::layers::LayerNorm;
use candle_core::{Device, Result, Tensor, D};
use candle_nn::{Embedding, Module, VarBuilder};
use serde::{Deserialize, Serialize};

pub const PAD: u32 = 0;
pub const UNK: u32 = 1;
pub const BOS: u32 = 2;

/// Words of the training instructions, in first-seen order after the reserved ids.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Vocab {
    pub words: Vec<String>,
    /// Token sequences are cut (or padded) to this length, BOS included.
    pub max_len: usize,
}

fn words(text: &str) -> impl Iterator<Item = String> + '_ {
    text.split(|c: char| !c.is_alphanumeric()).filter(|w| !w.is_empty()).map(str::to_lowercase)
}

impl Vocab {
    /// Builds the vocabulary of `instructions`; `max_len` fits the longest of them.
    pub fn build<S: AsRef<str>>(instructions: &[S]) -> Self {
        let mut list: Vec<String> = Vec::new();
        let mut max_len = 1;
        for s in instructions {
            let mut n = 1;
            for w in words(s.as_ref()) {
                n += 1;
                if !list.contains(&w) {
                    list.push(w);
                }
            }
            max_len = max_len.max(n);
        }
        Vocab { words: list, max_len }
    }

    /// Number of token ids, reserved ones included.
    pub fn size(&self) -> usize {
        self.words.len() + 3
    }

    /// Token ids of one instruction, padded to `max_len`.
    pub fn encode(&self, text: &str) -> Vec<u32> {
        let mut ids = vec![BOS];
        ids.extend(words(text).map(|w| self.words.iter().position(|v| *v == w).map_or(UNK, |i| i as u32 + 3)));
        ids.resize(self.max_len, PAD);
        ids
    }

    /// (B, L) token ids and the (B, L) additive attention bias (0 real, -1e9 padding).
    pub fn batch<S: AsRef<str>>(&self, texts: &[S], dev: &Device) -> Result<(Tensor, Tensor)> {
        let ids: Vec<u32> = texts.iter().flat_map(|t| self.encode(t.as_ref())).collect();
        let bias: Vec<f32> = ids.iter().map(|&i| if i == PAD { -1e9 } else { 0.0 }).collect();
        let shape = (texts.len(), self.max_len);
        Ok((Tensor::from_vec(ids, shape, dev)?, Tensor::from_vec(bias, shape, dev)?))
    }
}

/// Token embeddings with learned positions, normalised: (B, L) ids -> (B, L, D).
#[derive(Debug, Clone)]
pub struct TokenEmbedding {
    tokens: Embedding,
    positions: Tensor,
    norm: LayerNorm,
}

impl TokenEmbedding {
    pub fn new(vocab: &Vocab, dim: usize, vb: VarBuilder) -> Result<Self> {
        let init = candle_nn::Init::Randn { mean: 0.0, stdev: 0.02 };
        Ok(TokenEmbedding {
            tokens: Embedding::new(vb.get_with_hints((vocab.size(), dim), "tokens", init)?, dim),
            positions: vb.get_with_hints((vocab.max_len, dim), "positions", init)?,
            norm: LayerNorm::new(dim, vb.pp("norm"))?,
        })
    }

    pub fn forward(&self, ids: &Tensor) -> Result<Tensor> {
        let x = self.tokens.forward(ids)?.broadcast_add(&self.positions.unsqueeze(0)?)?;
        self.norm.forward(&x)
    }

    /// Mean of the embeddings of the real (non-padding) tokens: (B, D).
    pub fn pooled(&self, ids: &Tensor, bias: &Tensor) -> Result<Tensor> {
        let x = self.forward(ids)?;
        let keep = (bias.ge(-1.0)?.to_dtype(x.dtype())?).unsqueeze(D::Minus1)?;
        let n = keep.sum(1)?;
        x.broadcast_mul(&keep)?.sum(1)?.broadcast_div(&n)
    }
}
