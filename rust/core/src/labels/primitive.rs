//! Primitive ids, taxonomies, thresholds and the hard labels of the paper's Eq. 2.

use crate::error::{check_finite, check_positive, Error, Result};
use crate::labels::layout::ActionLayout;
use serde::{Deserialize, Serialize};

/// The eight primitives of the full taxonomy, with the paper's ids.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[repr(u8)]
pub enum Primitive {
    Idle = 0,
    Grasp = 1,
    Release = 2,
    Push = 3,
    Pull = 4,
    Rotation = 5,
    PushRotation = 6,
    PullRotation = 7,
}

impl Primitive {
    /// All primitives in id order.
    pub const ALL: [Primitive; 8] = [
        Primitive::Idle,
        Primitive::Grasp,
        Primitive::Release,
        Primitive::Push,
        Primitive::Pull,
        Primitive::Rotation,
        Primitive::PushRotation,
        Primitive::PullRotation,
    ];
}

/// Which primitive set a label or a distribution lives in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Taxonomy {
    /// The paper's eight primitives.
    Full,
    /// Ablation "w/o push/pull": push and pull merge into one translation class.
    NoPushPull,
    /// Ablation "w/o hybrid primitives": push+rotation and pull+rotation are dropped.
    NoHybrid,
}

impl Taxonomy {
    pub const NAMES: [&'static str; 3] = ["full", "no_push_pull", "no_hybrid"];

    /// Whether class `class` can occur under `layout`: every class where the layout has
    /// rotation, and no rotation class where it has none.
    pub fn class_possible(self, layout: &ActionLayout, class: usize) -> bool {
        layout.has_rotation() || !self.class_names()[class].contains("rotation")
    }

    /// The ids of the classes that can occur under `layout` (what a placebo target draws
    /// from: a class no action can carry would be no primitive at all).
    pub fn possible_classes(self, layout: &ActionLayout) -> Vec<usize> {
        (0..self.n_classes()).filter(|c| self.class_possible(layout, *c)).collect()
    }

    /// Parses a taxonomy name; the error lists the valid names.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "full" => Ok(Taxonomy::Full),
            "no_push_pull" => Ok(Taxonomy::NoPushPull),
            "no_hybrid" => Ok(Taxonomy::NoHybrid),
            _ => Err(Error::unknown("taxonomy", name, &Self::NAMES)),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Taxonomy::Full => "full",
            Taxonomy::NoPushPull => "no_push_pull",
            Taxonomy::NoHybrid => "no_hybrid",
        }
    }

    /// Number of classes C.
    pub fn n_classes(self) -> usize {
        match self {
            Taxonomy::Full => 8,
            Taxonomy::NoPushPull | Taxonomy::NoHybrid => 6,
        }
    }

    /// Class names in id order.
    pub fn class_names(self) -> &'static [&'static str] {
        match self {
            Taxonomy::Full => &[
                "idle",
                "grasp",
                "release",
                "push",
                "pull",
                "rotation",
                "push+rotation",
                "pull+rotation",
            ],
            Taxonomy::NoPushPull => &[
                "idle",
                "grasp",
                "release",
                "translate",
                "rotation",
                "translate+rotation",
            ],
            Taxonomy::NoHybrid => &["idle", "grasp", "release", "push", "pull", "rotation"],
        }
    }

    /// For `NoPushPull`, the merged class of each full-taxonomy class (soft
    /// probabilities of the merged classes are sums of their members').
    pub(crate) const PUSH_PULL_MERGE: [usize; 8] = [0, 1, 2, 3, 3, 4, 5, 5];
}

/// The thresholds tau_trans, tau_rot, tau_w of Eq. 2, in physical action units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Thresholds {
    pub trans: f64,
    pub rot: f64,
    pub grip: f64,
}

impl Thresholds {
    /// Checked constructor: every threshold must be finite and > 0.
    pub fn new(trans: f64, rot: f64, grip: f64) -> Result<Self> {
        check_positive("threshold trans", trans)?;
        check_positive("threshold rot", rot)?;
        check_positive("threshold grip", grip)?;
        Ok(Thresholds { trans, rot, grip })
    }
}

#[inline]
pub(crate) fn norm3(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// Hard label of one action in the full taxonomy (Eq. 2).
///
/// Conventions where the paper is loose:
/// - grasp / release are decided first, by the width change alone (the paper's
///   grasp/release rows carry no condition on x or r);
/// - the tie x1 = 0 with ||x|| >= tau_trans counts as push (Eq. 2 leaves it open);
/// - `prev_width` is the width of the previous action (the caller decides what that is
///   for a trajectory's first action; see [`hard_labels`]).
pub fn hard_label(layout: &ActionLayout, thr: &Thresholds, action: &[f64], prev_width: f64) -> Primitive {
    let dw = layout.width(action) - prev_width;
    if -dw >= thr.grip {
        return Primitive::Grasp;
    }
    if dw >= thr.grip {
        return Primitive::Release;
    }
    let x = layout.x(action);
    let translating = norm3(x) >= thr.trans;
    let rotating = norm3(layout.r(action)) >= thr.rot;
    let forward = x[layout.forward] >= 0.0;
    match (translating, rotating, forward) {
        (false, false, _) => Primitive::Idle,
        (false, true, _) => Primitive::Rotation,
        (true, false, true) => Primitive::Push,
        (true, false, false) => Primitive::Pull,
        (true, true, true) => Primitive::PushRotation,
        (true, true, false) => Primitive::PullRotation,
    }
}

/// Maps a full-taxonomy label of `action` into `taxonomy`.
///
/// `NoHybrid` sends a hybrid label to whichever part is larger relative to its
/// threshold, ||x|| / tau_trans against ||r|| / tau_rot; a tie goes to translation.
pub fn project_label(
    taxonomy: Taxonomy,
    layout: &ActionLayout,
    thr: &Thresholds,
    action: &[f64],
    full: Primitive,
) -> usize {
    let id = full as usize;
    match taxonomy {
        Taxonomy::Full => id,
        Taxonomy::NoPushPull => Taxonomy::PUSH_PULL_MERGE[id],
        Taxonomy::NoHybrid => match full {
            Primitive::PushRotation | Primitive::PullRotation => {
                let t = norm3(layout.x(action)) / thr.trans;
                let r = norm3(layout.r(action)) / thr.rot;
                if t >= r {
                    if full == Primitive::PushRotation {
                        Primitive::Push as usize
                    } else {
                        Primitive::Pull as usize
                    }
                } else {
                    Primitive::Rotation as usize
                }
            }
            _ => id,
        },
    }
}

/// Hard labels of `batch` trajectories of `t` actions each (row-major B x T x A).
///
/// `prev_width[b]` is the width before trajectory b's first action; `None` means the
/// first action's own width (a recorded trajectory: its first action changes nothing).
/// Inside a sampled chunk the caller passes the last executed action's width.
pub fn hard_labels(
    layout: &ActionLayout,
    thr: &Thresholds,
    taxonomy: Taxonomy,
    actions: &[f64],
    batch: usize,
    t: usize,
    prev_width: Option<&[f64]>,
) -> Result<Vec<u8>> {
    layout.validate()?;
    let a = layout.dim;
    if actions.len() != batch * t * a {
        return Err(Error::shape("actions", format!("({batch}, {t}, {a})"), format!("{} values", actions.len())));
    }
    check_finite("actions", actions)?;
    if let Some(pw) = prev_width {
        if pw.len() != batch {
            return Err(Error::shape("prev_width", format!("({batch},)"), format!("({},)", pw.len())));
        }
        check_finite("prev_width", pw)?;
    }
    let mut out = Vec::with_capacity(batch * t);
    for b in 0..batch {
        let traj = &actions[b * t * a..(b + 1) * t * a];
        let mut prev = match prev_width {
            Some(pw) => pw[b],
            None if t > 0 => layout.width(&traj[..a]),
            None => 0.0,
        };
        for k in 0..t {
            let act = &traj[k * a..(k + 1) * a];
            let full = hard_label(layout, thr, act, prev);
            out.push(project_label(taxonomy, layout, thr, act, full) as u8);
            prev = layout.width(act);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn thr() -> Thresholds {
        Thresholds::new(0.1, 0.1, 0.1).unwrap()
    }

    fn act(x: [f64; 3], r: [f64; 3], g: f64) -> Vec<f64> {
        vec![x[0], x[1], x[2], r[0], r[1], r[2], g]
    }

    fn label(a: &[f64], prev_g: f64) -> Primitive {
        let l = ActionLayout::default();
        hard_label(&l, &thr(), a, l.gripper_convention.width(prev_g))
    }

    #[test]
    fn eq2_cases() {
        let z = [0.0; 3];
        assert_eq!(label(&act(z, z, -1.0), -1.0), Primitive::Idle);
        // Closing (g -1 -> +1) shrinks the width: grasp, whatever x and r do.
        assert_eq!(label(&act([0.5, 0.0, 0.0], [0.5, 0.0, 0.0], 1.0), -1.0), Primitive::Grasp);
        assert_eq!(label(&act(z, z, -1.0), 1.0), Primitive::Release);
        assert_eq!(label(&act([0.2, 0.0, 0.0], z, -1.0), -1.0), Primitive::Push);
        assert_eq!(label(&act([-0.2, 0.0, 0.0], z, -1.0), -1.0), Primitive::Pull);
        assert_eq!(label(&act(z, [0.0, 0.0, 0.3], -1.0), -1.0), Primitive::Rotation);
        assert_eq!(label(&act([0.2, 0.0, 0.0], [0.0, 0.3, 0.0], -1.0), -1.0), Primitive::PushRotation);
        assert_eq!(label(&act([-0.2, 0.0, 0.0], [0.0, 0.3, 0.0], -1.0), -1.0), Primitive::PullRotation);
    }

    #[test]
    fn vertical_move_tie_is_push() {
        assert_eq!(label(&act([0.0, 0.0, -0.5], [0.0; 3], 0.0), 0.0), Primitive::Push);
    }

    #[test]
    fn thresholds_are_inclusive() {
        // ||x|| = tau exactly translates; a width change of exactly tau_w grasps.
        assert_eq!(label(&act([0.1, 0.0, 0.0], [0.0; 3], 0.0), 0.0), Primitive::Push);
        // g 0 -> 0.5 closes by exactly 0.25 in width.
        let l = ActionLayout::default();
        let t = Thresholds::new(0.1, 0.1, 0.25).unwrap();
        assert_eq!(hard_label(&l, &t, &act([0.0; 3], [0.0; 3], 0.5), 0.5), Primitive::Grasp);
    }

    #[test]
    fn first_action_keeps_its_own_width() {
        let l = ActionLayout::default();
        let a = act([0.0; 3], [0.0; 3], 1.0);
        let labels = hard_labels(&l, &thr(), Taxonomy::Full, &a, 1, 1, None).unwrap();
        assert_eq!(labels, vec![0]);
        let labels = hard_labels(&l, &thr(), Taxonomy::Full, &a, 1, 1, Some(&[1.0])).unwrap();
        assert_eq!(labels, vec![1]);
    }

    #[test]
    fn previous_width_chains_inside_a_trajectory() {
        let l = ActionLayout::default();
        let mut a = act([0.0; 3], [0.0; 3], -1.0);
        a.extend(act([0.0; 3], [0.0; 3], 1.0));
        a.extend(act([0.0; 3], [0.0; 3], 1.0));
        a.extend(act([0.0; 3], [0.0; 3], -1.0));
        let labels = hard_labels(&l, &thr(), Taxonomy::Full, &a, 1, 4, None).unwrap();
        assert_eq!(labels, vec![0, 1, 0, 2]);
    }

    #[test]
    fn taxonomies_project() {
        let l = ActionLayout::default();
        let t = thr();
        let pull = act([-0.2, 0.0, 0.0], [0.0; 3], -1.0);
        let hyb_t = act([-0.5, 0.0, 0.0], [0.0, 0.2, 0.0], -1.0);
        let hyb_r = act([0.2, 0.0, 0.0], [0.0, 0.5, 0.0], -1.0);
        let w = l.width(&pull);
        let lab = |tax, a: &Vec<f64>| project_label(tax, &l, &t, a, hard_label(&l, &t, a, w));
        assert_eq!(lab(Taxonomy::NoPushPull, &pull), 3);
        assert_eq!(lab(Taxonomy::NoPushPull, &hyb_t), 5);
        assert_eq!(lab(Taxonomy::NoHybrid, &hyb_t), Primitive::Pull as usize);
        assert_eq!(lab(Taxonomy::NoHybrid, &hyb_r), Primitive::Rotation as usize);
        for tax in [Taxonomy::Full, Taxonomy::NoPushPull, Taxonomy::NoHybrid] {
            assert_eq!(tax.class_names().len(), tax.n_classes());
            assert_eq!(Taxonomy::parse(tax.name()).unwrap(), tax);
        }
    }

    #[test]
    fn without_rotation_no_rotation_class_occurs() {
        // Meta-World: (dx, dy, dz, effort), forward = +y, effort +1 closes.
        let l = ActionLayout::metaworld();
        let t = thr();
        let open = ActionLayout::metaworld().gripper_convention.width(-1.0);
        let lab = |tax, a: &[f64]| project_label(tax, &l, &t, a, hard_label(&l, &t, a, open));
        let cases: [(&[f64], [usize; 3]); 6] = [
            (&[0.0, 0.0, 0.0, -1.0], [0, 0, 0]),
            (&[0.5, 0.0, 0.0, 1.0], [1, 1, 1]),
            (&[0.0, 0.3, 0.0, -1.0], [3, 3, 3]),
            (&[0.0, -0.3, 0.0, -1.0], [4, 3, 4]),
            // Sideways or vertical only: the forward component is 0, so push (Eq. 2's tie).
            (&[0.3, 0.0, 0.0, -1.0], [3, 3, 3]),
            (&[0.0, 0.0, -0.3, -1.0], [3, 3, 3]),
        ];
        for (a, want) in cases {
            assert_eq!([lab(Taxonomy::Full, a), lab(Taxonomy::NoPushPull, a), lab(Taxonomy::NoHybrid, a)], want, "{a:?}");
        }
        // Release from closed; and no action at all, however large, is a rotation class.
        assert_eq!(hard_label(&l, &t, &[0.0, 0.0, 0.0, -1.0], 0.0), Primitive::Release);
        let mut rng = crate::rng::Rng::new(7);
        let acts: Vec<f64> = (0..4000).map(|_| 2.0 * rng.uniform() - 1.0).collect();
        for tax in [Taxonomy::Full, Taxonomy::NoPushPull, Taxonomy::NoHybrid] {
            let labels = hard_labels(&l, &t, tax, &acts, 10, 100, None).unwrap();
            assert!(labels.iter().all(|&c| tax.class_possible(&l, c as usize)), "{tax:?}");
        }
        // full: idle grasp release push pull; no_push_pull: idle grasp release translate;
        // no_hybrid: idle grasp release push pull.
        let possible = |tax: Taxonomy| tax.possible_classes(&l).len();
        assert_eq!([possible(Taxonomy::Full), possible(Taxonomy::NoPushPull), possible(Taxonomy::NoHybrid)], [5, 4, 5]);
        assert_eq!(Taxonomy::Full.possible_classes(&ActionLayout::default()), (0..8).collect::<Vec<_>>());
        assert_eq!(Taxonomy::NoPushPull.possible_classes(&l), vec![0, 1, 2, 3]);
        // no_hybrid equals full when no hybrid can occur.
        let full = hard_labels(&l, &t, Taxonomy::Full, &acts, 10, 100, None).unwrap();
        assert_eq!(full, hard_labels(&l, &t, Taxonomy::NoHybrid, &acts, 10, 100, None).unwrap());
    }

    #[test]
    fn bad_input_is_typed() {
        assert!(matches!(Thresholds::new(0.0, 0.1, 0.1), Err(Error::Config(_))));
        assert!(matches!(Thresholds::new(0.1, f64::NAN, 0.1), Err(Error::Config(_))));
        assert!(matches!(Taxonomy::parse("fulll"), Err(Error::Config(m)) if m.contains("no_hybrid")));
        let l = ActionLayout::default();
        let mut a = act([0.0; 3], [0.0; 3], 0.0);
        assert!(matches!(hard_labels(&l, &thr(), Taxonomy::Full, &a, 1, 2, None), Err(Error::Shape { .. })));
        a[2] = f64::INFINITY;
        assert!(matches!(
            hard_labels(&l, &thr(), Taxonomy::Full, &a, 1, 1, None),
            Err(Error::NonFinite { index: 2, .. })
        ));
        let bad = ActionLayout { gripper: 0, ..Default::default() };
        assert!(matches!(bad.validate(), Err(Error::Config(_))));
    }
}
