//! How often the argmax of the soft distribution agrees with the hard label (Eq. 2),
//! measured on random actions kept away from the thresholds. This is the acceptance
//! measure of the calibrated scores (>= 99%) and a report figure for the paper's.

use crate::error::Result;
use crate::labels::layout::GripperConvention;
use crate::labels::primitive::{hard_label, project_label, Thresholds};
use crate::labels::soft::{soft_distribution, SoftConfig};
use crate::rng::Rng;
use crate::shape::ChunkShape;

/// Random actions whose ||x|| / tau_trans, ||r|| / tau_rot and |dw| / tau_w each lie
/// in [0, 3] but farther than `margin` (relative) from 1, in a random direction, with
/// a random previous width; returns the fraction whose soft argmax equals the hard label
/// under `cfg`'s taxonomy.
pub fn label_agreement(cfg: &SoftConfig, thr: &Thresholds, n: usize, margin: f64, seed: u64) -> Result<f64> {
    cfg.validate()?;
    let layout = &cfg.layout;
    let mut rng = Rng::new(seed);
    let ratio = |rng: &mut Rng| loop {
        let u = 3.0 * rng.uniform();
        if (u - 1.0).abs() > margin {
            return u;
        }
    };
    let mut hits = 0usize;
    let c = cfg.n_classes();
    let mut action = vec![0.0; layout.dim];
    for _ in 0..n {
        let u = ratio(&mut rng);
        let v = ratio(&mut rng);
        let d = ratio(&mut rng) * if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
        let dirx = unit(&mut rng);
        let dirr = unit(&mut rng);
        let prev_w = rng.uniform();
        for i in 0..3 {
            action[layout.translation[i]] = dirx[i] * u * thr.trans;
            if let Some(rot) = layout.rotation {
                action[rot[i]] = dirr[i] * v * thr.rot;
            }
        }
        let w = prev_w + d * thr.grip;
        action[layout.gripper] = match layout.gripper_convention {
            GripperConvention::ClosePositive => 1.0 - 2.0 * w,
            GripperConvention::Width => w,
        };
        let full = hard_label(layout, thr, &action, prev_w);
        let want = project_label(cfg.taxonomy, layout, thr, &action, full);
        let shape = ChunkShape { batch: 1, horizon: 1, dim: layout.dim };
        let p = soft_distribution(cfg, shape, &action, &[prev_w])?;
        let got = (0..c).fold(0, |best, j| if p[j] > p[best] { j } else { best });
        hits += usize::from(got == want);
    }
    Ok(hits as f64 / n.max(1) as f64)
}

fn unit(rng: &mut Rng) -> [f64; 3] {
    loop {
        let v = [rng.normal(), rng.normal(), rng.normal()];
        let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        if n > 1e-6 {
            return v.map(|c| c / n);
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::labels::layout::ActionLayout;
    use crate::labels::primitive::Taxonomy;
    use crate::labels::scores::ScoreVariant;
    use super::*;

    #[test]
    fn calibrated_scores_reproduce_the_hard_labels() {
        let thr = Thresholds::new(0.2, 0.15, 0.1).unwrap();
        for g in [GripperConvention::ClosePositive, GripperConvention::Width] {
            for tax in [Taxonomy::Full, Taxonomy::NoPushPull, Taxonomy::NoHybrid] {
                for temperature in [0.05, 1.0] {
                    let cal = SoftConfig::new(ActionLayout::with_gripper(g), tax, ScoreVariant::Calibrated(thr), temperature).unwrap();
                    let a = label_agreement(&cal, &thr, 20_000, 0.1, 1).unwrap();
                    assert!(a >= 0.99, "{g:?} {tax:?} T={temperature}: calibrated agreement {a}");
                }
            }
        }
    }

    #[test]
    fn paper_scores_disagree_often() {
        // The paper's scores ignore the thresholds, so their argmax is not Eq. 2: this
        // is why the calibrated variant exists (the figure is reported, not a goal).
        let thr = Thresholds::new(0.2, 0.15, 0.1).unwrap();
        let paper = SoftConfig::new(ActionLayout::default(), Taxonomy::Full, ScoreVariant::Paper, 1.0).unwrap();
        let a = label_agreement(&paper, &thr, 20_000, 0.1, 1).unwrap();
        assert!(a < 0.9, "paper agreement {a}");
    }
}
