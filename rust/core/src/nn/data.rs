//! Demonstrations as the networks see them: flat per-step arrays split into episodes,
//! min-max statistics, and training windows (the last `n_obs` observations and the
//! next `horizon` actions or labels of one step).

use crate::error::{check_finite, Error, Result};
use crate::shape::Normalizer;

/// Every step of every demonstration, episodes back to back.
#[derive(Debug, Clone)]
pub struct Demos {
    /// N x obs_dim observation states, physical units.
    pub obs: Vec<f64>,
    pub obs_dim: usize,
    /// N x action_dim actions, physical units.
    pub actions: Vec<f64>,
    pub action_dim: usize,
    /// Exclusive end index of each episode (increasing, the last one is N).
    pub episode_ends: Vec<usize>,
    /// The instruction of each episode.
    pub instructions: Vec<String>,
}

impl Demos {
    /// Checks shapes, boundaries and finiteness.
    pub fn new(obs: Vec<f64>, obs_dim: usize, actions: Vec<f64>, action_dim: usize, episode_ends: Vec<usize>, instructions: Vec<String>) -> Result<Self> {
        if obs_dim == 0 || action_dim == 0 || obs.len() % obs_dim != 0 {
            return Err(Error::shape("obs", "(N, obs_dim) with obs_dim > 0", format!("{} values, obs_dim {obs_dim}", obs.len())));
        }
        let n = obs.len() / obs_dim;
        if actions.len() != n * action_dim {
            return Err(Error::shape("actions", format!("({n}, {action_dim})"), format!("{} values", actions.len())));
        }
        if episode_ends.is_empty() || episode_ends.last() != Some(&n) || episode_ends.windows(2).any(|w| w[0] >= w[1]) || episode_ends[0] == 0 {
            return Err(Error::config(format!("episode_ends must increase strictly from > 0 to the number of steps {n}, got {episode_ends:?}")));
        }
        if instructions.len() != episode_ends.len() {
            return Err(Error::shape("instructions", format!("({},)", episode_ends.len()), format!("({},)", instructions.len())));
        }
        check_finite("obs", &obs)?;
        check_finite("actions", &actions)?;
        Ok(Demos { obs, obs_dim, actions, action_dim, episode_ends, instructions })
    }

    pub fn n_steps(&self) -> usize {
        self.obs.len() / self.obs_dim
    }

    pub fn n_episodes(&self) -> usize {
        self.episode_ends.len()
    }

    /// Step range of episode `e`.
    pub fn episode(&self, e: usize) -> std::ops::Range<usize> {
        let start = if e == 0 { 0 } else { self.episode_ends[e - 1] };
        start..self.episode_ends[e]
    }

    /// (episode, step) of every step of the given episodes: the training indices.
    pub fn steps_of(&self, episodes: &[usize]) -> Vec<(usize, usize)> {
        episodes.iter().flat_map(|&e| self.episode(e).map(move |k| (e, k))).collect()
    }

    /// Observation history ending at step `k` of episode `e`, oldest first; steps before
    /// the episode start repeat its first observation (Diffusion Policy's padding).
    pub fn obs_window(&self, e: usize, k: usize, n_obs: usize, out: &mut Vec<f64>) {
        let start = self.episode(e).start;
        for j in 0..n_obs {
            let s = (k + j + 1).saturating_sub(n_obs).max(start);
            out.extend_from_slice(&self.obs[s * self.obs_dim..(s + 1) * self.obs_dim]);
        }
    }

    /// Steps k .. k + horizon of episode e, repeating its last step past the end.
    pub fn future(&self, e: usize, k: usize, horizon: usize) -> impl Iterator<Item = usize> {
        let last = self.episode(e).end - 1;
        (k..k + horizon).map(move |s| s.min(last))
    }

    /// FNV-1a over the data (values as f64 bits, boundaries, instructions): the
    /// "training data hash" of a checkpoint.
    pub fn hash(&self) -> String {
        let mut h = 0xcbf2_9ce4_8422_2325u64;
        let mut eat = |bytes: &[u8]| {
            for b in bytes {
                h = (h ^ *b as u64).wrapping_mul(0x100_0000_01b3);
            }
        };
        for v in self.obs.iter().chain(&self.actions) {
            eat(&v.to_bits().to_le_bytes());
        }
        for e in &self.episode_ends {
            eat(&(*e as u64).to_le_bytes());
        }
        for s in &self.instructions {
            eat(s.as_bytes());
            eat(&[0]);
        }
        format!("fnv1a64:{h:016x}")
    }
}

/// Min-max statistics of rows of `dim` values as a [`Normalizer`] onto [-1, 1]
/// (physical = normalized * scale + offset). A dimension that barely varies keeps a
/// scale floor so that normalisation never blows up noise.
pub fn fit_minmax(data: &[f64], dim: usize, floor: f64) -> Normalizer {
    let mut lo = vec![f64::INFINITY; dim];
    let mut hi = vec![f64::NEG_INFINITY; dim];
    for row in data.chunks(dim) {
        for (j, v) in row.iter().enumerate() {
            lo[j] = lo[j].min(*v);
            hi[j] = hi[j].max(*v);
        }
    }
    let scale = lo.iter().zip(&hi).map(|(l, h)| ((h - l) / 2.0).max(floor)).collect();
    let offset = lo.iter().zip(&hi).map(|(l, h)| (h + l) / 2.0).collect();
    Normalizer { scale, offset }
}

/// Physical -> normalized, appended to `out` as f32 (the networks' input dtype).
pub fn normalize_into(norm: &Normalizer, physical: &[f64], out: &mut Vec<f32>) {
    let d = norm.dim();
    out.extend(physical.iter().enumerate().map(|(i, v)| ((v - norm.offset[i % d]) / norm.scale[i % d]) as f32));
}
