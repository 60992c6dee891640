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
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActionLayout {
    /// Action dimension A (at least 7).
    pub dim: usize,
    /// Indices of the translation delta (dx, dy, dz).
    pub translation: [usize; 3],
    /// Indices of the axis-angle rotation delta.
    pub rotation: [usize; 3],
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
            rotation: [3, 4, 5],
            gripper: 6,
            forward: 0,
            gripper_convention: GripperConvention::ClosePositive,
        }
    }
}

impl ActionLayout {
    /// The default layout with another gripper convention.
    pub fn with_gripper(gripper_convention: GripperConvention) -> Self {
        ActionLayout {
            gripper_convention,
            ..Default::default()
        }
    }

    /// Checks that indices are in range and pairwise distinct.
    pub fn validate(&self) -> Result<()> {
        let mut idx: Vec<usize> = self.translation.iter().chain(&self.rotation).copied().collect();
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

    /// Rotation delta of one action row.
    #[inline]
    pub fn r(&self, a: &[f64]) -> [f64; 3] {
        self.rotation.map(|i| a[i])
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
}
