//! Forward-Euler integration of a flow-matching velocity field, in both time
//! conventions in use.

use crate::error::{Error, Result};
use crate::rng::Rng;
use crate::sampling::sampler::{Scheduler, StepOutput};
use serde::{Deserialize, Serialize};

/// Where the noise sits on the time axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FlowConvention {
    /// The paper's: a_t = t a + (1 - t) z, v = a - z; integrate t: 0 -> 1 with
    /// delta = 1/N; clean estimate a_1 hat = a_t + (1 - t) v.
    NoiseAtZero,
    /// LeRobot / openpi: x_t = t z + (1 - t) a, v = z - a; integrate t: 1 -> 0 with
    /// dt = -1/N; clean estimate x_t - t v.
    NoiseAtOne,
}

impl FlowConvention {
    pub const NAMES: [&'static str; 2] = ["noise_at_zero", "noise_at_one"];

    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "noise_at_zero" => Ok(FlowConvention::NoiseAtZero),
            "noise_at_one" => Ok(FlowConvention::NoiseAtOne),
            _ => Err(Error::unknown("flow convention", name, &Self::NAMES)),
        }
    }

    pub fn name(self) -> &'static str {
        Self::NAMES[self as usize]
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FlowEuler {
    pub steps: usize,
    pub convention: FlowConvention,
}

impl Default for FlowEuler {
    /// The paper's convention over [`FlowEuler::DEFAULT_STEPS`] steps.
    fn default() -> Self {
        FlowEuler {
            steps: Self::DEFAULT_STEPS,
            convention: FlowConvention::NoiseAtZero,
        }
    }
}

impl FlowEuler {
    /// Euler steps when the caller names none (the policies' and the bindings' default).
    pub const DEFAULT_STEPS: usize = 10;

    pub fn new(steps: usize, convention: FlowConvention) -> Result<Self> {
        if steps == 0 {
            return Err(Error::config("flow steps must be >= 1"));
        }
        Ok(FlowEuler { steps, convention })
    }
}

impl Scheduler for FlowEuler {
    fn n_steps(&self) -> usize {
        self.steps
    }

    fn time(&self, i: usize) -> f64 {
        let f = i as f64 / self.steps as f64;
        match self.convention {
            FlowConvention::NoiseAtZero => f,
            FlowConvention::NoiseAtOne => 1.0 - f,
        }
    }

    fn noise_level(&self, i: usize) -> f64 {
        let t = self.time(i);
        match self.convention {
            FlowConvention::NoiseAtZero => 1.0 - t,
            FlowConvention::NoiseAtOne => t,
        }
    }

    /// Eq. primfp's first two lines: a_{t+delta} = a_t + delta v, a_1 hat = a_t + (1 - t) v
    /// (and the mirrored formulas for noise at t = 1).
    fn step(&self, i: usize, sample: &[f64], v: &[f64], _rng: &mut Rng) -> StepOutput {
        let t = self.time(i);
        let h = 1.0 / self.steps as f64;
        let (dt, to_clean) = match self.convention {
            FlowConvention::NoiseAtZero => (h, 1.0 - t),
            FlowConvention::NoiseAtOne => (-h, -t),
        };
        StepOutput {
            prev_sample: sample.iter().zip(v).map(|(x, v)| x + dt * v).collect(),
            pred_clean: sample.iter().zip(v).map(|(x, v)| x + to_clean * v).collect(),
        }
    }
}
