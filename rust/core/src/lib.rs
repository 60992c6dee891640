//! prigo-core: the math of PriGo primitive guidance (Eq. 2, Def. 3.2, Eq. primdf /
//! primfp) and the samplers it plugs into, in pure Rust with no Python.
//!
//! - [`primitive`]: primitive ids, taxonomies, thresholds, action layout, hard labels.
//! - [`scores`], [`soft`]: soft classification and the guidance loss with its gradient.
//! - [`schedule`], [`ddpm`], [`ddim`], [`flow`], [`sampler`], [`guidance`]: samplers.
//! - [`pose`]: absolute end-effector poses to delta actions.
//! - [`stepping`]: robosuite's OSC_POSE control step run natively on MuJoCo.

pub mod agreement;
pub mod ddim;
pub mod ddpm;
pub mod error;
pub mod fastmath;
pub mod flow;
pub mod guidance;
pub mod nn;
pub mod pose;
pub mod primitive;
pub mod records;
pub mod rng;
pub mod sampler;
pub mod schedule;
pub mod scores;
pub mod soft;
pub mod stats;
pub mod stepping;
pub mod tables;

pub use error::{Error, Result};
