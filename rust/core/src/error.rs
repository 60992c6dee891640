//! Errors of the core. Each variant maps onto one Python class in
//! `prigo_harness.errors` (the bindings do the mapping; see `rust/py/src/errors.rs`).

use thiserror::Error;

/// Every fallible core function returns this error.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum Error {
    /// An invalid option: unknown name, non-positive threshold, bad range.
    #[error("{0}")]
    Config(String),
    /// An array of the wrong shape.
    #[error("{what}: expected shape {expected}, got {got}")]
    Shape {
        what: String,
        expected: String,
        got: String,
    },
    /// A NaN or infinite value.
    #[error("{what} contains a non-finite value ({value}) at flat index {index}")]
    NonFinite {
        what: String,
        index: usize,
        value: f64,
    },
    /// A records file that cannot be read, parsed or written.
    #[error("records: {0}")]
    Records(String),
    /// A denoiser (native network or foreign callback) failed.
    #[error("denoiser failed at step {step} (t = {t}): {message}")]
    Denoiser { step: usize, t: f64, message: String },
    /// A checkpoint that cannot be read, written or used (missing, truncated, corrupt,
    /// another format or architecture), or a network that fails on its weights.
    #[error("checkpoint: {0}")]
    Checkpoint(String),
    /// The simulator cannot be driven: a MuJoCo library that does not load or does not
    /// match the Python package, or a model the native step does not support.
    #[error("simulation: {0}")]
    Simulation(String),
}

/// Result alias of the core.
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// Shorthand for a configuration error.
    pub fn config(msg: impl Into<String>) -> Self {
        Error::Config(msg.into())
    }

    /// Shorthand for a shape error.
    pub fn shape(what: impl Into<String>, expected: impl Into<String>, got: impl Into<String>) -> Self {
        Error::Shape {
            what: what.into(),
            expected: expected.into(),
            got: got.into(),
        }
    }

    /// Error for an option name that is not one of `valid`.
    pub fn unknown(kind: &str, got: &str, valid: &[&str]) -> Self {
        Error::Config(format!("unknown {kind} {got:?}; valid: {}", valid.join(", ")))
    }
}

/// Fails with [`Error::NonFinite`] naming the first NaN or infinity in `values`.
pub fn check_finite(what: &str, values: &[f64]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(index) => Err(Error::NonFinite {
            what: what.to_string(),
            index,
            value: values[index],
        }),
    }
}

/// Fails unless `value` is finite and strictly positive.
pub fn check_positive(what: &str, value: f64) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(Error::config(format!("{what} must be finite and > 0, got {value}")))
    }
}
