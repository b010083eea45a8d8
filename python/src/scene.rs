//! Bindings of the synthetic scenes and benchmark workloads.

use crate::convert;
use crate::errors::{invalid_parameter, to_py};
use crate::geometry::PointsAndLabels;
use numpy::{IntoPyArray, PyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use spikemap::geometry::GridSpec;
use spikemap::rng::Rng;
use spikemap_python_macros::guarded;

/// A synthetic scene of solid rectangles with exact ray casting and ground
/// truth, on which every mapper can be judged on the same scans.
///
/// Example:
///     >>> import spikemap
///     >>> scene = spikemap.Scene.standard()
///     >>> scene.world_bounds
///     (0.0, 40.0, 0.0, 40.0)
///     >>> points, labels = scene.simulate_scan((4.0, 4.0, 0.0), n_rays=8, max_range=12.0, interpolation=2)
///     >>> points.shape, int(labels.sum())
///     ((24, 2), 6)
///     >>> round(scene.cast(4.0, 4.0, 3.141592653589793, 20.0), 6)
///     3.0
#[pyclass(name = "Scene", module = "spikemap._core", frozen)]
pub struct PyScene {
    inner: spikemap::scene::Scene,
}

#[guarded]
#[pymethods]
impl PyScene {
    /// The standard 40 m x 40 m scene (walls, a doorway, five boxes).
    #[staticmethod]
    fn standard() -> Self {
        PyScene {
            inner: spikemap::scene::Scene::standard(),
        }
    }

    /// `(x_min, x_max, y_min, y_max)` in metres.
    #[getter]
    fn world_bounds(&self) -> (f64, f64, f64, f64) {
        let b = self.inner.bounds;
        (b[0], b[1], b[2], b[3])
    }

    /// Obstacles as an `(n, 4)` array of `(x0, y0, x1, y1)`.
    fn obstacles<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let rows: Vec<Vec<f64>> = self
            .inner
            .obstacles
            .iter()
            .map(|r| vec![r.x0, r.y0, r.x1, r.y1])
            .collect();
        let n = rows.len();
        ndarray::Array2::from_shape_vec((n, 4), rows.concat())
            .expect("shape")
            .into_pyarray(py)
    }

    /// The poses `(x, y, yaw)` of the standard drive, shape `(n, 3)`.
    #[staticmethod]
    fn standard_drive<'py>(py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let poses = spikemap::scene::Scene::standard_drive();
        let flat: Vec<f64> = poses
            .iter()
            .flat_map(|p| [p.x_m, p.y_m, p.yaw_rad])
            .collect();
        ndarray::Array2::from_shape_vec((poses.len(), 3), flat)
            .expect("shape")
            .into_pyarray(py)
    }

    /// A simulated 360 degree scan from `pose` as `(points, labels)`.
    #[pyo3(signature = (pose, n_rays=180, max_range=12.0, interpolation=10, noise=0.0, seed=0))]
    #[allow(clippy::too_many_arguments)]
    fn simulate_scan<'py>(
        &self,
        py: Python<'py>,
        pose: &Bound<'py, PyAny>,
        n_rays: usize,
        max_range: f64,
        interpolation: usize,
        noise: f64,
        seed: u64,
    ) -> PyResult<PointsAndLabels<'py>> {
        let pose = convert::pose(pose)?;
        if !(0.0..1.0).contains(&noise) {
            return Err(invalid_parameter(format!(
                "noise must lie in [0, 1), got {noise}"
            )));
        }
        let scan = self
            .inner
            .simulate_scan(
                pose,
                n_rays,
                max_range,
                interpolation,
                noise,
                &mut Rng::new(seed),
            )
            .map_err(to_py)?;
        let (p, l) = scan.points();
        Ok((p.into_pyarray(py), l.into_pyarray(py)))
    }

    /// Ground truth per cell (1 = occupied), shape `(nx, ny)`.
    #[pyo3(signature = (resolution=1.0))]
    fn ground_truth<'py>(
        &self,
        py: Python<'py>,
        resolution: f64,
    ) -> PyResult<Bound<'py, PyArray2<u8>>> {
        let spec = GridSpec::new(self.inner.bounds, resolution).map_err(to_py)?;
        Ok(self.inner.ground_truth(&spec).into_pyarray(py))
    }

    /// Exact range from `(x, y)` along world angle `angle` (rad), capped
    /// at `max_range` (finite, > 0). Non-finite coordinates or angles
    /// raise `NonFiniteError` (a NaN ray meets no obstacle).
    fn cast(&self, x: f64, y: f64, angle: f64, max_range: f64) -> PyResult<f64> {
        spikemap::error::require_finite("x, y, angle", &[x, y, angle]).map_err(to_py)?;
        spikemap::error::require_positive("max_range", max_range).map_err(to_py)?;
        Ok(self.inner.cast(x, y, angle, max_range))
    }
}

/// One of the paper's benchmark workloads (`"mars_explorer"` or
/// `"race_car"`) as a dict of `world_bounds`, `resolution`, `points`,
/// `labels`, and the reading behind them (`ranges`, `angles`, `max_range`,
/// `interpolation`, `pose`) for `update_scan`.
#[guarded]
#[pyfunction]
pub fn workload<'py>(py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyDict>> {
    let (spec, reading) = match name {
        "mars_explorer" => spikemap::scene::workloads::mars_explorer_reading(),
        "race_car" => spikemap::scene::workloads::race_car_reading(),
        other => {
            return Err(invalid_parameter(format!(
                "workload must be \"mars_explorer\" or \"race_car\", got {other:?}"
            )))
        }
    };
    let (p, l) = reading.to_scan().map_err(to_py)?.points();
    let d = PyDict::new(py);
    let b = spec.bounds();
    let pose = reading.pose;
    d.set_item("ranges", reading.ranges.clone().into_pyarray(py))?;
    d.set_item("angles", reading.angles.clone().into_pyarray(py))?;
    d.set_item("max_range", reading.max_range_m)?;
    d.set_item("interpolation", reading.interpolation)?;
    d.set_item("pose", (pose.x_m, pose.y_m, pose.yaw_rad))?;
    d.set_item("world_bounds", (b[0], b[1], b[2], b[3]))?;
    d.set_item("resolution", spec.resolution_m())?;
    d.set_item("points", p.into_pyarray(py))?;
    d.set_item("labels", l.into_pyarray(py))?;
    Ok(d)
}

/// ROC AUC of `scores` against 0/1 `labels` (Mann-Whitney, ties count one
/// half); `None` when only one class is present. NaN or infinite scores
/// raise `NonFiniteError` (a NaN has no rank).
#[guarded]
#[pyfunction]
pub fn roc_auc(scores: &Bound<'_, PyAny>, labels: &Bound<'_, PyAny>) -> PyResult<Option<f64>> {
    let s = convert::finite_vector(scores, "scores")?;
    let l = convert::labels(labels)?;
    if s.len() != l.len() {
        return Err(crate::errors::shape_error(format!(
            "{} scores but {} labels",
            s.len(),
            l.len()
        )));
    }
    let lb: Vec<bool> = l.iter().map(|&v| v == 1).collect();
    Ok(spikemap::metrics::roc_auc(&s, &lb))
}

/// Pearson correlation of two equally long vectors (`spikemap::metrics::
/// pearson`); `None` when either is constant; NaN or infinite values
/// raise `NonFiniteError`.
///
/// Example:
///     >>> from spikemap import pearson
///     >>> round(pearson([1.0, 2.0, 3.0], [2.0, 4.0, 7.0]), 6)
///     0.993399
#[guarded]
#[pyfunction]
pub fn pearson(a: &Bound<'_, PyAny>, b: &Bound<'_, PyAny>) -> PyResult<Option<f64>> {
    let a = convert::finite_vector(a, "a")?;
    let b = convert::finite_vector(b, "b")?;
    if a.len() != b.len() {
        return Err(crate::errors::shape_error(format!(
            "a has {} values but b has {}",
            a.len(),
            b.len()
        )));
    }
    Ok(spikemap::metrics::pearson(&a, &b))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyScene>()?;
    m.add_function(wrap_pyfunction!(workload, m)?)?;
    m.add_function(wrap_pyfunction!(roc_auc, m)?)?;
    m.add_function(wrap_pyfunction!(pearson, m)?)?;
    Ok(())
}
