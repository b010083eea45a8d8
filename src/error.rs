//! The error type of the core crate.
//!
//! Every fallible operation returns [`Result`]. Variants are grouped so that
//! the Python bindings can map each to one exception class: bad input of any
//! kind becomes a `ValueError` subclass there, I/O failures an `OSError`.

use std::fmt;

/// Errors raised by spikemap.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A parameter is out of its valid range (non-positive dimension,
    /// resolution, time constant, ...).
    #[error("invalid parameter `{name}`: {reason}")]
    InvalidParameter {
        /// Parameter name as the user spells it.
        name: &'static str,
        /// What is wrong with the value.
        reason: String,
    },
    /// An array has the wrong shape, or two arrays disagree in length.
    #[error("shape mismatch: {0}")]
    Shape(String),
    /// Coordinates contain NaN or infinite values.
    #[error("{count} non-finite value(s) (NaN or inf) in `{name}`")]
    NonFinite {
        /// Which input held them.
        name: &'static str,
        /// How many values were non-finite.
        count: usize,
    },
    /// A label other than 0 (free) or 1 (occupied).
    #[error("labels must be 0 (free) or 1 (occupied); found {value} at index {index}")]
    InvalidLabel {
        /// Position of the first offending label.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// An index (neuron, population, cell) is out of range.
    #[error("index out of range: {0}")]
    IndexOutOfRange(String),
    /// A saved state file is corrupt, truncated, of another kind or of an
    /// unsupported format version.
    #[error("corrupt or incompatible state file: {0}")]
    StateFormat(String),
    /// An operating-system I/O error.
    #[error("I/O error: {0}")]
    Io(#[from] std::io::Error),
}

/// Shorthand for `std::result::Result<T, spikemap::Error>`.
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// Builds an [`Error::InvalidParameter`].
    pub fn param(name: &'static str, reason: impl fmt::Display) -> Self {
        Error::InvalidParameter {
            name,
            reason: reason.to_string(),
        }
    }
}

/// Checks that `value` is finite and strictly positive.
pub fn require_positive(name: &'static str, value: f64) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(Error::param(
            name,
            format!("must be finite and > 0, got {value}"),
        ))
    }
}

/// Checks that `value` is finite and not negative.
pub fn require_non_negative(name: &'static str, value: f64) -> Result<()> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(Error::param(
            name,
            format!("must be finite and >= 0, got {value}"),
        ))
    }
}

/// Checks that every value is finite ([`Error::NonFinite`] with the count
/// of those that are not).
pub fn require_finite(name: &'static str, values: &[f64]) -> Result<()> {
    let count = values.iter().filter(|v| !v.is_finite()).count();
    if count > 0 {
        return Err(Error::NonFinite { name, count });
    }
    Ok(())
}

/// Checks that a probability lies in [0, 1].
pub fn require_probability(name: &'static str, value: f64) -> Result<()> {
    if (0.0..=1.0).contains(&value) {
        Ok(())
    } else {
        Err(Error::param(
            name,
            format!("must lie in [0, 1], got {value}"),
        ))
    }
}
