//! The Python exception hierarchy and the mapping from `spikemap::Error`.
//!
//! ```text
//! SpikemapError (Exception)
//! +-- InvalidInputError (SpikemapError, ValueError)
//! |   +-- InvalidParameterError      bad parameter values
//! |   +-- ShapeError                 wrong shapes / lengths
//! |   +-- NonFiniteError             NaN / inf coordinates
//! |   +-- InvalidLabelError          labels other than 0 / 1
//! |   +-- IndexOutOfRangeError       neuron / population / cell index
//! |   +-- StateFileError             corrupt or mismatched saved state
//! +-- InternalError (SpikemapError, RuntimeError)
//!                                    a Rust panic (a bug), caught at the binding
//! ```
//! I/O failures become the built-in `OSError`.

use pyo3::create_exception;
use pyo3::exceptions::{
    PyException, PyFileNotFoundError, PyIsADirectoryError, PyOSError, PyPermissionError,
    PyRuntimeError, PyValueError,
};
use pyo3::prelude::*;
use pyo3::types::PyTuple;

create_exception!(
    spikemap,
    SpikemapError,
    PyException,
    "Base class of all spikemap errors."
);

/// Creates `InvalidInputError(SpikemapError, ValueError)` and its children at
/// module init (pyo3's `create_exception!` supports one base only).
fn make_class<'py>(
    py: Python<'py>,
    name: &str,
    bases: &[Bound<'py, PyAny>],
    doc: &str,
) -> PyResult<Bound<'py, PyAny>> {
    let builtins = py.import("builtins")?;
    let type_fn = builtins.getattr("type")?;
    let dict = pyo3::types::PyDict::new(py);
    dict.set_item("__doc__", doc)?;
    dict.set_item("__module__", "spikemap")?;
    type_fn.call1((name, PyTuple::new(py, bases)?, dict))
}

/// The classes built at module init, by name.
static CLASSES: pyo3::sync::PyOnceLock<Vec<(&'static str, Py<PyAny>)>> =
    pyo3::sync::PyOnceLock::new();

/// The children of `InvalidInputError`: name and docstring.
const CHILDREN: [(&str, &str); 6] = [
    (
        "InvalidParameterError",
        "A parameter is out of its valid range.",
    ),
    (
        "ShapeError",
        "An array has the wrong shape, or lengths differ.",
    ),
    (
        "NonFiniteError",
        "Coordinates contain NaN or infinite values.",
    ),
    (
        "InvalidLabelError",
        "A label other than 0 (free) or 1 (occupied).",
    ),
    ("IndexOutOfRangeError", "An index is out of range."),
    (
        "StateFileError",
        "A saved state file is corrupt, truncated or of another kind or version.",
    ),
];

fn classes(py: Python<'_>) -> PyResult<&Vec<(&'static str, Py<PyAny>)>> {
    CLASSES.get_or_try_init(py, || {
        let base = py.get_type::<SpikemapError>().into_any();
        let value_error = py.get_type::<PyValueError>().into_any();
        let invalid = make_class(
            py,
            "InvalidInputError",
            &[base, value_error],
            "Bad input: a ValueError subclass naming the problem.",
        )?;
        let mut out = vec![("InvalidInputError", invalid.clone().unbind())];
        for (name, doc) in CHILDREN {
            out.push((
                name,
                make_class(py, name, std::slice::from_ref(&invalid), doc)?.unbind(),
            ));
        }
        let base = py.get_type::<SpikemapError>().into_any();
        let runtime_error = py.get_type::<PyRuntimeError>().into_any();
        out.push((
            "InternalError",
            make_class(
                py,
                "InternalError",
                &[base, runtime_error],
                "A Rust panic caught at the binding boundary: a bug in spikemap, not bad input.",
            )?
            .unbind(),
        ));
        Ok(out)
    })
}

/// An instance of the exception class `name` (one of [`classes`]).
fn raise(py: Python<'_>, name: &str, msg: String) -> PyErr {
    let class = classes(py).and_then(|c| {
        c.iter()
            .find(|(n, _)| *n == name)
            .map(|(_, class)| class.bind(py).clone())
            .ok_or_else(|| PyRuntimeError::new_err(format!("no exception class {name}")))
    });
    match class.and_then(|c| c.call1((msg,))) {
        Ok(inst) => PyErr::from_value(inst),
        Err(e) => e,
    }
}

/// Converts a core error to the Python exception of the same name.
pub fn to_py(err: spikemap::Error) -> PyErr {
    use spikemap::Error as E;
    Python::attach(|py| {
        let msg = err.to_string();
        let name = match err {
            E::InvalidParameter { .. } => "InvalidParameterError",
            E::Shape(_) => "ShapeError",
            E::NonFinite { .. } => "NonFiniteError",
            E::InvalidLabel { .. } => "InvalidLabelError",
            E::IndexOutOfRange(_) => "IndexOutOfRangeError",
            E::StateFormat(_) => "StateFileError",
            // Python's subclass of OSError for the kind, so that
            // `except FileNotFoundError` catches a missing map.
            E::Io(e) => {
                use std::io::ErrorKind as K;
                let text = e.to_string();
                return match e.kind() {
                    K::NotFound => PyFileNotFoundError::new_err(text),
                    K::PermissionDenied => PyPermissionError::new_err(text),
                    K::IsADirectory => PyIsADirectoryError::new_err(text),
                    _ => PyOSError::new_err(text),
                };
            }
            _ => return SpikemapError::new_err(msg),
        };
        raise(py, name, msg)
    })
}

/// Raises `InvalidParameterError` (and friends) from binding code.
pub fn invalid_parameter(msg: impl Into<String>) -> PyErr {
    Python::attach(|py| raise(py, "InvalidParameterError", msg.into()))
}

/// Raises the base `InvalidInputError` from binding code.
pub fn invalid_input(msg: impl Into<String>) -> PyErr {
    Python::attach(|py| raise(py, "InvalidInputError", msg.into()))
}

/// Raises `ShapeError` from binding code.
pub fn shape_error(msg: impl Into<String>) -> PyErr {
    Python::attach(|py| raise(py, "ShapeError", msg.into()))
}

/// Raises `NonFiniteError` from binding code.
pub fn non_finite_error(msg: impl Into<String>) -> PyErr {
    Python::attach(|py| raise(py, "NonFiniteError", msg.into()))
}

/// Raises `InternalError` (a caught panic).
pub fn internal_error(msg: impl Into<String>) -> PyErr {
    Python::attach(|py| raise(py, "InternalError", msg.into()))
}

/// Adds the exception classes to the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("SpikemapError", py.get_type::<SpikemapError>())?;
    for (name, class) in classes(py)? {
        m.add(*name, class.bind(py))?;
    }
    Ok(())
}
