//! Input adapters: the one way numpy input enters the bindings. Whatever
//! the user passes (lists, tuples, scalars, float32 or int arrays, C or
//! Fortran order, views) is read by rust-numpy's `PyArrayLike` with type
//! conversion to float64, or refused with a typed `ValueError` subclass that
//! names the argument.

use crate::errors::{invalid_input, shape_error, to_py};
use ndarray::{Array1, Array2};
use numpy::{
    AllowTypeChange, PyArrayDescrMethods, PyArrayLikeDyn, PyUntypedArray, PyUntypedArrayMethods,
};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyString};

/// Float64 input of any shape, read-only (a view of the caller's array
/// when it is float64 already, else a converted copy).
pub type Floats<'py> = PyArrayLikeDyn<'py, f64, AllowTypeChange>;

/// Reads `obj` (argument `what`) as float64, the way `numpy.asarray(obj,
/// dtype=float64)` converts it, but only from real numbers: an array of
/// another kind (complex, string, object, datetime) or a bare `None`,
/// string or bytes would be silently mangled by the cast and raises
/// `InvalidInputError`; what numpy cannot convert (ragged lists, text)
/// raises `ShapeError`.
pub fn floats<'py>(obj: &Bound<'py, PyAny>, what: &str) -> PyResult<Floats<'py>> {
    if obj.is_none() || obj.is_instance_of::<PyString>() || obj.is_instance_of::<PyBytes>() {
        return Err(invalid_input(format!(
            "`{what}` must be an array of real numbers, got {}",
            obj.get_type().name()?
        )));
    }
    // A list is read by numpy first, as it reads it without a dtype, so
    // that its items are checked like an array's: the float64 cast would
    // turn the strings of `["2.5"]` into numbers without a word.
    let array;
    let obj = if obj.cast::<PyUntypedArray>().is_ok() {
        obj
    } else {
        array = obj
            .py()
            .import("numpy")?
            .getattr("asarray")?
            .call1((obj,))
            .map_err(|e| shape_error(format!("`{what}` is not a numeric array: {e}")))?;
        &array
    };
    let arr = obj.cast::<PyUntypedArray>()?;
    let dtype = arr.dtype();
    let kind = dtype.kind();
    if !b"biuf".contains(&kind) && !arr.is_empty() {
        return Err(invalid_input(format!(
            "`{what}` must hold real numbers, got dtype {}",
            dtype.str()?
        )));
    }
    obj.extract::<Floats<'py>>()
        .map_err(|e| shape_error(format!("`{what}` is not a numeric array: {e}")))
}

/// A `(N, 2)` array of coordinates. An empty input of any shape is `(0, 2)`.
/// Finiteness is checked by the core (which counts the offending values).
pub fn points(obj: &Bound<'_, PyAny>) -> PyResult<Array2<f64>> {
    let arr = floats(obj, "points")?;
    if arr.len() == 0 {
        return Ok(Array2::zeros((0, 2)));
    }
    let shape = arr.shape().to_vec();
    if shape.len() != 2 || shape[1] != 2 {
        return Err(shape_error(format!(
            "points must have shape (N, 2), got {shape:?}"
        )));
    }
    let view = arr
        .as_array()
        .into_dimensionality::<ndarray::Ix2>()
        .map_err(|e| shape_error(format!("points: {e}")))?;
    Ok(view.to_owned())
}

/// A 1-D float array of length `n` (or any length when `n` is `None`).
pub fn vector(obj: &Bound<'_, PyAny>, what: &str, n: Option<usize>) -> PyResult<Vec<f64>> {
    let arr = floats(obj, what)?;
    let shape = arr.shape().to_vec();
    if shape.len() != 1 && !arr.is_empty() {
        return Err(shape_error(format!(
            "`{what}` must be one-dimensional, got shape {shape:?}"
        )));
    }
    if let Some(n) = n {
        if arr.len() != n {
            return Err(shape_error(format!(
                "`{what}` must have {n} entries, got {}",
                arr.len()
            )));
        }
    }
    Ok(arr.as_array().iter().copied().collect())
}

/// [`vector`] whose values must all be finite (`NonFiniteError` with
/// their count otherwise, `spikemap::error::require_finite`).
pub fn finite_vector(obj: &Bound<'_, PyAny>, what: &'static str) -> PyResult<Vec<f64>> {
    let v = vector(obj, what, None)?;
    spikemap::error::require_finite(what, &v).map_err(crate::errors::to_py)?;
    Ok(v)
}

/// Labels: a 1-D array of 0 (free) and 1 (occupied), as bools, ints or
/// floats. Anything else raises `InvalidLabelError` with the core's message
/// (`spikemap::Error::InvalidLabel`); this is the one check of float labels
/// (the core checks the integer labels of its own API).
pub fn labels(obj: &Bound<'_, PyAny>) -> PyResult<Array1<u8>> {
    let values = vector(obj, "labels", None)?;
    values
        .iter()
        .enumerate()
        .map(|(index, &value)| match value {
            0.0 => Ok(0u8),
            1.0 => Ok(1u8),
            _ => Err(to_py(spikemap::Error::InvalidLabel { index, value })),
        })
        .collect()
}

/// A `(x, y, yaw)` pose.
pub fn pose(obj: &Bound<'_, PyAny>) -> PyResult<spikemap::geometry::Pose> {
    let v = vector(obj, "pose", Some(3))?;
    Ok(spikemap::geometry::Pose::new(v[0], v[1], v[2]))
}

/// World bounds `(x_min, x_max, y_min, y_max)`.
pub fn bounds(obj: &Bound<'_, PyAny>) -> PyResult<[f64; 4]> {
    let v = vector(obj, "world_bounds", Some(4))?;
    Ok([v[0], v[1], v[2], v[3]])
}
