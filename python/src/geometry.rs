//! Bindings of `spikemap::geometry` and the synthetic scenes.

use crate::convert;
use crate::errors::{invalid_parameter, to_py};
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::prelude::*;
use spikemap::geometry::{self, AngleConvention};
use spikemap_python_macros::guarded;

pub fn convention(name: &str) -> PyResult<AngleConvention> {
    match name {
        "standard" => Ok(AngleConvention::Standard),
        "paper" => Ok(AngleConvention::Paper),
        other => Err(invalid_parameter(format!(
            "convention must be \"standard\" or \"paper\", got {other:?}"
        ))),
    }
}

pub type PointsAndLabels<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<u8>>);

/// Converts a scan to world-frame labelled points; see `spikemap.geometry`.
#[guarded]
#[pyfunction]
#[pyo3(signature = (ranges, angles, max_range, interpolation=1, pose=None, convention="standard"))]
pub fn scan_to_points<'py>(
    py: Python<'py>,
    ranges: &Bound<'py, PyAny>,
    angles: &Bound<'py, PyAny>,
    max_range: f64,
    interpolation: i64,
    pose: Option<&Bound<'py, PyAny>>,
    convention: &str,
) -> PyResult<PointsAndLabels<'py>> {
    let ranges = convert::vector(ranges, "ranges", None)?;
    let angles = convert::vector(angles, "angles", None)?;
    let pose = match pose {
        Some(p) => convert::pose(p)?,
        None => geometry::Pose::default(),
    };
    if interpolation < 0 {
        return Err(invalid_parameter(format!(
            "interpolation must be >= 0, got {interpolation}"
        )));
    }
    let conv = self::convention(convention)?;
    let scan = geometry::scan_to_points(
        &ranges,
        &angles,
        max_range,
        interpolation as usize,
        pose,
        conv,
    )
    .map_err(to_py)?;
    let (p, l) = scan.points();
    Ok((p.into_pyarray(py), l.into_pyarray(py)))
}

/// `n` ray angles evenly over the full circle.
#[guarded]
#[pyfunction]
pub fn full_circle_angles<'py>(
    py: Python<'py>,
    n_rays: usize,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    geometry::check_ray_count("n_rays", n_rays).map_err(to_py)?;
    Ok(geometry::full_circle_angles(n_rays).into_pyarray(py))
}

/// `n` ray angles over a limited field of view.
#[guarded]
#[pyfunction]
#[pyo3(signature = (n_rays, start, span, clockwise=false))]
pub fn fov_angles<'py>(
    py: Python<'py>,
    n_rays: usize,
    start: f64,
    span: f64,
    clockwise: bool,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    geometry::check_ray_count("n_rays", n_rays).map_err(to_py)?;
    for (name, value) in [("start", start), ("span", span)] {
        if !value.is_finite() {
            return Err(to_py(spikemap::Error::NonFinite { name, count: 1 }));
        }
    }
    Ok(geometry::fov_angles(n_rays, start, span, clockwise).into_pyarray(py))
}

/// The cell `(ix, iy)` holding `(x, y)` in the grid of `world_bounds` and
/// `resolution`, or `None` outside the world: the mappers' own rule
/// (`GridSpec::cell_of`), with the grid's checks.
#[guarded]
#[pyfunction]
pub fn cell_of(
    x: f64,
    y: f64,
    world_bounds: &Bound<'_, PyAny>,
    resolution: f64,
) -> PyResult<Option<(usize, usize)>> {
    let spec =
        geometry::GridSpec::new(convert::bounds(world_bounds)?, resolution).map_err(to_py)?;
    Ok(spec.cell_of(x, y))
}

/// Panics with `message`: lets the tests check that a Rust panic reaches
/// Python as `spikemap.InternalError`, not as a `BaseException`.
#[guarded]
#[pyfunction]
pub fn _panic_for_tests(message: &str) -> PyResult<()> {
    panic!("{message}")
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(_panic_for_tests, m)?)?;
    m.add_function(wrap_pyfunction!(scan_to_points, m)?)?;
    m.add_function(wrap_pyfunction!(full_circle_angles, m)?)?;
    m.add_function(wrap_pyfunction!(fov_angles, m)?)?;
    m.add_function(wrap_pyfunction!(cell_of, m)?)?;
    m.add("MAX_GRID_CELLS", spikemap::geometry::MAX_CELLS)?;
    m.add("MAX_INTERPOLATION", spikemap::geometry::MAX_INTERPOLATION)?;
    Ok(())
}
