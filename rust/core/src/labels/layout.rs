//! Where translation, rotation and gripper sit in an action vector, and how the
//! gripper entry maps to a width. Split from the labels because the soft scores, the
//! guidance and the checkpoints read a layout without needing Eq. 2.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// How the gripper entry of an action maps to a gripper width w.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GripperConvention {
    /// LIBERO / robosuite: g in [-1, 1], +1 closes, so w = (1 - g) / 2.
    ClosePositive,
    /// The entry is the width itself, w = g in [0, 1].
    Width,
}

impl GripperConvention {
    pub const NAMES: [&'static str; 2] = ["close_positive", "width"];

    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "close_positive" => Ok(GripperConvention::ClosePositive),
            "width" => Ok(GripperConvention::Width),
            _ => Err(Error::unknown("gripper convention", name, &Self::NAMES)),
        }
    }

    /// Width w from the gripper entry g.
    #[inline]
    pub fn width(self, g: f64) -> f64 {
        match self {
            GripperConvention::ClosePositive => 0.5 * (1.0 - g),
            GripperConvention::Width => g,
        }
    }

    /// dw/dg.
    #[inline]
    pub fn dwidth(self) -> f64 {
        match self {
            GripperConvention::ClosePositive => -0.5,
            GripperConvention::Width => 1.0,
        }
    }
}

/// Where translation, rotation and gripper live in an action vector.
///
/// A layout without rotation (`rotation: None`, e.g. Meta-World's 4-D xyz delta +
/// gripper effort) reads every action's rotation as zero: the rotation classes
/// (rotation, push+rotation, pull+rotation and their merged forms) can then never be a
/// hard label, and the soft distribution and PANet give them probability exactly 0
/// (see [`Taxonomy::class_possible`](crate::labels::primitive::Taxonomy::class_possible)).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActionLayout {
    /// Action dimension A (4 or more without rotation, 7 or more with it).
    pub dim: usize,
    /// Indices of the translation delta (dx, dy, dz).
    pub translation: [usize; 3],
    /// Indices of the axis-angle rotation delta; `None` when the action has none.
    /// Serialized as `null`; a checkpoint written before this option reads as `Some`.
    #[serde(default)]
    pub rotation: Option<[usize; 3]>,
    /// Index of the gripper entry.
    pub gripper: usize,
    /// Which translation component (0, 1 or 2) is "forward"; positive = push.
    pub forward: usize,
    pub gripper_convention: GripperConvention,
}

impl Default for ActionLayout {
    /// LIBERO's layout: (dx, dy, dz, droll, dpitch, dyaw, gripper), forward = +x.
    fn default() -> Self {
        ActionLayout {
            dim: 7,
            translation: [0, 1, 2],
            rotation: Some([3, 4, 5]),
            gripper: 6,
            forward: 0,
            gripper_convention: GripperConvention::ClosePositive,
        }
    }
}

impl ActionLayout {
    /// Names of [`ActionLayout::preset`].
    pub const PRESETS: [&'static str; 2] = ["libero", "metaworld"];

    /// Meta-World's layout: (dx, dy, dz, effort), no rotation; the effort is +1 to close
    /// (so `close_positive`, w = (1 - g) / 2, which matches the observed finger opening
    /// obs[3] in [0, 1] once the fingers have settled); forward = +y, away from the
    /// Sawyer's base (Meta-World's tables extend along +y).
    pub fn metaworld() -> Self {
        ActionLayout {
            dim: 4,
            translation: [0, 1, 2],
            rotation: None,
            gripper: 3,
            forward: 1,
            gripper_convention: GripperConvention::ClosePositive,
        }
    }

    /// A named layout: `libero` (the default) or `metaworld`.
    pub fn preset(name: &str) -> Result<Self> {
        match name {
            "libero" => Ok(ActionLayout::default()),
            "metaworld" => Ok(ActionLayout::metaworld()),
            _ => Err(Error::unknown("action layout preset", name, &Self::PRESETS)),
        }
    }

    /// Whether the action carries a rotation delta.
    #[inline]
    pub fn has_rotation(&self) -> bool {
        self.rotation.is_some()
    }

    /// The default layout with another gripper convention.
    pub fn with_gripper(gripper_convention: GripperConvention) -> Self {
        ActionLayout {
            gripper_convention,
            ..Default::default()
        }
    }

    /// Checks that indices are in range and pairwise distinct.
    pub fn validate(&self) -> Result<()> {
        let mut idx: Vec<usize> = self.translation.iter().chain(self.rotation.iter().flatten()).copied().collect();
        idx.push(self.gripper);
        if let Some(bad) = idx.iter().find(|&&i| i >= self.dim) {
            return Err(Error::config(format!(
                "action layout index {bad} is out of range for action dim {}",
                self.dim
            )));
        }
        let mut sorted = idx.clone();
        sorted.sort_unstable();
        sorted.dedup();
        if sorted.len() != idx.len() {
            return Err(Error::config(format!("action layout indices must be distinct, got {idx:?}")));
        }
        if self.forward > 2 {
            return Err(Error::config(format!(
                "forward must name a translation component 0, 1 or 2, got {}",
                self.forward
            )));
        }
        Ok(())
    }

    /// Translation delta of one action row.
    #[inline]
    pub fn x(&self, a: &[f64]) -> [f64; 3] {
        self.translation.map(|i| a[i])
    }

    /// Rotation delta of one action row (zero without rotation dimensions).
    #[inline]
    pub fn r(&self, a: &[f64]) -> [f64; 3] {
        match self.rotation {
            Some(r) => r.map(|i| a[i]),
            None => [0.0; 3],
        }
    }

    /// Gripper width of one action row.
    #[inline]
    pub fn width(&self, a: &[f64]) -> f64 {
        self.gripper_convention.width(a[self.gripper])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn width_conventions() {
        assert_eq!(GripperConvention::ClosePositive.width(-1.0), 1.0);
        assert_eq!(GripperConvention::ClosePositive.width(1.0), 0.0);
        assert_eq!(GripperConvention::Width.width(0.3), 0.3);
        assert!(GripperConvention::parse("open_positive").is_err());
    }

    #[test]
    fn metaworld_layout_has_no_rotation() {
        let l = ActionLayout::preset("metaworld").unwrap();
        l.validate().unwrap();
        assert_eq!((l.dim, l.gripper, l.forward, l.rotation), (4, 3, 1, None));
        assert_eq!(l.r(&[0.3, 0.2, 0.1, 1.0]), [0.0; 3]);
        assert_eq!(l.x(&[0.3, 0.2, 0.1, 1.0]), [0.3, 0.2, 0.1]);
        assert!(matches!(ActionLayout::preset("franka"), Err(Error::Config(m)) if m.contains("metaworld")));
    }

    #[test]
    fn serialized_rotation_round_trips() {
        let d = ActionLayout::default();
        let json = serde_json::to_string(&d).unwrap();
        assert!(json.contains("\"rotation\":[3,4,5]"), "{json}");
        assert_eq!(serde_json::from_str::<ActionLayout>(&json).unwrap(), d);
        let m = ActionLayout::metaworld();
        let json = serde_json::to_string(&m).unwrap();
        assert!(json.contains("\"rotation\":null"), "{json}");
        assert_eq!(serde_json::from_str::<ActionLayout>(&json).unwrap(), m);
        // A layout over 4 values cannot hold a rotation.
        let bad = ActionLayout { rotation: Some([3, 4, 5]), ..ActionLayout::metaworld() };
        assert!(matches!(bad.validate(), Err(Error::Config(_))));
    }
}
