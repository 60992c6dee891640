//! The eight primitive scores f(a) of Def. 3.2 and a calibrated variant.
//!
//! Both variants are functions of four scalar features of an action,
//! phi = (||x||, ||r||, dw, x1) with dw = w_k - w_{k-1} and x1 the forward component;
//! each returns the scores and their 8 x 4 Jacobian d f / d phi so that the guidance
//! gradient is written by hand (no autograd on the hot path).

use crate::error::{Error, Result};
use crate::primitive::Thresholds;
use serde::{Deserialize, Serialize};

/// Number of features and of full-taxonomy scores.
pub const N_FEATURES: usize = 4;
pub const N_SCORES: usize = 8;

/// Feature indices.
pub const F_NX: usize = 0;
pub const F_NR: usize = 1;
pub const F_DW: usize = 2;
pub const F_X1: usize = 3;

/// Smooth-min sharpness of the calibrated scores, in threshold units. The smooth min
/// undershoots the true min by at most ln(4)/K ~= 0.07 < 0.1, so an action farther than
/// 10% of every threshold from every threshold keeps its hard label as the argmax.
const CALIBRATED_SHARPNESS: f64 = 20.0;

/// Which score functions to use.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum ScoreVariant {
    /// The paper's eight scores exactly:
    /// (-(|x| + |r| + |dw|), -dw, dw, x1, -x1, |r| - |x|, x1 + |r|, -x1 + |r|).
    Paper,
    /// Scores whose argmax reproduces Eq. 2: each class scores the smooth minimum of
    /// the margins of its conditions, measured in threshold units.
    Calibrated(Thresholds),
}

impl ScoreVariant {
    pub const NAMES: [&'static str; 2] = ["paper", "calibrated"];

    /// Parses a variant name; `calibrated` needs the thresholds.
    pub fn parse(name: &str, thresholds: Option<Thresholds>) -> Result<Self> {
        match (name, thresholds) {
            ("paper", _) => Ok(ScoreVariant::Paper),
            ("calibrated", Some(t)) => Ok(ScoreVariant::Calibrated(t)),
            ("calibrated", None) => Err(Error::config(
                "scores=\"calibrated\" needs the thresholds trans, rot and grip",
            )),
            _ => Err(Error::unknown("score variant", name, &Self::NAMES)),
        }
    }

    pub fn name(&self) -> &'static str {
        match self {
            ScoreVariant::Paper => "paper",
            ScoreVariant::Calibrated(_) => "calibrated",
        }
    }

    /// Scores and Jacobian d f / d phi. `eps` smooths |dw| as sqrt(dw^2 + eps^2).
    pub fn eval(&self, phi: &[f64; N_FEATURES], eps: f64, f: &mut [f64; N_SCORES], jac: &mut [[f64; N_FEATURES]; N_SCORES]) {
        match self {
            ScoreVariant::Paper => paper(phi, eps, f, jac),
            ScoreVariant::Calibrated(t) => calibrated(t, phi, eps, f, jac),
        }
    }
}

fn paper(phi: &[f64; N_FEATURES], eps: f64, f: &mut [f64; N_SCORES], jac: &mut [[f64; N_FEATURES]; N_SCORES]) {
    let [nx, nr, dw, x1] = *phi;
    let adw = (dw * dw + eps * eps).sqrt();
    *f = [-(nx + nr + adw), -dw, dw, x1, -x1, nr - nx, x1 + nr, -x1 + nr];
    *jac = [
        [-1.0, -1.0, -dw / adw, 0.0],
        [0.0, 0.0, -1.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
        [0.0, 0.0, 0.0, -1.0],
        [-1.0, 1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 1.0],
        [0.0, 1.0, 0.0, -1.0],
    ];
}

/// Margins of the conditions of Eq. 2 (positive where a condition holds), in
/// threshold units, each with its gradient d m / d phi.
struct Margins {
    m: [f64; 9],
    dm: [[f64; N_FEATURES]; 9],
}

const STILL: usize = 0;
const CLOSE: usize = 1;
const OPEN: usize = 2;
const T_ON: usize = 3;
const T_OFF: usize = 4;
const R_ON: usize = 5;
const R_OFF: usize = 6;
const FWD: usize = 7;
const BACK: usize = 8;

/// The conditions each full-taxonomy class needs (Eq. 2 row by row).
const CLASS_CONDITIONS: [&[usize]; N_SCORES] = [
    &[STILL, T_OFF, R_OFF],
    &[CLOSE],
    &[OPEN],
    &[STILL, T_ON, R_OFF, FWD],
    &[STILL, T_ON, R_OFF, BACK],
    &[STILL, T_OFF, R_ON],
    &[STILL, T_ON, R_ON, FWD],
    &[STILL, T_ON, R_ON, BACK],
];

fn margins(t: &Thresholds, phi: &[f64; N_FEATURES], eps: f64) -> Margins {
    let [nx, nr, dw, x1] = *phi;
    let adw = (dw * dw + eps * eps).sqrt();
    let (u, v, d, ad, s) = (nx / t.trans, nr / t.rot, dw / t.grip, adw / t.grip, x1 / t.trans);
    let m = [1.0 - ad, -d - 1.0, d - 1.0, u - 1.0, 1.0 - u, v - 1.0, 1.0 - v, s, -s];
    let (it, ir, ig) = (1.0 / t.trans, 1.0 / t.rot, 1.0 / t.grip);
    let dm = [
        [0.0, 0.0, -dw / adw * ig, 0.0],
        [0.0, 0.0, -ig, 0.0],
        [0.0, 0.0, ig, 0.0],
        [it, 0.0, 0.0, 0.0],
        [-it, 0.0, 0.0, 0.0],
        [0.0, ir, 0.0, 0.0],
        [0.0, -ir, 0.0, 0.0],
        [0.0, 0.0, 0.0, it],
        [0.0, 0.0, 0.0, -it],
    ];
    Margins { m, dm }
}

fn calibrated(
    t: &Thresholds,
    phi: &[f64; N_FEATURES],
    eps: f64,
    f: &mut [f64; N_SCORES],
    jac: &mut [[f64; N_FEATURES]; N_SCORES],
) {
    let mg = margins(t, phi, eps);
    let k = CALIBRATED_SHARPNESS;
    for (c, conds) in CLASS_CONDITIONS.iter().enumerate() {
        // Smooth min: -1/k log sum exp(-k m_i), shifted by the true min for stability;
        // its gradient weights are softmax(-k m).
        let lo = conds.iter().map(|&i| mg.m[i]).fold(f64::INFINITY, f64::min);
        let mut z = 0.0;
        let mut w = [0.0; 4];
        for (j, &i) in conds.iter().enumerate() {
            w[j] = (-k * (mg.m[i] - lo)).exp();
            z += w[j];
        }
        f[c] = lo - z.ln() / k;
        jac[c] = [0.0; N_FEATURES];
        for (j, &i) in conds.iter().enumerate() {
            for (p, d) in jac[c].iter_mut().zip(mg.dm[i]) {
                *p += w[j] / z * d;
            }
        }
    }
}
