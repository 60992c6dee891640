//! PriGo's guided update (Eq. primdf / primfp): after the unguided step,
//! a_next = a_next_unguided - eta_t * grad L_PG(a_clean), with a_clean the clean
//! estimate formed from the *current* sample. (Eq. primdf writes a0 hat from the
//! already-stepped sample a~_{t-1}; that mixes two noise levels and is read as a typo.)
//! The gradient is not back-propagated through the network.

use crate::error::{check_positive, Error, Result};
use crate::labels::soft::Objective;
use crate::sampling::step_rule::{action_step_len, backtrack, bound_steps, StepOutcome, StepRule, MAX_HALVINGS_LIMIT};
use crate::shape::{ChunkShape, Normalizer};
use serde::{Deserialize, Serialize};

/// How eta varies over the steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EtaSchedule {
    /// eta at every guided step.
    Constant,
    /// eta times the scheduler's noise level: sqrt(1 - alphabar_t) for diffusion,
    /// (1 - t) for flow with noise at t = 0 (t for noise at t = 1), so late, nearly
    /// clean steps are nudged less.
    NoiseLevel,
}

impl EtaSchedule {
    pub const NAMES: [&'static str; 2] = ["constant", "noise_level"];

    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "constant" => Ok(EtaSchedule::Constant),
            "noise_level" => Ok(EtaSchedule::NoiseLevel),
            _ => Err(Error::unknown("eta schedule", name, &Self::NAMES)),
        }
    }

    pub fn name(self) -> &'static str {
        Self::NAMES[self as usize]
    }
}

/// The guidance knobs, independent of any particular observation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GuidanceConfig {
    /// Step size eta >= 0; 0 reproduces the unguided sampler bit for bit.
    pub eta: f64,
    pub eta_schedule: EtaSchedule,
    /// Guided steps i satisfy start <= i / N < stop (fractions of the loop).
    pub window: (f64, f64),
    /// Gradient steps per guided denoising step (>= 1); each re-evaluates the gradient
    /// at the clean estimate moved by the previous repeats.
    pub repeats: usize,
    /// Clip each batch element's gradient to this norm.
    pub clip_grad_norm: Option<f64>,
    /// Divide each batch element's gradient by its norm (applied before clipping).
    pub normalize_grad: bool,
    /// Which action dims guidance may move (`None`: all).
    pub dim_mask: Option<Vec<bool>>,
    /// Also evaluate the loss after each update (one extra loss evaluation per step;
    /// `loss_before` and the gradient norm come free; backtracking has it anyway).
    pub track_loss_after: bool,
    /// Which step an update takes ([`StepRule`]): raw (the paper's), bounded or
    /// backtracking.
    pub step_rule: StepRule,
    /// Bounded and backtracking steps: the most one action may move per update, in
    /// physical action units (Euclidean norm over its dims).
    pub max_step: f64,
    /// Backtracking: the most halvings before a step is rejected.
    pub max_halvings: usize,
}

impl Default for GuidanceConfig {
    /// The core's defaults (the paper's raw step): the Python constructor and the run
    /// config's `guidance` both read them from here. The shipped runs' guided arms use
    /// the calibrated per-policy settings of `suites/guidance_calibrated.toml` instead
    /// (the manifest's `guidance_in_effect`).
    fn default() -> Self {
        GuidanceConfig {
            eta: 0.05,
            eta_schedule: EtaSchedule::Constant,
            window: (0.0, 1.0),
            repeats: 1,
            clip_grad_norm: None,
            normalize_grad: false,
            dim_mask: None,
            track_loss_after: true,
            step_rule: StepRule::Raw,
            max_step: 0.05,
            max_halvings: 8,
        }
    }
}

/// A [`GuidanceConfig`] that passed [`GuidanceConfig::validate`]: the only form a
/// [`Guidance`] accepts, so settings are checked once where they enter (the Python
/// `Guidance` constructor), not again for every sampled chunk.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckedGuidanceConfig(GuidanceConfig);

impl CheckedGuidanceConfig {
    pub fn get(&self) -> &GuidanceConfig {
        &self.0
    }
}

impl GuidanceConfig {
    /// Validates once and keeps the proof in the type.
    pub fn check(self) -> Result<CheckedGuidanceConfig> {
        self.validate()?;
        Ok(CheckedGuidanceConfig(self))
    }

    pub fn validate(&self) -> Result<()> {
        if !(self.eta.is_finite() && self.eta >= 0.0) {
            return Err(Error::config(format!("eta must be finite and >= 0, got {}", self.eta)));
        }
        let (a, b) = self.window;
        if !(0.0..=1.0).contains(&a) || !(0.0..=1.0).contains(&b) || a >= b {
            return Err(Error::config(format!("window must satisfy 0 <= start < stop <= 1, got ({a}, {b})")));
        }
        if self.repeats == 0 {
            return Err(Error::config("repeats must be >= 1"));
        }
        if let Some(c) = self.clip_grad_norm {
            check_positive("clip_grad_norm", c)?;
        }
        check_positive("max_step", self.max_step)?;
        if self.max_halvings > MAX_HALVINGS_LIMIT {
            return Err(Error::config(format!("max_halvings must be <= {MAX_HALVINGS_LIMIT}, got {}", self.max_halvings)));
        }
        Ok(())
    }
}

/// Statistics of one guided step, one value per batch element.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepStats {
    pub step: usize,
    /// eta actually applied (after the schedule).
    pub eta: f64,
    /// L_PG at the clean estimate before the update.
    pub loss_before: Vec<f64>,
    /// L_PG at the clean estimate after the update (empty unless `track_loss_after`).
    pub loss_after: Vec<f64>,
    /// Norm of the (first) applied gradient, in the sampler's normalized space.
    pub grad_norm: Vec<f64>,
    /// Halvings of the accepted step, summed over the repeats (backtracking; else 0).
    pub halvings: Vec<u32>,
    /// Repeats whose step was rejected (backtracking; else 0).
    pub rejected: Vec<u32>,
    /// The largest displacement of one action by the update, in physical units, summed
    /// over the repeats.
    pub step_len: Vec<f64>,
}

/// A ready-to-apply guidance: knobs, the objective and the normalizer that maps the
/// sampler's space to physical units (gradients are mapped back through it).
#[derive(Debug, Clone)]
pub struct Guidance {
    pub config: GuidanceConfig,
    pub objective: Objective,
    pub normalizer: Normalizer,
}

impl Guidance {
    /// `config` was validated by [`GuidanceConfig::check`]; only its fit to the
    /// objective's action dimension is checked here.
    pub fn new(config: CheckedGuidanceConfig, objective: Objective, normalizer: Normalizer) -> Result<Self> {
        let config = config.0;
        let dim = objective.shape.dim;
        if normalizer.dim() != dim {
            return Err(Error::shape("normalizer", format!("({dim},)"), format!("({},)", normalizer.dim())));
        }
        if let Some(m) = &config.dim_mask {
            if m.len() != dim {
                return Err(Error::shape("dim_mask", format!("({dim},)"), format!("({},)", m.len())));
            }
        }
        Ok(Guidance {
            config,
            objective,
            normalizer,
        })
    }

    pub(crate) fn check_shape(&self, shape: ChunkShape) -> Result<()> {
        if shape != self.objective.shape {
            return Err(Error::shape("sample", self.objective.shape.describe(), shape.describe()));
        }
        Ok(())
    }

    fn active(&self, i: usize, n: usize) -> bool {
        let f = i as f64 / n as f64;
        f >= self.config.window.0 && f < self.config.window.1
    }

    /// Loss per batch element of a normalized chunk; with `grad`, also its gradient in
    /// normalized units (masked).
    pub fn loss_grad_normalized(&self, chunk: &[f64], grad: Option<&mut [f64]>) -> Vec<f64> {
        let mut phys = vec![0.0; chunk.len()];
        self.normalizer.to_physical(chunk, &mut phys);
        match grad {
            None => self.objective.loss_grad(&phys, None),
            Some(g) => {
                let losses = self.objective.loss_grad(&phys, Some(g));
                let d = self.normalizer.dim();
                for (j, v) in g.iter_mut().enumerate() {
                    // d phys / d normalized = scale.
                    *v *= self.normalizer.scale[j % d];
                    if let Some(m) = &self.config.dim_mask {
                        if !m[j % d] {
                            *v = 0.0;
                        }
                    }
                }
                losses
            }
        }
    }

    /// Applies the guided update of step i of n to `prev` in place; returns the step's
    /// statistics, or `None` outside the window.
    pub fn apply(&self, i: usize, n: usize, noise_level: f64, mut clean: Vec<f64>, prev: &mut [f64]) -> Option<StepStats> {
        if !self.active(i, n) {
            return None;
        }
        let eta = match self.config.eta_schedule {
            EtaSchedule::Constant => self.config.eta,
            EtaSchedule::NoiseLevel => self.config.eta * noise_level,
        };
        let shape = self.objective.shape;
        let per = shape.horizon * shape.dim;
        let batch = clean.len() / per;
        let scale = &self.normalizer.scale;
        let mut grad = vec![0.0; clean.len()];
        let mut step = vec![0.0; clean.len()];
        let mut stats = StepStats {
            step: i,
            eta,
            loss_before: Vec::new(),
            loss_after: Vec::new(),
            grad_norm: Vec::new(),
            halvings: vec![0; batch],
            rejected: vec![0; batch],
            step_len: vec![0.0; batch],
        };
        let mut accepted: Option<Vec<f64>> = None;
        for r in 0..self.config.repeats {
            let losses = self.loss_grad_normalized(&clean, Some(&mut grad));
            // Armijo's predicted decrease needs the unshaped gradient.
            let raw = if self.config.step_rule == StepRule::Backtracking { Some(grad.clone()) } else { None };
            let norms = self.shape_gradient(&mut grad, per);
            for (s, g) in step.iter_mut().zip(&grad) {
                *s = eta * g;
            }
            if self.config.step_rule != StepRule::Raw {
                bound_steps(&mut step, per, scale, self.config.max_step);
            }
            let outcomes: Vec<StepOutcome> = match &raw {
                Some(raw) => {
                    let loss = |x: &[f64]| self.loss_grad_normalized(x, None);
                    let (o, l) = backtrack(&clean, raw, &losses, &mut step, per, scale, self.config.max_halvings, &loss);
                    accepted = Some(l);
                    o
                }
                None => {
                    accepted = None;
                    step.chunks(per)
                        .map(|s| StepOutcome { halvings: 0, rejected: false, step_len: action_step_len(s, scale) })
                        .collect()
                }
            };
            for (e, o) in outcomes.iter().enumerate() {
                stats.halvings[e] += o.halvings * u32::from(!o.rejected);
                stats.rejected[e] += u32::from(o.rejected);
                stats.step_len[e] += o.step_len;
            }
            if r == 0 {
                stats.loss_before = losses;
                stats.grad_norm = norms;
            }
            for ((p, c), s) in prev.iter_mut().zip(clean.iter_mut()).zip(&step) {
                *p -= s;
                *c -= s;
            }
        }
        if self.config.track_loss_after {
            // Backtracking's accepted loss is exactly the loss at the moved estimate.
            stats.loss_after = accepted.unwrap_or_else(|| self.loss_grad_normalized(&clean, None));
        }
        Some(stats)
    }

    /// Per-sample normalization and clipping; returns the raw gradient norms.
    fn shape_gradient(&self, grad: &mut [f64], per: usize) -> Vec<f64> {
        grad.chunks_mut(per)
            .map(|g| {
                let norm = g.iter().map(|v| v * v).sum::<f64>().sqrt();
                let mut scale = 1.0;
                let mut n = norm;
                if self.config.normalize_grad && norm > 0.0 {
                    scale = 1.0 / norm;
                    n = 1.0;
                }
                if let Some(c) = self.config.clip_grad_norm {
                    if n > c {
                        scale *= c / n;
                    }
                }
                if scale != 1.0 {
                    g.iter_mut().for_each(|v| *v *= scale);
                }
                norm
            })
            .collect()
    }
}
