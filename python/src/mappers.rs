//! The mapper pyclasses. Every mapper gets the same Python surface from
//! [`py_mapper!`]; only constructors and parameter getters differ.

use crate::convert;
use crate::errors::{invalid_parameter, to_py};
use numpy::{IntoPyArray, PyArray2};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyType};
use spikemap::geometry::GridSpec;
use spikemap::mapper::{Bhm, BhmConfig, Mapper, VsaOgm, VsaOgmConfig};
use spikemap::mapper::{SpikingVsaOgm, SpikingVsaOgmConfig};
use spikemap_python_macros::guarded;
use std::io::Write;
use std::path::PathBuf;

/// A non-negative integer parameter (Python ints may be negative or huge;
/// that is a bad value, not a type error).
pub fn count(name: &str, v: i64) -> PyResult<usize> {
    usize::try_from(v).map_err(|_| invalid_parameter(format!("`{name}` must be >= 0, got {v}")))
}

/// Writes `bytes` to `path` through a temporary file and a rename, so that a
/// failed save never destroys an existing file.
pub fn write_atomically(path: &PathBuf, bytes: &[u8]) -> PyResult<()> {
    let tmp = path.with_extension(format!(
        "{}.tmp{}",
        path.extension().and_then(|e| e.to_str()).unwrap_or(""),
        std::process::id()
    ));
    let result = (|| -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(|e| to_py(spikemap::Error::Io(e)))
}

fn spec(world_bounds: &Bound<'_, PyAny>, resolution: f64) -> PyResult<GridSpec> {
    GridSpec::new(convert::bounds(world_bounds)?, resolution).map_err(to_py)
}

type Grid<'py> = Bound<'py, PyArray2<f64>>;

/// The VSA-OGM parameters shared by the exact and the spiking mapper, from
/// Python integers (negative values are bad values, not type errors).
fn vsa_config(
    dim: i64,
    length_scale: f64,
    tiles: i64,
    entropy_radius: (i64, i64),
    seed: u64,
) -> PyResult<VsaOgmConfig> {
    Ok(VsaOgmConfig {
        dim: count("dim", dim)?,
        length_scale_m: length_scale,
        tiles: count("tiles", tiles)?,
        entropy_radius_cells: [
            count("entropy_radius", entropy_radius.0)?,
            count("entropy_radius", entropy_radius.1)?,
        ],
        seed,
    })
}

/// The methods shared by every mapper pyclass. `$py` must have a field
/// `inner: $inner` where `$inner: Mapper` and has `fn load(&mut dyn Read)`.
macro_rules! py_mapper {
    ($py:ident, $inner:ty, { $($extra:tt)* }) => {
        #[guarded]
        #[pymethods]
        impl $py {
            $($extra)*

            /// Adds a labelled point cloud (`points` (N, 2) in metres, `labels`
            /// 0 = free, 1 = occupied). Points outside the world are dropped
            /// and counted in `dropped_points`. Returns the number of points
            /// that entered the map. On error nothing changes.
            fn update(&mut self, py: Python<'_>, points: &Bound<'_, PyAny>, labels: &Bound<'_, PyAny>) -> PyResult<usize> {
                let p = convert::points(points)?;
                let l = convert::labels(labels)?;
                let inner = &mut self.inner;
                let report = py.detach(|| inner.update(p.view(), l.view())).map_err(to_py)?;
                Ok(report.accepted)
            }

            /// Adds a LiDAR scan (ranges and angles in the sensor frame, the
            /// sensor pose `(x, y, yaw)`), as `geometry.scan_to_points` would
            /// build it, through the mapper's exact ray shortcut where it has one.
            #[pyo3(signature = (ranges, angles, max_range, interpolation=1, pose=None, convention="standard"))]
            #[allow(clippy::too_many_arguments)]
            fn update_scan(
                &mut self,
                py: Python<'_>,
                ranges: &Bound<'_, PyAny>,
                angles: &Bound<'_, PyAny>,
                max_range: f64,
                interpolation: i64,
                pose: Option<&Bound<'_, PyAny>>,
                convention: &str,
            ) -> PyResult<usize> {
                let r = convert::vector(ranges, "ranges", None)?;
                let a = convert::vector(angles, "angles", None)?;
                let pose = match pose {
                    Some(p) => convert::pose(p)?,
                    None => spikemap::geometry::Pose::default(),
                };
                let m = count("interpolation", interpolation)?;
                let conv = crate::geometry::convention(convention)?;
                let scan = spikemap::geometry::scan_to_points(&r, &a, max_range, m, pose, conv)
                    .map_err(to_py)?;
                let inner = &mut self.inner;
                let report = py.detach(|| inner.update_scan(&scan)).map_err(to_py)?;
                Ok(report.accepted)
            }

            /// Occupancy probability per cell in [0, 1], shape (nx, ny),
            /// indexed [ix, iy]; 0.5 where nothing is known.
            fn grid<'py>(&mut self, py: Python<'py>) -> Grid<'py> {
                let inner = &mut self.inner;
                py.detach(|| inner.grid()).into_pyarray(py)
            }

            /// The raw per-class heatmaps `(occupied, empty)`, each (nx, ny).
            fn heatmaps<'py>(&mut self, py: Python<'py>) -> (Grid<'py>, Grid<'py>) {
                let inner = &mut self.inner;
                let h = py.detach(|| inner.heatmaps());
                (h.occupied.into_pyarray(py), h.empty.into_pyarray(py))
            }

            /// Forgets the map; parameters are kept.
            fn reset(&mut self) {
                self.inner.reset();
            }

            /// Bytes of map state.
            fn memory_bytes(&self) -> usize {
                self.inner.memory_bytes()
            }

            /// Points dropped as outside the world since the last reset.
            #[getter]
            fn dropped_points(&self) -> u64 {
                self.inner.dropped_points()
            }

            /// `(x_min, x_max, y_min, y_max)` in metres.
            #[getter]
            fn world_bounds(&self) -> (f64, f64, f64, f64) {
                let b = self.inner.grid_spec().bounds();
                (b[0], b[1], b[2], b[3])
            }

            /// Cell side in metres.
            #[getter]
            fn resolution(&self) -> f64 {
                self.inner.grid_spec().resolution_m()
            }

            /// Grid shape `(nx, ny)`.
            #[getter]
            fn shape(&self) -> (usize, usize) {
                self.inner.grid_spec().shape()
            }

            /// Short name of the algorithm.
            #[getter]
            fn name(&self) -> &'static str {
                self.inner.name()
            }

            /// The full state (parameters and map) as bytes.
            fn to_bytes<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyBytes>> {
                let mut buf = Vec::new();
                self.inner.save(&mut buf).map_err(to_py)?;
                Ok(PyBytes::new(py, &buf))
            }

            /// Rebuilds a mapper from `to_bytes()` output.
            #[classmethod]
            fn from_bytes(_cls: &Bound<'_, PyType>, data: &[u8]) -> PyResult<Self> {
                let inner = <$inner>::load(&mut &data[..]).map_err(to_py)?;
                Ok($py { inner })
            }

            /// Saves the state to `path` (atomically: an existing file is only
            /// replaced once the new one is complete).
            fn save(&self, path: PathBuf) -> PyResult<()> {
                let mut buf = Vec::new();
                self.inner.save(&mut buf).map_err(to_py)?;
                write_atomically(&path, &buf)
            }

            /// Loads a mapper saved with `save`. A corrupt, truncated or
            /// mismatched file raises `StateFileError`.
            #[classmethod]
            fn load(_cls: &Bound<'_, PyType>, path: PathBuf) -> PyResult<Self> {
                // Streamed: the header is checked before the payload is read.
                let file = spikemap::persist::open_regular_file(&path, "path").map_err(to_py)?;
                let mut reader = std::io::BufReader::new(file);
                let inner = <$inner>::load(&mut reader).map_err(to_py)?;
                Ok($py { inner })
            }

            fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, (Bound<'py, PyBytes>,))> {
                let bytes = slf.borrow().to_bytes(slf.py())?;
                Ok((slf.getattr("from_bytes")?, (bytes,)))
            }
        }
    };
}

/// Exact VSA-OGM: hyperdimensional occupancy grid mapping.
///
/// A point p = (x, y) is encoded as S(p) = IFFT(FX^(x/l) * FY^(y/l)) with
/// seeded unitary axis vectors of dimension `dim`, so that
/// <S(p), S(q)> ~ sinc(dx/l) sinc(dy/l) (`length_scale` l is the kernel's
/// first zero, in metres). The world is cut into `tiles` x `tiles` tiles;
/// each keeps an occupied and an empty memory (plain sums of the encoded
/// tile-local points). A tile's heatmap is the dot product of its
/// unit-normalised memory with the cell encodings; `grid()` decodes the two
/// heatmaps (global-max normalise, square, local Shannon entropy over a disk
/// of `entropy_radius` cells, P_occ = sigmoid(H_occ - H_emp)).
///
/// Example:
///     >>> import numpy as np, spikemap
///     >>> m = spikemap.VsaOgm((0.0, 8.0, 0.0, 8.0), resolution=1.0, dim=512, length_scale=1.0, tiles=2)
///     >>> m.update([[2.5, 2.5], [2.5, 3.5], [6.5, 6.5]], [1, 1, 0])
///     3
///     >>> occ, emp = m.heatmaps()
///     >>> bool(occ[2, 2] > occ[6, 6]), bool(emp[6, 6] > emp[2, 2])
///     (True, True)
///     >>> m.memory_bytes() == 2 * 4 * 512 * 4  # two f32 memories of D reals per tile
///     True
#[pyclass(name = "VsaOgm", module = "spikemap._core")]
pub struct PyVsaOgm {
    inner: VsaOgm,
}

py_mapper!(PyVsaOgm, VsaOgm, {
    #[new]
    #[pyo3(signature = (world_bounds, resolution=1.0, dim=4096, length_scale=3.0, tiles=4, entropy_radius=(1, 1), seed=0),
           text_signature = "(world_bounds, resolution=1.0, dim=4096, length_scale=3.0, tiles=4, entropy_radius=(1, 1), seed=0)")]
    #[allow(clippy::too_many_arguments)]
    fn new(
        world_bounds: &Bound<'_, PyAny>,
        resolution: f64,
        dim: i64,
        length_scale: f64,
        tiles: i64,
        entropy_radius: (i64, i64),
        seed: u64,
    ) -> PyResult<Self> {
        let config = vsa_config(dim, length_scale, tiles, entropy_radius, seed)?;
        let inner = VsaOgm::new(spec(world_bounds, resolution)?, config).map_err(to_py)?;
        Ok(PyVsaOgm { inner })
    }

    /// Hypervector dimension D.
    #[getter]
    fn dim(&self) -> usize {
        self.inner.config().dim
    }
    /// Kernel length scale (m): the first zero of the sinc kernel.
    #[getter]
    fn length_scale(&self) -> f64 {
        self.inner.config().length_scale_m
    }
    /// Tiles per axis.
    #[getter]
    fn tiles(&self) -> usize {
        self.inner.config().tiles
    }
    /// Entropy disk radii `(occupied, empty)` in cells.
    #[getter]
    fn entropy_radius(&self) -> (usize, usize) {
        let r = self.inner.config().entropy_radius_cells;
        (r[0], r[1])
    }
    /// Seed of the axis vectors.
    #[getter]
    fn seed(&self) -> u64 {
        self.inner.config().seed
    }
    fn __repr__(&self) -> String {
        let c = self.inner.config();
        format!(
            "VsaOgm(world_bounds={:?}, resolution={}, dim={}, length_scale={}, tiles={}, entropy_radius=({}, {}), seed={})",
            self.inner.grid_spec().bounds(), self.inner.grid_spec().resolution_m(), c.dim, c.length_scale_m,
            c.tiles, c.entropy_radius_cells[0], c.entropy_radius_cells[1], c.seed
        )
    }
});

/// Bayesian Hilbert Maps: variational logistic regression on RBF features.
///
/// Features phi_m(x) = exp(-gamma |x - h_m|^2) on a hinge grid of spacing
/// `hinge_spacing` (m) plus a bias; a Gaussian posterior over the weights
/// (diagonal by default, full with `full_covariance=True`) is updated with the
/// Jaakkola-Jordan bound, the previous posterior serving as the next prior;
/// `grid()` is the probit-approximated predictive probability
/// sigmoid(mu_a / sqrt(1 + pi sigma_a^2 / 8)) at the cell centres. Give either
/// `gamma` (1/m^2) or `length_scale` (m, gamma = 1 / (2 l^2)).
///
/// Example:
///     >>> import spikemap
///     >>> m = spikemap.Bhm((0.0, 8.0, 0.0, 8.0), resolution=1.0)
///     >>> m.update([[2.5, 2.5], [6.5, 6.5]], [1, 0])
///     2
///     >>> g = m.grid()
///     >>> bool(g[2, 2] > 0.5 > g[6, 6])
///     True
#[pyclass(name = "Bhm", module = "spikemap._core")]
pub struct PyBhm {
    inner: Bhm,
}

py_mapper!(PyBhm, Bhm, {
    #[new]
    #[pyo3(signature = (world_bounds, resolution=1.0, gamma=None, hinge_spacing=None, prior_variance=None, iterations=None, full_covariance=false, length_scale=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        world_bounds: &Bound<'_, PyAny>,
        resolution: f64,
        gamma: Option<f64>,
        hinge_spacing: Option<f64>,
        prior_variance: Option<f64>,
        iterations: Option<i64>,
        full_covariance: bool,
        length_scale: Option<f64>,
    ) -> PyResult<Self> {
        let mut config = BhmConfig::default();
        match (gamma, length_scale) {
            (Some(_), Some(_)) => {
                return Err(invalid_parameter(
                    "give either `gamma` or `length_scale`, not both",
                ))
            }
            (Some(g), None) => config.gamma_per_m2 = g,
            (None, Some(l)) => {
                if !(l.is_finite() && l > 0.0) {
                    return Err(invalid_parameter(format!(
                        "`length_scale` must be finite and > 0, got {l}"
                    )));
                }
                config.gamma_per_m2 = 1.0 / (2.0 * l * l)
            }
            (None, None) => {}
        }
        if let Some(h) = hinge_spacing {
            config.hinge_spacing_m = h;
        }
        if let Some(v) = prior_variance {
            config.prior_variance = v;
        }
        if let Some(i) = iterations {
            config.iterations = count("iterations", i)?;
        }
        config.full_covariance = full_covariance;
        let inner = Bhm::new(spec(world_bounds, resolution)?, config).map_err(to_py)?;
        Ok(PyBhm { inner })
    }

    /// RBF bandwidth gamma (1/m^2): features exp(-gamma |x - h|^2).
    #[getter]
    fn gamma(&self) -> f64 {
        self.inner.config().gamma_per_m2
    }
    /// Hinge grid spacing (m).
    #[getter]
    fn hinge_spacing(&self) -> f64 {
        self.inner.config().hinge_spacing_m
    }
    /// Prior variance of the weights.
    #[getter]
    fn prior_variance(&self) -> f64 {
        self.inner.config().prior_variance
    }
    /// EM iterations per update.
    #[getter]
    fn iterations(&self) -> usize {
        self.inner.config().iterations
    }
    /// Whether the full posterior covariance is kept.
    #[getter]
    fn full_covariance(&self) -> bool {
        self.inner.config().full_covariance
    }
    fn __repr__(&self) -> String {
        let c = self.inner.config();
        format!(
            "Bhm(world_bounds={:?}, resolution={}, gamma={}, hinge_spacing={}, prior_variance={}, iterations={}, full_covariance={})",
            self.inner.grid_spec().bounds(), self.inner.grid_spec().resolution_m(), c.gamma_per_m2,
            c.hinge_spacing_m, c.prior_variance, c.iterations, if c.full_covariance { "True" } else { "False" }
        )
    }
});

/// Spiking VSA-OGM (see `spikemap.SpikingVsaOgm`).
#[pyclass(name = "SpikingVsaOgm", module = "spikemap._core")]
pub struct PySpikingVsaOgm {
    inner: SpikingVsaOgm,
}

fn bits(name: &str, v: i64) -> PyResult<u8> {
    u8::try_from(v)
        .ok()
        .filter(|&b| b <= 52)
        .ok_or_else(|| invalid_parameter(format!("`{name}` must lie in 0..=52, got {v}")))
}

py_mapper!(PySpikingVsaOgm, SpikingVsaOgm, {
    #[new]
    #[pyo3(signature = (world_bounds, resolution=1.0, dim=4096, length_scale=3.0, tiles=4, entropy_radius=(1, 1), seed=0, steps_per_cycle=256, readout_cycles=4, jitter_ms=0.0, dropout=0.0, points_per_cycle=1, dt_ms=0.1, payload_bits=0, weight_bits=0, max_delay_steps=0, record_spikes=false),
           text_signature = "(world_bounds, resolution=1.0, dim=4096, length_scale=3.0, tiles=4, entropy_radius=(1, 1), seed=0, steps_per_cycle=256, readout_cycles=4, jitter_ms=0.0, dropout=0.0, points_per_cycle=1, dt_ms=0.1, payload_bits=0, weight_bits=0, max_delay_steps=0, record_spikes=False)")]
    #[allow(clippy::too_many_arguments)]
    fn new(
        world_bounds: &Bound<'_, PyAny>,
        resolution: f64,
        dim: i64,
        length_scale: f64,
        tiles: i64,
        entropy_radius: (i64, i64),
        seed: u64,
        steps_per_cycle: i64,
        readout_cycles: i64,
        jitter_ms: f64,
        dropout: f64,
        points_per_cycle: i64,
        dt_ms: f64,
        payload_bits: i64,
        weight_bits: i64,
        max_delay_steps: i64,
        record_spikes: bool,
    ) -> PyResult<Self> {
        let exact = vsa_config(dim, length_scale, tiles, entropy_radius, seed)?;
        let config = SpikingVsaOgmConfig {
            steps_per_cycle: count("steps_per_cycle", steps_per_cycle)? as u64,
            readout_cycles: count("readout_cycles", readout_cycles)? as u64,
            jitter_ms,
            drop_prob: dropout,
            points_per_cycle: count("points_per_cycle", points_per_cycle)?,
            dt_ms,
            payload_bits: bits("payload_bits", payload_bits)?,
            weight_bits: bits("weight_bits", weight_bits)?,
            max_delay_steps: count("max_delay_steps", max_delay_steps)? as u64,
            record_spikes,
            ..SpikingVsaOgmConfig::from_exact(exact)
        };
        let spec = spec(world_bounds, resolution)?;
        let inner = SpikingVsaOgm::new(spec, config).map_err(to_py)?;
        Ok(PySpikingVsaOgm { inner })
    }

    /// Hypervector dimension D.
    #[getter]
    fn dim(&self) -> usize {
        self.inner.config().vsa.dim
    }
    /// Kernel length scale (m).
    #[getter]
    fn length_scale(&self) -> f64 {
        self.inner.config().vsa.length_scale_m
    }
    /// Tiles per axis.
    #[getter]
    fn tiles(&self) -> usize {
        self.inner.config().vsa.tiles
    }
    /// Entropy disk radii `(occupied, empty)` in cells.
    #[getter]
    fn entropy_radius(&self) -> (usize, usize) {
        let r = self.inner.config().vsa.entropy_radius_cells;
        (r[0], r[1])
    }
    /// Seed of the axis vectors (same axes as `VsaOgm` with this seed) and noise.
    #[getter]
    fn seed(&self) -> u64 {
        self.inner.config().vsa.seed
    }
    /// Steps per cycle P (phase resolution 2 pi / P).
    #[getter]
    fn steps_per_cycle(&self) -> u64 {
        self.inner.config().steps_per_cycle
    }
    /// Readout window in cycles (memories relayed with fresh noise each cycle).
    #[getter]
    fn readout_cycles(&self) -> u64 {
        self.inner.config().readout_cycles
    }
    /// Spike-time jitter (ms).
    #[getter]
    fn jitter_ms(&self) -> f64 {
        self.inner.config().jitter_ms
    }
    /// Spike drop-out probability.
    #[getter]
    fn dropout(&self) -> f64 {
        self.inner.config().drop_prob
    }
    /// Points each tile's encoder takes per cycle.
    #[getter]
    fn points_per_cycle(&self) -> usize {
        self.inner.config().points_per_cycle
    }
    /// Time step (ms).
    #[getter]
    fn dt_ms(&self) -> f64 {
        self.inner.config().dt_ms
    }
    /// Significant bits of graded payloads (0: f64).
    #[getter]
    fn payload_bits(&self) -> u8 {
        self.inner.config().payload_bits
    }
    /// Significant bits of synaptic weights (0: f64).
    #[getter]
    fn weight_bits(&self) -> u8 {
        self.inner.config().weight_bits
    }
    /// Longest synaptic delay in steps (0: no limit; longer delays run
    /// through relay chains).
    #[getter]
    fn max_delay_steps(&self) -> u64 {
        self.inner.config().max_delay_steps
    }
    /// Whether the spikes of the last update and readout are kept.
    #[getter]
    fn get_record_spikes(&self) -> bool {
        self.inner.config().record_spikes
    }
    #[setter]
    fn set_record_spikes(&mut self, on: bool) -> PyResult<()> {
        self.inner.set_record_spikes(on).map_err(to_py)
    }

    /// The spikes of the last update and readout per population (recording
    /// must be on): `{name: (ids uint32, steps uint64, payloads float64)}`.
    /// Names and neuron indices as in `populations()`: `axis_x`, `axis_y`
    /// (bin k), `points` ((g S + s) 2 + axis), `frac_x`, `frac_y`, `bind`
    /// ((g S + s) K + k), `memory` (g K + k), `readout` (g C + c, payload
    /// +1 / -1 for the ON / OFF unit); steps on the network's clock.
    fn spikes<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
        let d = pyo3::types::PyDict::new(py);
        for s in self.inner.last_spikes() {
            d.set_item(
                &s.name,
                (
                    s.ids.clone().into_pyarray(py),
                    s.steps.clone().into_pyarray(py),
                    s.payloads.clone().into_pyarray(py),
                ),
            )?;
        }
        Ok(d)
    }

    /// The populations of the mapper's network, in creation order:
    /// `[{"name", "len", "model", "state_vars", "channels"}, ...]`.
    fn populations<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, pyo3::types::PyList>> {
        let net = self.inner.network();
        let out = pyo3::types::PyList::empty(py);
        for k in 0..net.population_count() {
            let i = net.population(spikemap::snn::PopId(k)).map_err(to_py)?;
            let d = pyo3::types::PyDict::new(py);
            d.set_item("name", i.name)?;
            d.set_item("len", i.len)?;
            d.set_item("model", i.model)?;
            d.set_item("state_vars", i.state_vars.to_vec())?;
            d.set_item("channels", i.channels.to_vec())?;
            out.append(d)?;
        }
        Ok(out)
    }

    /// Engine counters since the mapper was built, per population:
    /// `{name: {"spikes", "dropped", "events", "updates"}}`.
    fn network_stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
        let net = self.inner.network();
        let d = pyo3::types::PyDict::new(py);
        for (k, p) in net.stats().populations.iter().enumerate() {
            let e = pyo3::types::PyDict::new(py);
            e.set_item("spikes", p.spikes)?;
            e.set_item("dropped", p.dropped)?;
            e.set_item("events", p.events)?;
            e.set_item("updates", p.updates)?;
            d.set_item(
                net.population(spikemap::snn::PopId(k)).map_err(to_py)?.name,
                e,
            )?;
        }
        Ok(d)
    }

    /// The rate grids before decoding, `(occupied, empty)`, each (nx, ny):
    /// signed readout spike counts divided by the window length in steps.
    fn rate_grid<'py>(&mut self, py: Python<'py>) -> (Grid<'py>, Grid<'py>) {
        let inner = &mut self.inner;
        let h = py.detach(|| inner.rate_heatmaps());
        (h.occupied.into_pyarray(py), h.empty.into_pyarray(py))
    }

    /// Activity of the last update and readout, counted by the engine:
    /// spikes, synaptic events, biological time (ms).
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
        let s = self.inner.stats();
        let d = pyo3::types::PyDict::new(py);
        d.set_item("update_spikes", s.update_spikes)?;
        d.set_item("update_events", s.update_events)?;
        d.set_item("update_ms", s.update_ms)?;
        d.set_item("readout_spikes", s.readout_spikes)?;
        d.set_item("readout_events", s.readout_events)?;
        d.set_item("readout_ms", s.readout_ms)?;
        Ok(d)
    }

    /// Cycle period (ms) = steps_per_cycle * dt_ms.
    #[getter]
    fn period_ms(&self) -> f64 {
        self.inner.config().period_ms()
    }

    /// Tile layout `(tiles per axis, q_x, q_y)`.
    #[getter]
    fn tile_shape(&self) -> (usize, usize, usize) {
        let l = self.inner.layout();
        (l.tiles_per_axis(), l.q_x(), l.q_y())
    }

    fn __repr__(&self) -> String {
        let c = self.inner.config();
        format!(
            "SpikingVsaOgm(world_bounds={:?}, resolution={}, dim={}, length_scale={}, tiles={}, entropy_radius=({}, {}), seed={}, steps_per_cycle={}, readout_cycles={}, jitter_ms={}, dropout={}, points_per_cycle={}, payload_bits={}, weight_bits={}, max_delay_steps={})",
            self.inner.grid_spec().bounds(), self.inner.grid_spec().resolution_m(), c.vsa.dim, c.vsa.length_scale_m,
            c.vsa.tiles, c.vsa.entropy_radius_cells[0], c.vsa.entropy_radius_cells[1], c.vsa.seed, c.steps_per_cycle,
            c.readout_cycles, c.jitter_ms, c.drop_prob, c.points_per_cycle, c.payload_bits, c.weight_bits,
            c.max_delay_steps
        )
    }
});

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySpikingVsaOgm>()?;
    m.add_class::<PyVsaOgm>()?;
    m.add_class::<PyBhm>()?;
    Ok(())
}
