//! The runtime half of `#[guarded]` (see `spikemap-python-macros`): panics
//! become `InternalError`, integer overflow in arguments an
//! `InvalidParameterError`.

use crate::errors::{internal_error, invalid_parameter};
use pyo3::conversion::FromPyObjectOwned;
use pyo3::exceptions::PyOverflowError;
use pyo3::prelude::*;
use std::panic::{catch_unwind, AssertUnwindSafe};

/// Runs a binding body; a panic inside it becomes `spikemap.InternalError`
/// with the panic message. The state of the object a panicking method was
/// working on is unspecified afterwards (the panic is a bug to report, the
/// error only keeps the interpreter alive and the exception catchable).
pub fn call<T>(body: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    match catch_unwind(AssertUnwindSafe(body)) {
        Ok(result) => result,
        Err(payload) => {
            let msg = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic payload".into());
            Err(internal_error(format!(
                "internal error (a bug in spikemap, please report it): {msg}"
            )))
        }
    }
}

/// Extracts an integer-valued argument `name`; an int that does not fit the
/// Rust type (negative where unsigned is expected, or too large) is a bad
/// value and raises `InvalidParameterError`, not `OverflowError`.
pub fn int_arg<'py, T: FromPyObjectOwned<'py>>(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<T> {
    obj.extract::<T>().map_err(|e| {
        let e: PyErr = e.into();
        if e.is_instance_of::<PyOverflowError>(obj.py()) {
            let shown = obj
                .repr()
                .map(|r| r.to_string())
                .unwrap_or_else(|_| "?".into());
            let shown: String = shown.chars().take(60).collect();
            let why = e
                .value(obj.py())
                .str()
                .map(|s| s.to_string())
                .unwrap_or_default();
            invalid_parameter(format!("`{name}` is out of range: {why} (got {shown})"))
        } else {
            e
        }
    })
}
