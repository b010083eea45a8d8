//! Bindings of `spikemap::envs`: the Rust dynamics behind the gymnasium
//! classes in `spikemap.envs` (which add spaces, seeding and rendering).

use crate::errors::{invalid_parameter, shape_error, to_py};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3, PyReadonlyArray2};
use pyo3::prelude::*;
use spikemap::envs::{Action, LayoutKind, MarsConfig, MarsExplorer, MarsReward};
use spikemap_python_macros::guarded;

fn non_negative(name: &str, value: i64) -> PyResult<usize> {
    usize::try_from(value)
        .map_err(|_| invalid_parameter(format!("`{name}` must be >= 0, got {value}")))
}

/// MarsExplorer dynamics (see the Rust docs of `spikemap::envs::mars`).
///
/// Arrays are indexed `[ix, iy]`; `observation()` has shape `(1, size, size)`.
#[pyclass(name = "MarsExplorerCore", module = "spikemap._core")]
pub struct PyMarsExplorer {
    inner: MarsExplorer,
}

#[guarded]
#[pymethods]
impl PyMarsExplorer {
    /// Either `level` (1, 5, 10: the paper's sides with the original
    /// levels' grid layouts) or `size` (random layout, `n_blocks=None`
    /// scaling the original 12 blocks on 21 x 21 with the area). The other
    /// arguments override: `layout` `"random"` or `"grid"`, `grid=(rows,
    /// cols)` and `noise` of the grid layout, `block_size=(min, max)`
    /// inclusive; `reward` is `"paper"` or `"original"`. `None` keeps the
    /// Rust default of the level or size (`mars_defaults()` lists them;
    /// `max_steps` defaults to `size**2`).
    #[new]
    #[pyo3(signature = (size=None, level=None, layout=None, grid=None, noise=None,
                        n_blocks=None, block_size=None, margin=None, n_rays=None,
                        lidar_range=None, ray_samples=None, start=None, max_steps=None,
                        reward=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        size: Option<i64>,
        level: Option<i64>,
        layout: Option<&str>,
        grid: Option<(i64, i64)>,
        noise: Option<i64>,
        n_blocks: Option<i64>,
        block_size: Option<(i64, i64)>,
        margin: Option<i64>,
        n_rays: Option<i64>,
        lidar_range: Option<f64>,
        ray_samples: Option<i64>,
        start: Option<(i64, i64)>,
        max_steps: Option<i64>,
        reward: Option<&str>,
    ) -> PyResult<Self> {
        let mut cfg = match (size, level) {
            (Some(_), Some(_)) => {
                return Err(invalid_parameter("pass either level or size, not both"))
            }
            (Some(n), None) => MarsConfig::for_size(non_negative("size", n)?),
            (None, l) => {
                let l = l.unwrap_or(1);
                let l = u32::try_from(l)
                    .map_err(|_| invalid_parameter(format!("level must be 1, 5 or 10, got {l}")))?;
                MarsConfig::level(l).map_err(to_py)?
            }
        };
        let (default_grid, default_noise) = match cfg.layout {
            LayoutKind::Grid { rows, cols, noise } => ((rows, cols), noise),
            LayoutKind::Random => ((3, 3), 1),
        };
        let kind = match layout {
            None => cfg.layout,
            Some("random") => LayoutKind::Random,
            Some("grid") => LayoutKind::Grid {
                rows: default_grid.0,
                cols: default_grid.1,
                noise: default_noise,
            },
            Some(other) => {
                return Err(invalid_parameter(format!(
                    "layout must be \"random\" or \"grid\", got {other:?}"
                )))
            }
        };
        cfg.layout = match kind {
            LayoutKind::Grid {
                rows,
                cols,
                noise: n,
            } => {
                let (rows, cols) = match grid {
                    Some((r, c)) => (non_negative("grid", r)?, non_negative("grid", c)?),
                    None => (rows, cols),
                };
                let noise = match noise {
                    Some(v) => non_negative("noise", v)?,
                    None => n,
                };
                LayoutKind::Grid { rows, cols, noise }
            }
            LayoutKind::Random => {
                if grid.is_some() || noise.is_some() {
                    return Err(invalid_parameter(
                        "grid and noise apply to the grid layout only",
                    ));
                }
                LayoutKind::Random
            }
        };
        if let Some(n) = n_blocks {
            if !matches!(cfg.layout, LayoutKind::Random) {
                return Err(invalid_parameter(
                    "n_blocks applies to the random layout only",
                ));
            }
            cfg.n_blocks = non_negative("n_blocks", n)?;
        }
        if let Some((lo, hi)) = block_size {
            cfg.block_min = non_negative("block_size", lo)?;
            cfg.block_max = non_negative("block_size", hi)?;
        }
        if let Some(v) = margin {
            cfg.margin = non_negative("margin", v)?;
        }
        if let Some(v) = n_rays {
            cfg.n_rays = non_negative("n_rays", v)?;
        }
        if let Some(v) = lidar_range {
            cfg.lidar_range_cells = v;
        }
        if let Some(v) = ray_samples {
            cfg.ray_samples = non_negative("ray_samples", v)?;
        }
        if let Some((x, y)) = start {
            cfg.start = (non_negative("start", x)?, non_negative("start", y)?);
        }
        if let Some(m) = max_steps {
            cfg.max_steps = non_negative("max_steps", m)?;
        }
        cfg.reward = match reward {
            None => cfg.reward,
            Some("paper") => MarsReward::paper(),
            Some("original") => MarsReward::original(),
            Some(other) => {
                return Err(invalid_parameter(format!(
                    "reward must be \"paper\" or \"original\", got {other:?}"
                )))
            }
        };
        Ok(PyMarsExplorer {
            inner: MarsExplorer::new(cfg).map_err(to_py)?,
        })
    }

    /// New random layout from `seed` and the first scan.
    fn reset(&mut self, seed: u64) {
        self.inner.reset(seed);
    }

    /// Starts an episode on `layout` (uint8 `(size, size)`, nonzero =
    /// obstacle).
    fn reset_with_layout(&mut self, layout: PyReadonlyArray2<'_, u8>) -> PyResult<()> {
        let n = self.inner.config().size;
        let view = layout.as_array();
        if view.dim() != (n, n) {
            return Err(shape_error(format!(
                "layout has shape {:?}, expected ({n}, {n})",
                view.dim()
            )));
        }
        let flat: Vec<u8> = view.iter().copied().collect();
        self.inner.reset_with_layout(&flat).map_err(to_py)
    }

    /// One move; returns `(reward, terminated, truncated, new_cells,
    /// collision, out_of_bounds)`.
    fn step(&mut self, action: i64) -> PyResult<(f64, bool, bool, usize, bool, bool)> {
        let a = Action::from_index(action).map_err(to_py)?;
        let o = self.inner.step(a).map_err(to_py)?;
        Ok((
            o.reward,
            o.terminated,
            o.truncated,
            o.new_cells,
            o.collision,
            o.out_of_bounds,
        ))
    }

    /// The observation, float32 `(1, size, size)`: 0 unknown, 0.3 free,
    /// 1.0 obstacle, 0.6 agent.
    fn observation<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray3<f32>> {
        let n = self.inner.config().size;
        let mut buf = vec![0.0f32; n * n];
        self.inner
            .write_observation(&mut buf)
            .expect("buffer sized from the config");
        ndarray::Array3::from_shape_vec((1, n, n), buf)
            .expect("shape matches")
            .into_pyarray(py)
    }

    /// Ranges of the last scan (cells), `lidar_range` where nothing was hit.
    fn ranges<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.ranges().to_vec().into_pyarray(py)
    }

    /// Ray angles (rad, counter-clockwise from +x).
    fn angles<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.angles().to_vec().into_pyarray(py)
    }

    /// The layout, uint8 `(size, size)`, 1 = obstacle.
    fn obstacles<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<u8>> {
        let n = self.inner.config().size;
        ndarray::Array2::from_shape_vec((n, n), self.inner.obstacles().to_vec())
            .expect("shape matches")
            .into_pyarray(py)
    }

    /// The explored map without the agent mark, float32 `(size, size)`.
    fn explored_map<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f32>> {
        let n = self.inner.config().size;
        ndarray::Array2::from_shape_vec((n, n), self.inner.explored_map().to_vec())
            .expect("shape matches")
            .into_pyarray(py)
    }

    /// Whether the episode has ended.
    #[getter]
    fn done(&self) -> bool {
        self.inner.is_done()
    }

    /// Continues a saved episode: `obstacles()` and `explored_map()` as
    /// they returned them, the agent's cell, the steps taken and `done`.
    /// A state no episode can reach raises `InvalidParameterError` and
    /// changes nothing.
    fn restore_episode(
        &mut self,
        obstacles: PyReadonlyArray2<'_, u8>,
        explored: PyReadonlyArray2<'_, f32>,
        agent: (i64, i64),
        steps: i64,
        done: bool,
    ) -> PyResult<()> {
        let n = self.inner.config().size;
        for (name, dim) in [
            ("obstacles", obstacles.as_array().dim()),
            ("explored", explored.as_array().dim()),
        ] {
            if dim != (n, n) {
                return Err(shape_error(format!(
                    "{name} has shape {dim:?}, expected ({n}, {n})"
                )));
            }
        }
        let obstacles: Vec<u8> = obstacles.as_array().iter().copied().collect();
        let explored: Vec<f32> = explored.as_array().iter().copied().collect();
        let agent = (
            non_negative("agent", agent.0)?,
            non_negative("agent", agent.1)?,
        );
        let steps = non_negative("steps", steps)?;
        self.inner
            .restore_episode(&obstacles, &explored, agent, steps, done)
            .map_err(to_py)
    }

    /// The agent's cell `(ix, iy)`.
    fn agent_cell(&self) -> (usize, usize) {
        self.inner.agent_cell()
    }

    /// The agent's pose `(x, y, yaw)`: its cell's centre, yaw 0.
    fn agent_pose(&self) -> (f64, f64, f64) {
        self.inner.agent_pose()
    }

    /// The layout as a dict: `kind` (`"random"` with `n_blocks`, or
    /// `"grid"` with `grid = (rows, cols)` and `noise`) and `block_size`.
    #[getter]
    fn layout<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
        let d = pyo3::types::PyDict::new(py);
        let cfg = self.inner.config();
        match cfg.layout {
            LayoutKind::Random => {
                d.set_item("kind", "random")?;
                d.set_item("n_blocks", cfg.n_blocks)?;
            }
            LayoutKind::Grid { rows, cols, noise } => {
                d.set_item("kind", "grid")?;
                d.set_item("grid", (rows, cols))?;
                d.set_item("noise", noise)?;
            }
        }
        d.set_item("block_size", (cfg.block_min, cfg.block_max))?;
        Ok(d)
    }

    /// Map side in cells.
    #[getter]
    fn size(&self) -> usize {
        self.inner.config().size
    }

    /// Steps after which an episode is truncated.
    #[getter]
    fn max_steps(&self) -> usize {
        self.inner.config().max_steps
    }

    /// LiDAR range (cells).
    #[getter]
    fn lidar_range(&self) -> f64 {
        self.inner.config().lidar_range_cells
    }

    /// Number of LiDAR rays.
    #[getter]
    fn n_rays(&self) -> usize {
        self.inner.config().n_rays
    }

    /// The start cell.
    #[getter]
    fn start(&self) -> (usize, usize) {
        self.inner.config().start
    }

    /// Steps taken in this episode.
    #[getter]
    fn steps(&self) -> usize {
        self.inner.steps()
    }

    /// Cells explored so far.
    #[getter]
    fn explored_cells(&self) -> usize {
        self.inner.explored_cells()
    }

    /// Explored fraction of the map.
    #[getter]
    fn coverage(&self) -> f64 {
        self.inner.coverage()
    }
}

/// Map side of one of the seed paper's MarsExplorer levels (1, 5, 10).
#[guarded]
#[pyfunction]
fn mars_level_size(level: i64) -> PyResult<usize> {
    let level = u32::try_from(level)
        .map_err(|_| invalid_parameter(format!("level must be 1, 5 or 10, got {level}")))?;
    spikemap::envs::mars::level_size(level).map_err(to_py)
}

/// Adds the env classes to the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyMarsExplorer>()?;
    m.add_function(wrap_pyfunction!(mars_level_size, m)?)
}
