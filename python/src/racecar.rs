//! Bindings of `spikemap::envs::racecar`: the Rust simulator behind the gymnasium
//! class `spikemap.envs.racecar.RaceCarEnv` (which adds spaces, seeding and
//! rendering).

use crate::errors::{invalid_parameter, to_py};
use numpy::PyReadonlyArray1;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use spikemap::envs::racecar::{
    mapfile, procedural, render, LidarParams, ProceduralParams, RaceCar, RaceCarConfig,
    RaceCarEpisode, RewardTerms, StartMode, VehicleParams, VehicleState,
};
use spikemap::geometry::Pose;
use spikemap_python_macros::guarded;
use std::path::Path;

/// `walls()`'s result: wall mask `[ix, iy]`, raster origin (m), cell side (m).
type WallRaster<'py> = (Bound<'py, PyArray2<u8>>, (f64, f64), f64);

/// `episode_state()`'s result: generator state, vehicle `(x_m, y_m,
/// yaw_rad, speed_mps, steering_rad, yaw_rate_radps, slip_rad)`, held scan
/// (m), steps, last and net progress (m), collided, last reward terms
/// `(velocity, steering, obstacle, collision)`.
type EpisodeState<'py> = (
    (u64, u64, u64, u64),
    (f64, f64, f64, f64, f64, f64, f64),
    Bound<'py, PyArray1<f64>>,
    u64,
    f64,
    f64,
    bool,
    (f64, f64, f64, f64),
);

fn unsigned(name: &str, v: &Bound<'_, PyAny>) -> PyResult<u64> {
    v.extract::<u64>().map_err(|_| {
        invalid_parameter(format!(
            "`{name}` must be an integer in [0, 2**64), got {v}"
        ))
    })
}

/// Steps of [`PyRaceCar::run`] between signal checks (about 0.1 s).
const RUN_SLICE_STEPS: u64 = 1024;

/// Race-car simulator (see the Rust docs of `spikemap::envs::racecar`).
///
/// `map_yaml=None` generates the procedural track `procedural_seed`. A
/// setting left at `None` takes its Rust default (`RaceCarConfig`,
/// `LidarParams`, `ProceduralParams`; `racecar_defaults()` lists them). A map
/// YAML's `image` must lie in the YAML's folder unless
/// `allow_image_outside_map_folder=True` (for trusted maps only).
/// `step(steering, motor)` returns `(reward, terminated, truncated,
/// collision)`; `lidar()` is the latest scan.
///
/// Example:
///     >>> from spikemap._core import RaceCarSim
///     >>> sim = RaceCarSim(None, procedural_seed=0)
///     >>> reward, terminated, truncated, collision = sim.step(0.0, 1.0)
///     >>> (terminated, truncated, collision), sim.lidar().shape
///     ((False, False, False), (1080,))
///     >>> sim.info()["speed_mps"] > 0
///     True
#[pyclass(name = "RaceCarSim", module = "spikemap._core")]
pub struct PyRaceCar {
    inner: RaceCar,
}

fn finite(name: &str, v: f64) -> PyResult<f64> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(invalid_parameter(format!(
            "`{name}` must be finite, got {v}"
        )))
    }
}

#[guarded]
#[pymethods]
impl PyRaceCar {
    #[new]
    #[pyo3(signature = (map_yaml=None, *, procedural_seed=0, track_width_m=None, start_pose=None,
                        seed=0, lidar_beams=None, lidar_range_m=None, lidar_noise=None,
                        lidar_every_n_steps=None, lidar_parallel=None, pose_noise_std=None,
                        velocity_noise_std=None, time_limit_s=None, laps=None,
                        terminate_on_collision=None, random_start_clearance_m=None,
                        allow_image_outside_map_folder=false))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        map_yaml: Option<&str>,
        procedural_seed: u64,
        track_width_m: Option<f64>,
        start_pose: Option<(f64, f64, f64)>,
        seed: u64,
        lidar_beams: Option<i64>,
        lidar_range_m: Option<f64>,
        lidar_noise: Option<f64>,
        lidar_every_n_steps: Option<i64>,
        lidar_parallel: Option<bool>,
        pose_noise_std: Option<f64>,
        velocity_noise_std: Option<f64>,
        time_limit_s: Option<f64>,
        laps: Option<f64>,
        terminate_on_collision: Option<bool>,
        random_start_clearance_m: Option<f64>,
        allow_image_outside_map_folder: bool,
    ) -> PyResult<Self> {
        let (c, l, p) = (
            RaceCarConfig::default(),
            LidarParams::default(),
            ProceduralParams::default(),
        );
        let start = match start_pose {
            Some((x, y, yaw)) => Pose::new(
                finite("start_pose", x)?,
                finite("start_pose", y)?,
                finite("start_pose", yaw)?,
            ),
            None => Pose::default(),
        };
        let track = match map_yaml {
            Some(path) => {
                let images = if allow_image_outside_map_folder {
                    mapfile::ImagePaths::Anywhere
                } else {
                    mapfile::ImagePaths::InsideMapFolder
                };
                mapfile::load_map_yaml_with(Path::new(path), start, images).map_err(to_py)?
            }
            None => {
                if start_pose.is_some() {
                    return Err(invalid_parameter(
                        "`start_pose` applies to map files; a procedural track starts at its own start",
                    ));
                }
                let p = ProceduralParams {
                    width_m: track_width_m.unwrap_or(p.width_m),
                    ..p
                };
                procedural::generate(procedural_seed, &p).map_err(to_py)?
            }
        };
        let n_beams = match lidar_beams {
            Some(n) => usize::try_from(n)
                .map_err(|_| invalid_parameter(format!("`lidar_beams` must be >= 1, got {n}")))?,
            None => l.n_beams,
        };
        let every = match lidar_every_n_steps {
            Some(n) => usize::try_from(n).map_err(|_| {
                invalid_parameter(format!("`lidar_every_n_steps` must be >= 1, got {n}"))
            })?,
            None => c.lidar_every_n_steps,
        };
        let lidar = LidarParams {
            n_beams,
            max_range_m: lidar_range_m.unwrap_or(l.max_range_m),
            noise_frac: lidar_noise.unwrap_or(l.noise_frac),
            ..l
        };
        let config = RaceCarConfig {
            time_limit_s: time_limit_s.unwrap_or(c.time_limit_s),
            laps: laps.unwrap_or(c.laps),
            terminate_on_collision: terminate_on_collision.unwrap_or(c.terminate_on_collision),
            lidar_every_n_steps: every,
            lidar_parallel: lidar_parallel.unwrap_or(c.lidar_parallel),
            pose_noise_std: pose_noise_std.unwrap_or(c.pose_noise_std),
            velocity_noise_std: velocity_noise_std.unwrap_or(c.velocity_noise_std),
            random_start_clearance_m: random_start_clearance_m
                .unwrap_or(c.random_start_clearance_m),
            ..c
        };
        let inner =
            RaceCar::new(track, VehicleParams::default(), lidar, config, seed).map_err(to_py)?;
        Ok(PyRaceCar { inner })
    }

    /// Starts a new episode; `seed` reseeds noise and random starts.
    #[pyo3(signature = (seed=None, random_start=false))]
    fn reset(&mut self, seed: Option<u64>, random_start: bool) -> PyResult<()> {
        let mode = if random_start {
            StartMode::Random
        } else {
            StartMode::Grid
        };
        self.inner.reset(seed, mode).map_err(to_py)
    }

    /// One 10 ms step; returns `(reward, terminated, truncated, collision)`.
    fn step(&mut self, steering: f64, motor: f64) -> PyResult<(f64, bool, bool, bool)> {
        let o = self.inner.step(steering, motor).map_err(to_py)?;
        Ok((o.reward.total(), o.terminated, o.truncated, o.collision))
    }

    /// Steps `n` times with constant commands, resetting (grid start) when an
    /// episode ends; returns the number of episodes ended. For benchmarks.
    /// Runs in slices of [`RUN_SLICE_STEPS`] steps without the GIL and
    /// checks for signals (KeyboardInterrupt) between them, so a long run
    /// can be stopped; the steps before the interrupt stay done.
    fn run(&mut self, py: Python<'_>, n: u64, steering: f64, motor: f64) -> PyResult<u64> {
        let mut ended = 0;
        let mut left = n;
        while left > 0 {
            let slice = left.min(RUN_SLICE_STEPS);
            let sim = &mut self.inner;
            ended += py
                .detach(|| -> spikemap::Result<u64> {
                    let mut ended = 0;
                    for _ in 0..slice {
                        let o = sim.step(steering, motor)?;
                        if o.terminated || o.truncated {
                            ended += 1;
                            sim.reset(None, StartMode::Grid)?;
                        }
                    }
                    Ok(ended)
                })
                .map_err(to_py)?;
            left -= slice;
            py.check_signals()?;
        }
        Ok(ended)
    }

    /// The episode's dynamic state as a tuple (see `restore_episode`).
    fn episode_state<'py>(&self, py: Python<'py>) -> EpisodeState<'py> {
        let e = self.inner.episode();
        let v = e.vehicle;
        let r = e.last_reward;
        let s = e.rng_state;
        (
            (s[0], s[1], s[2], s[3]),
            v.to_array().into(),
            e.ranges_m.into_pyarray(py),
            e.steps,
            e.last_progress_m,
            e.net_progress_m,
            e.collided,
            (r.velocity, r.steering, r.obstacle, r.collision),
        )
    }

    /// Continues an episode saved with `episode_state()` on a simulator
    /// built with the same settings. A state no episode can reach raises
    /// `InvalidParameterError` (or `ShapeError` for a scan of another beam
    /// count) and changes nothing.
    #[allow(clippy::too_many_arguments)]
    fn restore_episode(
        &mut self,
        rng_state: (
            Bound<'_, PyAny>,
            Bound<'_, PyAny>,
            Bound<'_, PyAny>,
            Bound<'_, PyAny>,
        ),
        vehicle: (f64, f64, f64, f64, f64, f64, f64),
        ranges_m: PyReadonlyArray1<'_, f64>,
        steps: Bound<'_, PyAny>,
        last_progress_m: f64,
        net_progress_m: f64,
        collided: bool,
        last_reward: (f64, f64, f64, f64),
    ) -> PyResult<()> {
        let (velocity, steering, obstacle, collision) = last_reward;
        let e = RaceCarEpisode {
            rng_state: [
                unsigned("rng_state", &rng_state.0)?,
                unsigned("rng_state", &rng_state.1)?,
                unsigned("rng_state", &rng_state.2)?,
                unsigned("rng_state", &rng_state.3)?,
            ],
            vehicle: VehicleState::from_array(vehicle.into()),
            ranges_m: ranges_m.as_array().to_vec(),
            steps: unsigned("steps", &steps)?,
            last_progress_m,
            net_progress_m,
            collided,
            last_reward: RewardTerms {
                velocity,
                steering,
                obstacle,
                collision,
            },
        };
        self.inner.restore_episode(&e).map_err(to_py)
    }

    /// The latest scan (m), float32, beam order of `angles()`.
    fn lidar<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        let v: Vec<f32> = self.inner.ranges().iter().map(|&r| r as f32).collect();
        v.into_pyarray(py)
    }

    /// The latest scan (m), float64.
    fn ranges<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.ranges().to_vec().into_pyarray(py)
    }

    /// Beam angles in the car frame (rad, CCW from forward).
    fn angles<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.lidar().angles().to_vec().into_pyarray(py)
    }

    /// Observed `(x, y, yaw)` (configured noise).
    fn observed_pose(&mut self) -> (f64, f64, f64) {
        let p = self.inner.observed_pose();
        (p[0], p[1], p[2])
    }

    /// Observed body velocity `(vx, vy, yaw_rate)` (configured noise).
    fn observed_velocity(&mut self) -> (f64, f64, f64) {
        let v = self.inner.observed_velocity();
        (v[0], v[1], v[2])
    }

    /// True centre-of-mass pose `(x, y, yaw)`.
    fn pose(&self) -> (f64, f64, f64) {
        let p = self.inner.pose();
        (p.x_m, p.y_m, p.yaw_rad)
    }

    /// True sensor pose `(x, y, yaw)`.
    fn sensor_pose(&self) -> (f64, f64, f64) {
        let p = self.inner.sensor_pose();
        (p.x_m, p.y_m, p.yaw_rad)
    }

    /// Ground-truth episode state and the last reward terms. Whether the
    /// last step collided is `step()`'s fourth value (`info["collision"]`
    /// of the env), the one name for that fact.
    fn info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let c = &self.inner;
        let s = c.state();
        let r = c.last_reward();
        d.set_item("laps", c.laps())?;
        d.set_item("progress_m", c.net_progress_m())?;
        d.set_item("lap_length_m", c.track().lap_length_m())?;
        d.set_item("time_s", c.time_s())?;
        d.set_item("steps", c.steps())?;
        d.set_item("clearance_m", c.clearance_m())?;
        d.set_item("speed_mps", s.speed_mps)?;
        d.set_item("steering_rad", s.steering_rad)?;
        d.set_item("r_velocity", r.velocity)?;
        d.set_item("r_steering", r.steering)?;
        d.set_item("r_obstacle", r.obstacle)?;
        d.set_item("r_collision", r.collision)?;
        Ok(d)
    }

    /// RGB top view `(H, W, 3)` uint8: track, beams (every `beam_stride`-th), car.
    #[pyo3(signature = (max_side_px=600, beam_stride=1))]
    fn render<'py>(
        &self,
        py: Python<'py>,
        max_side_px: usize,
        beam_stride: usize,
    ) -> PyResult<Bound<'py, PyArray3<u8>>> {
        if !(16..=8192).contains(&max_side_px) {
            return Err(invalid_parameter("`max_side_px` must be in [16, 8192]"));
        }
        let img = render::render(&self.inner, max_side_px, beam_stride);
        let arr = ndarray::Array3::from_shape_vec((img.height, img.width, 3), img.data)
            .map_err(|e| invalid_parameter(e.to_string()))?;
        Ok(arr.into_pyarray(py))
    }

    /// The track's wall raster as `(walls, (x0_m, y0_m), resolution_m)`:
    /// `walls` is uint8 `(width, height)` indexed `[ix, iy]` (1 = wall), cell
    /// `(ix, iy)` covering `[x0 + ix r, x0 + (ix + 1) r) x [y0 + iy r, ...)`.
    fn walls<'py>(&self, py: Python<'py>) -> PyResult<WallRaster<'py>> {
        let t = self.inner.track();
        let (w, h) = (t.width(), t.height());
        // The raster is stored row-major by iy; transpose to [ix, iy].
        let rows = ndarray::Array2::from_shape_vec((h, w), t.wall_cells().to_vec())
            .map_err(|e| invalid_parameter(e.to_string()))?;
        let o = t.origin_m();
        Ok((
            rows.reversed_axes()
                .as_standard_layout()
                .into_owned()
                .into_pyarray(py),
            (o[0], o[1]),
            t.resolution_m(),
        ))
    }

    /// `(x_min, x_max, y_min, y_max)` of the drivable area (m).
    #[getter]
    fn drivable_bounds(&self) -> (f64, f64, f64, f64) {
        let b = self.inner.track().drivable_bounds_m();
        (b[0], b[1], b[2], b[3])
    }
    /// Lap length along the progress field (m).
    #[getter]
    fn lap_length_m(&self) -> f64 {
        self.inner.track().lap_length_m()
    }
    /// Track name.
    #[getter]
    fn track_name(&self) -> String {
        self.inner.track().name().to_string()
    }
    /// Fingerprint of the loaded track (raster, cell size, origin, start,
    /// walls): the same file loaded again gives the same number.
    #[getter]
    fn track_fingerprint(&self) -> u64 {
        self.inner.track().fingerprint()
    }
    /// LiDAR range (m).
    #[getter]
    fn max_range_m(&self) -> f64 {
        self.inner.lidar().params().max_range_m
    }
    /// Number of beams.
    #[getter]
    fn n_beams(&self) -> usize {
        self.inner.lidar().params().n_beams
    }
    /// Track start pose `(x, y, yaw)`.
    #[getter]
    fn start_pose(&self) -> (f64, f64, f64) {
        let p = self.inner.track().start();
        (p.x_m, p.y_m, p.yaw_rad)
    }
    /// Time limit (s).
    #[getter]
    fn time_limit_s(&self) -> f64 {
        self.inner.config().time_limit_s
    }
}

/// Adds the class to the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyRaceCar>()
}
