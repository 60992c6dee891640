//! How far one guided update may move the chunk (issue 15 §0).
//!
//! The paper's update is a raw gradient step, a <- a - eta * grad L. On the steep
//! objectives that calibrated scores at a low temperature make, that step jumps across
//! the label thresholds into other classes and the loss *rises* through it (measured in
//! results/oracle_first.md: 73-94% of the updates at eta 0.5). Two safe rules:
//!
//! * **bounded** — a trust region in action units: the step is scaled down so that no
//!   action of the chunk moves by more than `max_step` (Euclidean norm over the action's
//!   dims, in physical units, the units the labels' thresholds are in).
//! * **backtracking** — the bounded step, halved until Armijo's sufficient-decrease
//!   condition L(a - s) <= L(a) - c1 <grad L, s> holds (Nocedal & Wright, Numerical
//!   Optimization, Alg. 3.1), at most `max_halvings` times; a step that never satisfies
//!   it is rejected (the chunk does not move). The loss is the cheap analytic one at the
//!   clean estimate: no network call is repeated. By construction the loss at the clean
//!   estimate never rises through a backtracking update.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// Armijo's sufficient-decrease constant c1 (the textbook's usual 1e-4).
pub const ARMIJO_C1: f64 = 1e-4;

/// The most halvings a backtracking update may try (2^-30 of a step is nothing).
pub const MAX_HALVINGS_LIMIT: usize = 30;

/// Which step a guided update takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StepRule {
    /// eta * grad L, as the paper writes it.
    Raw,
    /// eta * grad L, shortened so that no action moves by more than `max_step`.
    Bounded,
    /// The bounded step, halved until the loss falls enough (or rejected).
    Backtracking,
}

impl StepRule {
    pub const NAMES: [&'static str; 3] = ["raw", "bounded", "backtracking"];

    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "raw" => Ok(StepRule::Raw),
            "bounded" => Ok(StepRule::Bounded),
            "backtracking" => Ok(StepRule::Backtracking),
            _ => Err(Error::unknown("step rule", name, &Self::NAMES)),
        }
    }

    pub fn name(self) -> &'static str {
        Self::NAMES[self as usize]
    }
}

/// What the rule did to one batch element's step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutcome {
    /// Halvings of the accepted step (or tried before rejecting it).
    pub halvings: u32,
    /// The step was rejected: the element did not move.
    pub rejected: bool,
    /// The largest displacement of one action by the applied step, in physical units.
    pub step_len: f64,
}

/// The largest per-action displacement of `step` (one batch element, normalized units)
/// in physical units: `scale` maps normalized to physical per dim.
pub fn action_step_len(step: &[f64], scale: &[f64]) -> f64 {
    let d = scale.len();
    step.chunks(d)
        .map(|a| a.iter().zip(scale).map(|(v, s)| (v * s) * (v * s)).sum::<f64>().sqrt())
        .fold(0.0, f64::max)
}

/// Scales each element's `step` (`per` values each) so that no action moves by more
/// than `max_step` in physical units.
pub fn bound_steps(step: &mut [f64], per: usize, scale: &[f64], max_step: f64) {
    for s in step.chunks_mut(per) {
        let len = action_step_len(s, scale);
        if len > max_step {
            let k = max_step / len;
            s.iter_mut().for_each(|v| *v *= k);
        }
    }
}

/// Armijo backtracking for every batch element at once: halves the step of each element
/// whose trial loss `loss(clean - step)` exceeds `loss0 - c1 <grad, step>`, up to
/// `max_halvings` times, then zeroes it (rejected). `grad` is the loss's gradient at
/// `clean` (the direction `step` was made from); `loss` evaluates a whole batch. Returns
/// each element's outcome (step lengths in physical units by `scale`) and its accepted
/// loss, which is exactly `loss(clean - step)` of the final `step`.
pub fn backtrack(
    clean: &[f64],
    grad: &[f64],
    loss0: &[f64],
    step: &mut [f64],
    per: usize,
    scale: &[f64],
    max_halvings: usize,
    loss: &dyn Fn(&[f64]) -> Vec<f64>,
) -> (Vec<StepOutcome>, Vec<f64>) {
    let b = loss0.len();
    let decrease: Vec<f64> = (0..b)
        .map(|e| grad[e * per..(e + 1) * per].iter().zip(&step[e * per..(e + 1) * per]).map(|(g, s)| g * s).sum())
        .collect();
    let mut factor = vec![1.0_f64; b];
    let mut out = vec![StepOutcome { halvings: 0, rejected: false, step_len: 0.0 }; b];
    let mut accepted = loss0.to_vec();
    let mut open: Vec<bool> = vec![true; b];
    let mut trial = vec![0.0; clean.len()];
    for h in 0..=max_halvings {
        for (t, (c, s)) in trial.iter_mut().zip(clean.iter().zip(step.iter())) {
            *t = c - s;
        }
        let l = loss(&trial);
        for e in 0..b {
            if !open[e] {
                continue;
            }
            if l[e] <= loss0[e] - ARMIJO_C1 * factor[e] * decrease[e] {
                open[e] = false;
                accepted[e] = l[e];
                out[e].halvings = h as u32;
            } else if h == max_halvings {
                open[e] = false;
                out[e] = StepOutcome { halvings: h as u32, rejected: true, step_len: 0.0 };
                step[e * per..(e + 1) * per].iter_mut().for_each(|v| *v = 0.0);
            } else {
                factor[e] *= 0.5;
                step[e * per..(e + 1) * per].iter_mut().for_each(|v| *v *= 0.5);
            }
        }
        if !open.iter().any(|&o| o) {
            break;
        }
    }
    for (e, o) in out.iter_mut().enumerate() {
        if !o.rejected {
            o.step_len = action_step_len(&step[e * per..(e + 1) * per], scale);
        }
    }
    (out, accepted)
}
