//! Input adapters: whatever the user passes (lists, tuples, float32 or
//! float64 arrays, C or Fortran order, views) becomes a checked ndarray, or a
//! typed `ValueError` subclass that names the problem.

use crate::errors::{invalid_input, label_error, shape_error};
use ndarray::{Array1, Array2};
use numpy::{PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;

/// `numpy.asarray(obj, dtype=float64)`, with numpy's own complaints (ragged
/// lists, strings) turned into a `ShapeError`.
fn as_f64_array<'py>(obj: &Bound<'py, PyAny>, what: &str) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let py = obj.py();
    let np = py.import("numpy")?;
    let raw = np
        .getattr("asarray")?
        .call1((obj,))
        .map_err(|e| shape_error(format!("`{what}` is not a numeric array: {e}")))?;
    // Only real numbers: complex, string, object or datetime input would be
    // silently mangled by a cast to float64.
    let kind: String = raw.getattr("dtype")?.getattr("kind")?.extract()?;
    let empty = raw.getattr("size")?.extract::<usize>()? == 0;
    if !"biuf".contains(kind.as_str()) && !empty {
        let dtype = raw.getattr("dtype")?.str()?.to_string();
        return Err(invalid_input(format!(
            "`{what}` must hold real numbers, got dtype {dtype}"
        )));
    }
    // An empty input of another dtype is just empty (no lossy cast warning).
    let source = if empty && kind != "f" {
        np.getattr("zeros")?.call1((raw.getattr("shape")?,))?
    } else {
        raw
    };
    let kwargs = pyo3::types::PyDict::new(py);
    kwargs.set_item("copy", false)?;
    let arr = source
        .call_method("astype", (np.getattr("float64")?,), Some(&kwargs))
        .map_err(|e| shape_error(format!("`{what}` is not a numeric array: {e}")))?;
    arr.cast_into::<PyArrayDyn<f64>>()
        .map_err(|_| shape_error(format!("`{what}` is not a numeric array")))
}

/// A `(N, 2)` array of coordinates. An empty input of any shape is `(0, 2)`.
/// Finiteness is checked by the core (which counts the offending values).
pub fn points(obj: &Bound<'_, PyAny>) -> PyResult<Array2<f64>> {
    let arr = as_f64_array(obj, "points")?;
    if arr.len() == 0 {
        return Ok(Array2::zeros((0, 2)));
    }
    let shape = arr.shape().to_vec();
    if shape.len() != 2 || shape[1] != 2 {
        return Err(shape_error(format!(
            "points must have shape (N, 2), got {shape:?}"
        )));
    }
    let ro = arr.readonly();
    let view = ro
        .as_array()
        .into_dimensionality::<ndarray::Ix2>()
        .map_err(|e| shape_error(format!("points: {e}")))?;
    Ok(view.to_owned())
}

/// A 1-D float array of length `n` (or any length when `n` is `None`).
pub fn vector(obj: &Bound<'_, PyAny>, what: &str, n: Option<usize>) -> PyResult<Vec<f64>> {
    let arr = as_f64_array(obj, what)?;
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
    let ro = arr.readonly();
    Ok(ro.as_array().iter().copied().collect())
}

/// Labels: a 1-D array of 0 (free) and 1 (occupied), as bools, ints or
/// floats. Anything else raises `InvalidLabelError`.
pub fn labels(obj: &Bound<'_, PyAny>) -> PyResult<Array1<u8>> {
    let values = vector(obj, "labels", None)?;
    values
        .iter()
        .enumerate()
        .map(|(i, &v)| {
            if v == 0.0 {
                Ok(0u8)
            } else if v == 1.0 {
                Ok(1u8)
            } else {
                Err(label_error(format!(
                    "labels must be 0 (free) or 1 (occupied); found {v} at index {i}"
                )))
            }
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
