//! The eight primitive scores f(a) of Def. 3.2 and a calibrated variant.
//!
//! Both variants are functions of four scalar features of an action,
//! phi = (||x||, ||r||, dw, x1) with dw = w_k - w_{k-1} and x1 the forward component;
//! each returns the scores and their 8 x 4 Jacobian d f / d phi so that the guidance
//! gradient is written by hand (no autograd on the hot path).

use crate::error::{Error, Result};
use crate::labels::primitive::{Taxonomy, Thresholds};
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
/// undershoots the true min by at most ln(3)/K ~= 0.055 < 0.1, so an action farther than
/// 10% of every threshold from every threshold keeps its hard label as the argmax.
const CALIBRATED_SHARPNESS: f64 = 20.0;

/// Sharpness of the push/pull split in units of x1 / tau_trans.
const CALIBRATED_SPLIT: f64 = 50.0;

/// Which score functions to use.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum ScoreVariant {
    /// The paper's eight scores exactly:
    /// (-(|x| + |r| + |dw|), -dw, dw, x1, -x1, |r| - |x|, x1 + |r|, -x1 + |r|).
    Paper,
    /// Scores whose argmax reproduces Eq. 2: each class scores the smooth minimum of
    /// the margins of its conditions, measured in threshold units. A push/pull pair
    /// shares one translation score g and splits it in probability space,
    /// f_push = g + T log sigmoid(k x1 / tau), f_pull = g + T log sigmoid(-k x1 / tau),
    /// so p_push + p_pull = exp(g / T) / Z at every temperature T: merging the pair
    /// (`no_push_pull`) keeps the argmax right.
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

    /// Scores and Jacobian d f / d phi. `eps` smooths |dw| as sqrt(dw^2 + eps^2);
    /// `temperature` is the softmax temperature (only the calibrated split uses it).
    /// Scores of classes outside `taxonomy`'s score set are left as they come.
    pub fn eval(
        &self,
        taxonomy: Taxonomy,
        phi: &[f64; N_FEATURES],
        eps: f64,
        temperature: f64,
        f: &mut [f64; N_SCORES],
        jac: &mut [[f64; N_FEATURES]; N_SCORES],
    ) {
        match self {
            ScoreVariant::Paper => paper(phi, eps, f, jac),
            ScoreVariant::Calibrated(t) => calibrated(t, taxonomy, phi, eps, temperature, f, jac),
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

/// A margin of a condition of Eq. 2 (positive where it holds), in threshold units,
/// with its gradient d m / d phi.
type Margin = (f64, [f64; N_FEATURES]);

const STILL: usize = 0;
const CLOSE: usize = 1;
const OPEN: usize = 2;
const T_ON: usize = 3;
const T_OFF: usize = 4;
const R_ON: usize = 5;
const R_OFF: usize = 6;
/// `no_hybrid` only: "no rotation, or translation dominates" and the mirror.
const T_DOM: usize = 7;
const R_DOM: usize = 8;

/// The conditions each full-taxonomy class needs (Eq. 2 row by row).
/// The push/pull direction is not a condition here: it splits the pair's score.
const CLASS_CONDITIONS: [&[usize]; N_SCORES] = [
    &[STILL, T_OFF, R_OFF],
    &[CLOSE],
    &[OPEN],
    &[STILL, T_ON, R_OFF],
    &[STILL, T_ON, R_OFF],
    &[STILL, T_OFF, R_ON],
    &[STILL, T_ON, R_ON],
    &[STILL, T_ON, R_ON],
];

/// `no_hybrid` sends a hybrid action to the larger of ||x|| / tau_trans and
/// ||r|| / tau_rot, so push, pull and rotation accept it when their part dominates.
const NO_HYBRID_CONDITIONS: [&[usize]; 6] = [
    &[STILL, T_OFF, R_OFF],
    &[CLOSE],
    &[OPEN],
    &[STILL, T_ON, T_DOM],
    &[STILL, T_ON, T_DOM],
    &[STILL, R_ON, R_DOM],
];

/// Classes whose score gets the push (+1) or pull (-1) split.
const SPLIT_SIGN: [f64; N_SCORES] = [0.0, 0.0, 0.0, 1.0, -1.0, 0.0, 1.0, -1.0];

/// Smooth minimum -1/k log sum exp(-k m_i) of margins, with its gradient (weights
/// softmax(-k m)); shifted by the true min for stability.
fn smooth_min(ms: &[Margin], k: f64) -> Margin {
    let lo = ms.iter().map(|m| m.0).fold(f64::INFINITY, f64::min);
    let mut w = [0.0; 3];
    for (wi, m) in w.iter_mut().zip(ms) {
        *wi = (-k * (m.0 - lo)).exp();
    }
    let z: f64 = w[..ms.len()].iter().sum();
    let mut grad = [0.0; N_FEATURES];
    for (wi, m) in w.iter().zip(ms) {
        for (g, d) in grad.iter_mut().zip(m.1) {
            *g += wi / z * d;
        }
    }
    (lo - z.ln() / k, grad)
}

fn negate(m: Margin) -> Margin {
    (-m.0, m.1.map(|v| -v))
}

fn margins(t: &Thresholds, phi: &[f64; N_FEATURES], eps: f64) -> [Margin; 9] {
    let [nx, nr, dw, _] = *phi;
    let adw = (dw * dw + eps * eps).sqrt();
    let (u, v, d, ad) = (nx / t.trans, nr / t.rot, dw / t.grip, adw / t.grip);
    let (it, ir, ig) = (1.0 / t.trans, 1.0 / t.rot, 1.0 / t.grip);
    let t_off = (1.0 - u, [-it, 0.0, 0.0, 0.0]);
    let r_off = (1.0 - v, [0.0, -ir, 0.0, 0.0]);
    let dominance = (u - v, [it, -ir, 0.0, 0.0]);
    let k = CALIBRATED_SHARPNESS;
    // Smooth max(a, b) = -smooth_min(-a, -b).
    let t_dom = negate(smooth_min(&[negate(r_off), negate(dominance)], k));
    let r_dom = negate(smooth_min(&[negate(t_off), dominance], k));
    [
        (1.0 - ad, [0.0, 0.0, -dw / adw * ig, 0.0]),
        (-d - 1.0, [0.0, 0.0, -ig, 0.0]),
        (d - 1.0, [0.0, 0.0, ig, 0.0]),
        negate(t_off),
        t_off,
        negate(r_off),
        r_off,
        t_dom,
        r_dom,
    ]
}

fn calibrated(
    t: &Thresholds,
    taxonomy: Taxonomy,
    phi: &[f64; N_FEATURES],
    eps: f64,
    temperature: f64,
    f: &mut [f64; N_SCORES],
    jac: &mut [[f64; N_FEATURES]; N_SCORES],
) {
    let mg = margins(t, phi, eps);
    let table: &[&[usize]] = match taxonomy {
        Taxonomy::NoHybrid => &NO_HYBRID_CONDITIONS,
        Taxonomy::Full | Taxonomy::NoPushPull => &CLASS_CONDITIONS,
    };
    *f = [f64::NEG_INFINITY; N_SCORES];
    *jac = [[0.0; N_FEATURES]; N_SCORES];
    for (c, conds) in table.iter().enumerate() {
        let mut ms = [(0.0, [0.0; N_FEATURES]); 3];
        for (m, &i) in ms.iter_mut().zip(conds.iter()) {
            *m = mg[i];
        }
        let (v, g) = smooth_min(&ms[..conds.len()], CALIBRATED_SHARPNESS);
        f[c] = v;
        jac[c] = g;
        let sign = SPLIT_SIGN[c];
        if sign != 0.0 {
            // T log sigmoid(sign k s) with s = x1 / tau_trans, written stably.
            let q = sign * CALIBRATED_SPLIT * phi[F_X1] / t.trans;
            f[c] -= temperature * softplus(-q);
            jac[c][F_X1] += temperature * sign * CALIBRATED_SPLIT / t.trans * sigmoid(-q);
        }
    }
}

fn softplus(x: f64) -> f64 {
    x.max(0.0) + (-x.abs()).exp().ln_1p()
}

fn sigmoid(x: f64) -> f64 {
    if x >= 0.0 {
        1.0 / (1.0 + (-x).exp())
    } else {
        let e = x.exp();
        e / (1.0 + e)
    }
}
