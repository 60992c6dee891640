//! prigo-core: the math of PriGo primitive guidance (Eq. 2, Def. 3.2, Eq. primdf /
//! primfp) and the samplers it plugs into, in pure Rust with no Python.
//!
//! - [`labels`]: primitive ids, taxonomies, thresholds, the action layout, hard labels
//!   (Eq. 2), the soft scores (Def. 3.2) and the guidance loss with its gradient.
//! - [`sampling`]: noise schedules, DDPM, DDIM and flow Euler, the shared sampling loop
//!   and the guided update.
//! - [`shape`]: chunk shapes and the normalized-to-physical map both of the above use.
//! - [`report`]: the episode-record schema, statistics and result tables.
//! - [`nn`]: the native reference policies and PANet (candle).
//! - [`pose`]: absolute end-effector poses to delta actions.
//! - [`stepping`]: robosuite's OSC_POSE control step run natively on MuJoCo.
//!
//! Dependencies point one way: `labels` uses `shape`; `sampling` uses `labels` (the
//! guidance objective) and `shape`; `report` uses `labels`; `nn` uses all three.

pub mod error;
pub mod fastmath;
pub mod labels;
pub mod nn;
pub mod pose;
pub mod report;
pub mod rng;
pub mod sampling;
pub mod shape;
pub mod stepping;

pub use error::{Error, Result};
