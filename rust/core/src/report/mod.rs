//! From episodes to results: the versioned record schema the runner writes, the
//! statistics the tables and the nightly trend use, and the tables themselves.

pub mod family;
pub mod power;
pub mod records;
pub mod stats;
pub mod tables;
