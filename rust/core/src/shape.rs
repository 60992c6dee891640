//! Array shapes and units shared by the labels and the samplers: the checked shape of
//! a batched action chunk and the map from a policy's normalized space to physical units.
//!
//! Top-level rather than in `sampling`: the soft classification (`labels::soft`) needs
//! [`ChunkShape`] and the samplers need `labels` (the guidance objective), so keeping
//! it under `sampling` would make the two modules depend on each other.

use crate::error::{check_finite, Error, Result};
use serde::{Deserialize, Serialize};

/// Checked shapes of a batched chunk and its soft-classification inputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChunkShape {
    pub batch: usize,
    pub horizon: usize,
    pub dim: usize,
}

impl ChunkShape {
    pub fn len(&self) -> usize {
        self.batch * self.horizon * self.dim
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn describe(&self) -> String {
        format!("({}, {}, {})", self.batch, self.horizon, self.dim)
    }
}

/// Affine per-dimension map from the policy's normalized space to physical units:
/// physical = normalized * scale + offset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normalizer {
    pub scale: Vec<f64>,
    pub offset: Vec<f64>,
}

impl Normalizer {
    /// The identity map on `dim` dimensions.
    pub fn identity(dim: usize) -> Self {
        Normalizer {
            scale: vec![1.0; dim],
            offset: vec![0.0; dim],
        }
    }

    /// Checked constructor: equal lengths, finite values, non-zero scales.
    pub fn new(scale: Vec<f64>, offset: Vec<f64>) -> Result<Self> {
        if scale.len() != offset.len() {
            return Err(Error::shape(
                "normalizer offset",
                format!("({},)", scale.len()),
                format!("({},)", offset.len()),
            ));
        }
        check_finite("normalizer scale", &scale)?;
        check_finite("normalizer offset", &offset)?;
        if let Some(i) = scale.iter().position(|s| *s == 0.0) {
            return Err(Error::config(format!("normalizer scale[{i}] is 0: the map must be invertible")));
        }
        Ok(Normalizer { scale, offset })
    }

    pub fn dim(&self) -> usize {
        self.scale.len()
    }

    /// Maps a flat buffer of rows of `dim` values from normalized to physical units.
    pub fn to_physical(&self, normalized: &[f64], out: &mut [f64]) {
        let d = self.dim();
        for (i, (o, n)) in out.iter_mut().zip(normalized).enumerate() {
            *o = n * self.scale[i % d] + self.offset[i % d];
        }
    }
}
