//! Soft classification (Def. 3.2) and the guidance loss with its analytic gradient.
//!
//! L_b = (1/H) sum_k CE(target_{b,k}, softmax(f(a_{b,k}) / temperature)).
//! The paper prints L_PG with a leading minus sign; descending that would push the
//! actions *away* from PANet's distribution, so the intended direction is taken:
//! guidance lowers this cross-entropy. The gradient is that of each batch element's own
//! loss (not of the batch mean), so guidance strength does not depend on B.

use crate::error::{check_finite, check_positive, Error, Result};
use crate::fastmath;
use crate::labels::layout::ActionLayout;
use crate::labels::primitive::Taxonomy;
use crate::labels::scores::{ScoreVariant, F_DW, F_NR, F_NX, F_X1, N_FEATURES, N_SCORES};
use crate::shape::ChunkShape;
use serde::{Deserialize, Serialize};

/// Default smoothing of norms, sqrt(||v||^2 + eps^2), in physical units.
pub const DEFAULT_EPS: f64 = 1e-6;

/// Everything that defines the soft distribution of an action.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SoftConfig {
    pub layout: ActionLayout,
    pub taxonomy: Taxonomy,
    pub scores: ScoreVariant,
    /// Softmax temperature, > 0.
    pub temperature: f64,
    /// Norm smoothing, > 0, so that gradients stay finite at zero motion.
    pub eps: f64,
}

impl Default for SoftConfig {
    /// The project's soft classification: the paper's scores over the full taxonomy at
    /// temperature 0.5 (suites/profiles.toml), on LIBERO's layout.
    fn default() -> Self {
        SoftConfig {
            layout: ActionLayout::default(),
            taxonomy: Taxonomy::Full,
            scores: ScoreVariant::Paper,
            temperature: 0.5,
            eps: DEFAULT_EPS,
        }
    }
}

impl SoftConfig {
    pub fn new(layout: ActionLayout, taxonomy: Taxonomy, scores: ScoreVariant, temperature: f64) -> Result<Self> {
        let cfg = SoftConfig {
            layout,
            taxonomy,
            scores,
            temperature,
            eps: DEFAULT_EPS,
        };
        cfg.validate()?;
        Ok(cfg)
    }

    pub fn validate(&self) -> Result<()> {
        self.layout.validate()?;
        check_positive("temperature", self.temperature)?;
        check_positive("eps", self.eps)
    }

    pub fn n_classes(&self) -> usize {
        self.taxonomy.n_classes()
    }

    /// Score lanes (the eight full-taxonomy scores; `no_hybrid`'s six classes) that the
    /// layout rules out: the rotation lanes of a layout without rotation, none otherwise.
    /// A ruled-out lane has probability exactly 0 and takes no part in the loss: a
    /// target's mass on it is ignored (no action can move it).
    fn impossible_lanes(&self) -> [bool; N_SCORES] {
        let mut out = [false; N_SCORES];
        if !self.layout.has_rotation() {
            let lanes = match self.taxonomy {
                Taxonomy::NoHybrid => Taxonomy::NoHybrid,
                Taxonomy::Full | Taxonomy::NoPushPull => Taxonomy::Full,
            };
            for (c, o) in out.iter_mut().enumerate().take(lanes.n_classes()) {
                *o = !lanes.class_possible(&self.layout, c);
            }
        }
        out
    }
}

/// Per-action result: class probabilities, cross-entropy and d CE / d phi.
struct ActionTerms {
    ce: f64,
    dphi: [f64; N_FEATURES],
}

/// Smoothed norm and its gradient direction.
#[inline]
fn smooth_norm(v: [f64; 3], eps: f64) -> (f64, [f64; 3]) {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2] + eps * eps).sqrt();
    let inv = 1.0 / n;
    (n, v.map(|c| c * inv))
}

/// Softmax of the first `n` logits of `z` into `p`; returns their log-sum-exp.
/// Works on all eight lanes (unused ones pushed to exp(-708) ~ 0, outside the sum) so
/// that the exp loop vectorizes.
fn softmax(z: &[f64; N_SCORES], n: usize, p: &mut [f64; N_SCORES]) -> f64 {
    let m = z[..n].iter().copied().fold(f64::NEG_INFINITY, f64::max);
    for (pc, zc) in p.iter_mut().zip(z) {
        *pc = fastmath::exp(zc - m);
    }
    let sum: f64 = p[..n].iter().sum();
    let inv = 1.0 / sum;
    p.iter_mut().for_each(|pc| *pc *= inv);
    m + sum.ln()
}

/// log(exp(a) + exp(b)) without overflow.
fn logaddexp(a: f64, b: f64) -> f64 {
    a.max(b) + (-(a - b).abs()).exp().ln_1p()
}

impl SoftConfig {
    /// Logits z = f / temperature over the taxonomy's score set, with the Jacobian.
    fn logits(&self, phi: &[f64; N_FEATURES], z: &mut [f64; N_SCORES], jac: &mut [[f64; N_FEATURES]; N_SCORES]) -> usize {
        let mut f = [0.0; N_SCORES];
        self.scores.eval(self.taxonomy, phi, self.eps, self.temperature, &mut f, jac);
        let inv_t = 1.0 / self.temperature;
        for (zc, fc) in z.iter_mut().zip(f) {
            *zc = fc * inv_t;
        }
        // Ruled-out lanes leave the softmax (exp of the clamped -inf is ~1e-308, then 0).
        for (zc, off) in z.iter_mut().zip(self.impossible_lanes()) {
            if off {
                *zc = f64::NEG_INFINITY;
            }
        }
        // `no_hybrid` is the softmax over the first six scores only.
        match self.taxonomy {
            Taxonomy::NoHybrid => 6,
            Taxonomy::Full | Taxonomy::NoPushPull => N_SCORES,
        }
    }

    /// Class probabilities of one action (length `n_classes`).
    fn probs(&self, phi: &[f64; N_FEATURES], out: &mut [f64]) {
        let (mut z, mut jac) = ([0.0; N_SCORES], [[0.0; N_FEATURES]; N_SCORES]);
        let n = self.logits(phi, &mut z, &mut jac);
        let mut p = [0.0; N_SCORES];
        softmax(&z, n, &mut p);
        for (pc, off) in p.iter_mut().zip(self.impossible_lanes()) {
            if off {
                *pc = 0.0;
            }
        }
        match self.taxonomy {
            Taxonomy::NoPushPull => {
                out.fill(0.0);
                for c in 0..n {
                    out[Taxonomy::PUSH_PULL_MERGE[c]] += p[c];
                }
            }
            Taxonomy::Full | Taxonomy::NoHybrid => out.copy_from_slice(&p[..n]),
        }
    }

    /// Cross-entropy of one action against `y` (length `n_classes`) and its gradient.
    fn terms(&self, phi: &[f64; N_FEATURES], y: &[f64]) -> ActionTerms {
        let (mut z, mut jac) = ([0.0; N_SCORES], [[0.0; N_FEATURES]; N_SCORES]);
        let n = self.logits(phi, &mut z, &mut jac);
        let mut p = [0.0; N_SCORES];
        let off = self.impossible_lanes();
        let lse = softmax(&z, n, &mut p);
        // Without rotation the rotation classes are out (see `impossible_lanes`): the
        // loss is the cross-entropy over the possible classes, their target mass S.
        let mass: f64 = if self.layout.has_rotation() {
            y.iter().sum()
        } else {
            y.iter().enumerate().filter(|&(j, _)| self.taxonomy.class_possible(&self.layout, j)).map(|(_, v)| v).sum()
        };
        let mut dz = [0.0; N_SCORES];
        let mut ce = 0.0;
        match self.taxonomy {
            Taxonomy::NoPushPull => {
                // q_j = sum of the members' p_c; d CE / d z_c = S p_c - y_j p_c / q_j.
                // Merged classes are pairs (3, 4) and (6, 7); log q_j stays finite.
                let mut lse_j = [0.0; 6];
                for c in (0..n).filter(|&c| !off[c]) {
                    let j = Taxonomy::PUSH_PULL_MERGE[c];
                    lse_j[j] = match c {
                        4 | 7 => logaddexp(z[c - 1], z[c]),
                        _ => z[c],
                    };
                }
                for (j, &yj) in y.iter().enumerate() {
                    if self.taxonomy.class_possible(&self.layout, j) {
                        ce += yj * (lse - lse_j[j]);
                    }
                }
                for c in (0..n).filter(|&c| !off[c]) {
                    let j = Taxonomy::PUSH_PULL_MERGE[c];
                    dz[c] = mass * p[c] - y[j] * (z[c] - lse_j[j]).exp();
                }
            }
            Taxonomy::Full | Taxonomy::NoHybrid => {
                for c in (0..n).filter(|&c| !off[c]) {
                    ce += y[c] * (lse - z[c]);
                    dz[c] = mass * p[c] - y[c];
                }
            }
        }
        let mut dphi = [0.0; N_FEATURES];
        let inv_t = 1.0 / self.temperature;
        for c in 0..n {
            let df = dz[c] * inv_t;
            for (d, j) in dphi.iter_mut().zip(jac[c]) {
                *d += df * j;
            }
        }
        ActionTerms { ce, dphi }
    }

    /// Features phi of one action given the previous width.
    #[inline]
    fn features(&self, a: &[f64], prev_width: f64) -> ([f64; N_FEATURES], [f64; 3], [f64; 3]) {
        let l = &self.layout;
        let x = l.x(a);
        let (nx, ux) = smooth_norm(x, self.eps);
        // No rotation dimensions: ||r|| is exactly 0 (no gradient needs smoothing there).
        let (nr, ur) = if l.has_rotation() { smooth_norm(l.r(a), self.eps) } else { (0.0, [0.0; 3]) };
        let phi = [nx, nr, l.width(a) - prev_width, x[l.forward]];
        (phi, ux, ur)
    }
}

/// A validated guidance objective: PANet's target and the previous widths of a batch.
#[derive(Debug, Clone)]
pub struct Objective {
    pub cfg: SoftConfig,
    pub shape: ChunkShape,
    target: Vec<f64>,
    /// True when the target is B x H x C, false when B x C is broadcast over H.
    per_step: bool,
    prev_width: Vec<f64>,
}

impl Objective {
    /// `target` holds B x H x C or B x C values; `prev_width` B values (the width of
    /// the last executed action before each chunk).
    pub fn new(cfg: SoftConfig, shape: ChunkShape, target: Vec<f64>, prev_width: Vec<f64>) -> Result<Self> {
        cfg.validate()?;
        if shape.dim != cfg.layout.dim {
            return Err(Error::shape("chunk", format!("(B, H, {})", cfg.layout.dim), shape.describe()));
        }
        let c = cfg.n_classes();
        let per_step = if target.len() == shape.batch * shape.horizon * c {
            true
        } else if target.len() == shape.batch * c {
            false
        } else {
            return Err(Error::shape(
                "target",
                format!("({b}, {h}, {c}) or ({b}, {c}) for taxonomy {}", cfg.taxonomy.name(), b = shape.batch, h = shape.horizon),
                format!("{} values", target.len()),
            ));
        };
        check_finite("target", &target)?;
        if let Some(i) = target.iter().position(|v| *v < 0.0) {
            return Err(Error::config(format!("target must be non-negative, got {} at flat index {i}", target[i])));
        }
        if prev_width.len() != shape.batch {
            return Err(Error::shape("prev_width", format!("({},)", shape.batch), format!("({},)", prev_width.len())));
        }
        check_finite("prev_width", &prev_width)?;
        Ok(Objective {
            cfg,
            shape,
            target,
            per_step,
            prev_width,
        })
    }

    fn target_row(&self, b: usize, k: usize) -> &[f64] {
        let c = self.cfg.n_classes();
        let row = if self.per_step { b * self.shape.horizon + k } else { b };
        &self.target[row * c..(row + 1) * c]
    }

    /// Loss per batch element; when `grad` is given it receives dL_b / d chunk.
    /// `chunk` must be finite and of `self.shape` (the sampler checks it).
    pub fn loss_grad(&self, chunk: &[f64], mut grad: Option<&mut [f64]>) -> Vec<f64> {
        let ChunkShape { batch, horizon, dim } = self.shape;
        let l = &self.cfg.layout;
        let dwdg = l.gripper_convention.dwidth();
        let inv_h = 1.0 / horizon.max(1) as f64;
        if let Some(g) = grad.as_deref_mut() {
            g.fill(0.0);
        }
        let mut losses = vec![0.0; batch];
        for (b, loss) in losses.iter_mut().enumerate() {
            let mut prev = self.prev_width[b];
            for k in 0..horizon {
                let off = (b * horizon + k) * dim;
                let a = &chunk[off..off + dim];
                let (phi, ux, ur) = self.cfg.features(a, prev);
                let t = self.cfg.terms(&phi, self.target_row(b, k));
                *loss += t.ce * inv_h;
                if let Some(g) = grad.as_deref_mut() {
                    let d = t.dphi.map(|v| v * inv_h);
                    for i in 0..3 {
                        g[off + l.translation[i]] += d[F_NX] * ux[i];
                        if let Some(rot) = l.rotation {
                            g[off + rot[i]] += d[F_NR] * ur[i];
                        }
                    }
                    g[off + l.translation[l.forward]] += d[F_X1];
                    g[off + l.gripper] += d[F_DW] * dwdg;
                    // dw_k = w_k - w_{k-1}: the previous action of the chunk also moves.
                    if k > 0 {
                        g[off - dim + l.gripper] -= d[F_DW] * dwdg;
                    }
                }
                prev = l.width(a);
            }
        }
        losses
    }
}

/// Checked loss and gradient of a physical-unit chunk (B x H x A, row-major).
pub fn loss_grad(obj: &Objective, chunk: &[f64]) -> Result<(Vec<f64>, Vec<f64>)> {
    if chunk.len() != obj.shape.len() {
        return Err(Error::shape("chunk", obj.shape.describe(), format!("{} values", chunk.len())));
    }
    check_finite("chunk", chunk)?;
    let mut grad = vec![0.0; chunk.len()];
    let losses = obj.loss_grad(chunk, Some(&mut grad));
    Ok((losses, grad))
}

/// Soft distributions of a chunk, B x H x C.
pub fn soft_distribution(cfg: &SoftConfig, shape: ChunkShape, chunk: &[f64], prev_width: &[f64]) -> Result<Vec<f64>> {
    cfg.validate()?;
    if shape.dim != cfg.layout.dim || chunk.len() != shape.len() {
        return Err(Error::shape("chunk", shape.describe(), format!("{} values", chunk.len())));
    }
    check_finite("chunk", chunk)?;
    if prev_width.len() != shape.batch {
        return Err(Error::shape("prev_width", format!("({},)", shape.batch), format!("({},)", prev_width.len())));
    }
    check_finite("prev_width", prev_width)?;
    let c = cfg.n_classes();
    let mut out = vec![0.0; shape.batch * shape.horizon * c];
    for b in 0..shape.batch {
        let mut prev = prev_width[b];
        for k in 0..shape.horizon {
            let off = (b * shape.horizon + k) * shape.dim;
            let a = &chunk[off..off + shape.dim];
            let (phi, _, _) = cfg.features(a, prev);
            let row = b * shape.horizon + k;
            cfg.probs(&phi, &mut out[row * c..(row + 1) * c]);
            prev = cfg.layout.width(a);
        }
    }
    Ok(out)
}
