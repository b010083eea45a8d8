//! A fast 2-D F1TENTH-style race-car simulator (the paper's RaceCarGym
//! experiment, rebuilt without PyBullet).
//!
//! * [`track`]: the drivable raster, distance transform and progress field.
//! * [`mapfile`]: ROS map_server maps (YAML + PNG/PGM).
//! * [`procedural`]: the seeded track generator (the default track).
//! * [`vehicle`]: the calibrated bicycle model and footprint.
//! * [`lidar`]: the 1080-beam LiDAR.
//! * [`render`]: an RGB top view.
//! * [`RaceCar`]: one episode's state, the step, the paper's reward.
//!
//! # Reward (paper, RaceCarGym section), per step
//!
//! * `r_velocity = v / 3.5` if `v > 0.1` else `-1`, with `v` the speed, the
//!   norm of the body velocity `(v_x, v_y)`.
//! * `r_steering = 0.1` if `|delta / 5| < 0.08` else `-|delta| / 15`, with
//!   `delta` the normalised steering command in [-1, 1]. The paper prints
//!   `-delta / 15`, which would reward steering one way; the magnitude is
//!   used so both directions are penalised alike.
//! * `r_obstacle = d - 0.4`, `d` the distance (m) from the centre of mass to
//!   the nearest wall (distance transform, noise-free).
//! * `r_collision = -100` on the step the footprint touches a wall.
//!
//! `r = r_velocity + r_steering + r_obstacle + r_collision`.
//!
//! # Episode
//!
//! Terminates on a collision (configurable) or once the net progress along
//! the track reaches `laps` laps; truncates at `time_limit_s` (120 s).
//! Laps are counted from the progress field: the per-step change in
//! progress is unwrapped (a jump of more than half a lap means the start line
//! was crossed), so laps count correctly at any step length below half a lap,
//! and driving backwards over the line takes progress away.
//!
//! # Differences from racecar_gym (reference notes, section 2)
//!
//! * Observations describe the state after the step (racecar_gym returns
//!   the state before it, a one-step delay that is not reproduced).
//! * LiDAR: the true range times `1 + U(-0.05, 0.05)` (the paper's setting)
//!   instead of racecar_gym's `(range + 0.25) * U(0.97, 1.03)`; misses read
//!   exactly 15 m; a fresh scan every step by default
//!   ([`RaceCarConfig::lidar_every_n_steps`] = 4 gives racecar_gym's 25 Hz).
//! * The time limit truncates (racecar_gym reports it as terminated), a
//!   collision terminates by default (racecar_gym only on berlin, montreal
//!   and torino) and laps come from net progress (racecar_gym's checkpoint
//!   scheme can miss the one-pixel finish line at large steps).
//! * Rigid-body effects PyBullet simulates (wheel slip, load transfer,
//!   sliding along walls) are replaced by the calibrated curves of
//!   [`vehicle`].

pub mod lidar;
pub mod mapfile;
pub mod procedural;
pub mod render;
pub mod track;
pub mod vehicle;

pub use lidar::{Lidar, LidarParams};
pub use procedural::ProceduralParams;
pub use track::Track;
pub use vehicle::{Vehicle, VehicleParams, VehicleState};

use crate::error::{require_non_negative, require_positive, Error, Result};
use crate::geometry::Pose;
use crate::rng::Rng;

/// Most steps a restored episode may have run: its time `steps dt` is
/// exact in f64 below it (2^53), and no episode comes near.
pub const MAX_RESTORED_STEPS: u64 = 1 << 53;

/// Most points the collision check may sample over the car's footprint
/// (at half a map cell): a map much finer than the car is refused when the
/// car is made rather than exhausting memory at its first step.
pub const MAX_FOOTPRINT_SAMPLES: usize = 1 << 20;

/// Episode and sensor settings.
#[derive(Debug, Clone, PartialEq)]
pub struct RaceCarConfig {
    /// Physics step (s).
    pub dt_s: f64,
    /// Episode time limit (s); reaching it truncates.
    pub time_limit_s: f64,
    /// Laps to finish an episode.
    pub laps: f64,
    /// End the episode on a wall collision (else the car stops at the wall).
    pub terminate_on_collision: bool,
    /// Scan every this many steps, holding the scan between (racecar_gym: 4).
    pub lidar_every_n_steps: usize,
    /// Cast beams in parallel on rayon's current pool.
    pub lidar_parallel: bool,
    /// Gaussian noise on the observed position (m) and yaw (rad).
    pub pose_noise_std: f64,
    /// Gaussian noise on the observed velocity (m/s, rad/s).
    pub velocity_noise_std: f64,
    /// Minimum wall clearance (m) of a random start.
    pub random_start_clearance_m: f64,
    /// Reward: `lambda_0` (speed scale).
    pub reward_speed_scale: f64,
    /// Reward: `lambda_1` (minimum speed).
    pub reward_min_speed: f64,
    /// Reward: subtracted from the wall distance.
    pub reward_obstacle_offset_m: f64,
    /// Reward: collision penalty (positive number, subtracted).
    pub reward_collision_penalty: f64,
}

impl Default for RaceCarConfig {
    fn default() -> Self {
        RaceCarConfig {
            dt_s: 0.01,
            time_limit_s: 120.0,
            laps: 1.0,
            terminate_on_collision: true,
            lidar_every_n_steps: 1,
            lidar_parallel: false,
            pose_noise_std: 0.0,
            velocity_noise_std: 0.0,
            random_start_clearance_m: 0.5,
            reward_speed_scale: 3.5,
            reward_min_speed: 0.1,
            reward_obstacle_offset_m: 0.4,
            reward_collision_penalty: 100.0,
        }
    }
}

impl RaceCarConfig {
    fn validate(&self) -> Result<()> {
        require_positive("dt_s", self.dt_s)?;
        require_positive("time_limit_s", self.time_limit_s)?;
        require_positive("laps", self.laps)?;
        require_non_negative("pose_noise_std", self.pose_noise_std)?;
        require_non_negative("velocity_noise_std", self.velocity_noise_std)?;
        require_non_negative("random_start_clearance_m", self.random_start_clearance_m)?;
        require_positive("reward_speed_scale", self.reward_speed_scale)?;
        if self.lidar_every_n_steps == 0 {
            return Err(Error::param("lidar_every_n_steps", "must be at least 1"));
        }
        if self.dt_s > 0.05 {
            return Err(Error::param(
                "dt_s",
                "must be at most 0.05 s (the calibration is for 0.01 s)",
            ));
        }
        Ok(())
    }
}

/// The reward terms of one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RewardTerms {
    /// `r_velocity`.
    pub velocity: f64,
    /// `r_steering`.
    pub steering: f64,
    /// `r_obstacle`.
    pub obstacle: f64,
    /// `r_collision`.
    pub collision: f64,
}

impl RewardTerms {
    /// The sum `r`.
    pub fn total(&self) -> f64 {
        self.velocity + self.steering + self.obstacle + self.collision
    }
}

/// The outcome of one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutcome {
    /// Reward terms (sum: [`RewardTerms::total`]).
    pub reward: RewardTerms,
    /// Episode over (collision or laps done).
    pub terminated: bool,
    /// Time limit reached.
    pub truncated: bool,
    /// The footprint touched a wall this step.
    pub collision: bool,
}

/// How [`RaceCar::reset`] places the car.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StartMode {
    /// At the track's start pose.
    Grid,
    /// At a random drivable cell with enough clearance, facing along the
    /// track (the direction in which progress grows).
    Random,
}

/// The dynamic state of a [`RaceCar`] episode: everything that changes
/// while it runs (the track, vehicle, LiDAR and configuration do not), so
/// that [`RaceCar::restore_episode`] on a car built with the same settings
/// continues the episode exactly.
#[derive(Debug, Clone, PartialEq)]
pub struct RaceCarEpisode {
    /// The noise and random-start generator ([`Rng::state`]).
    pub rng_state: [u64; 4],
    /// The vehicle's state.
    pub vehicle: VehicleState,
    /// The held LiDAR scan (m), one range per beam.
    pub ranges_m: Vec<f64>,
    /// Steps taken in the episode.
    pub steps: u64,
    /// Progress along the lap at the last step (m).
    pub last_progress_m: f64,
    /// Net progress since the start (m; laps = this / lap length).
    pub net_progress_m: f64,
    /// Whether the car has hit a wall in this episode.
    pub collided: bool,
    /// The last step's reward terms.
    pub last_reward: RewardTerms,
}

/// The race-car environment core: one car on one track.
#[derive(Debug, Clone)]
pub struct RaceCar {
    track: Track,
    vehicle: Vehicle,
    lidar: Lidar,
    config: RaceCarConfig,
    rng: Rng,
    state: VehicleState,
    ranges: Vec<f64>,
    steps: u64,
    last_progress_m: f64,
    net_progress_m: f64,
    collided: bool,
    last_reward: RewardTerms,
    footprint_buf: Vec<[f64; 2]>,
}

impl RaceCar {
    /// A car on `track`, reset to the start pose with noise seeded by `seed`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for invalid settings.
    pub fn new(
        track: Track,
        vehicle: VehicleParams,
        lidar: LidarParams,
        config: RaceCarConfig,
        seed: u64,
    ) -> Result<RaceCar> {
        config.validate()?;
        let vehicle = Vehicle::new(vehicle)?;
        let lidar = Lidar::new(lidar)?;
        // The collision check samples the footprint at half a cell.
        let (nx, ny) = vehicle.footprint_intervals(track.resolution_m() / 2.0);
        let samples = (nx as u128 + 1) * (ny as u128 + 1);
        if samples > MAX_FOOTPRINT_SAMPLES as u128 {
            return Err(Error::param(
                "resolution",
                format!(
                    "a map of {} m per cell is too fine for the car: its collision check would \
                     sample {samples} points of the footprint every step (at most \
                     {MAX_FOOTPRINT_SAMPLES}); coarsen the map",
                    track.resolution_m()
                ),
            ));
        }
        let mut car = RaceCar {
            track,
            vehicle,
            lidar,
            config,
            rng: Rng::new(seed),
            state: VehicleState::default(),
            ranges: Vec::new(),
            steps: 0,
            last_progress_m: 0.0,
            net_progress_m: 0.0,
            collided: false,
            last_reward: RewardTerms::default(),
            footprint_buf: Vec::new(),
        };
        car.reset(Some(seed), StartMode::Grid)?;
        Ok(car)
    }

    /// Starts a new episode. `seed` reseeds the noise and random starts.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] if a random start finds no cell with the
    /// required clearance.
    pub fn reset(&mut self, seed: Option<u64>, mode: StartMode) -> Result<()> {
        if let Some(s) = seed {
            self.rng = Rng::new(s);
        }
        let start = match mode {
            StartMode::Grid => self.track.start(),
            StartMode::Random => self.random_start()?,
        };
        self.state = VehicleState {
            x_m: start.x_m,
            y_m: start.y_m,
            yaw_rad: vehicle::wrap_angle(start.yaw_rad),
            ..Default::default()
        };
        self.steps = 0;
        self.last_progress_m = self
            .track
            .progress_at_m(start.x_m, start.y_m)
            .unwrap_or(0.0);
        self.net_progress_m = 0.0;
        self.collided = false;
        self.last_reward = RewardTerms::default();
        self.scan();
        Ok(())
    }

    fn random_start(&mut self) -> Result<Pose> {
        let t = &self.track;
        let need = self.config.random_start_clearance_m;
        let candidates: Vec<usize> = (0..t.width() * t.height())
            .filter(|&i| {
                t.wall_cells()[i] == 0
                    && (t.clearance_cells()[i] as f64 - 0.5) * t.resolution_m() >= need
            })
            .collect();
        if candidates.is_empty() {
            return Err(Error::param(
                "random_start_clearance_m",
                "no drivable cell has that much clearance",
            ));
        }
        let i = candidates[self.rng.below(candidates.len() as u64) as usize];
        let (ix, iy) = (i % t.width(), i / t.width());
        let (x, y) = t.cell_centre(ix, iy);
        // Face along the progress gradient: towards the neighbour (within
        // 0.5 m) with the largest increase of progress, without wrapping.
        let here = t.progress_at_m(x, y).unwrap_or(0.0);
        let mut best = (f64::NEG_INFINITY, 0.0);
        for k in 0..32 {
            let a = k as f64 * std::f64::consts::TAU / 32.0;
            let (px, py) = (x + 0.5 * a.cos(), y + 0.5 * a.sin());
            if let Some(p) = t.progress_at_m(px, py) {
                let d = p - here;
                if d.abs() < t.lap_length_m() / 2.0 && d > best.0 {
                    best = (d, a);
                }
            }
        }
        Ok(Pose::new(x, y, best.1))
    }

    fn scan(&mut self) {
        let sensor = self.lidar.sensor_pose(self.pose());
        let mut ranges = std::mem::take(&mut self.ranges);
        self.lidar
            .cast_exact(&self.track, sensor, self.config.lidar_parallel, &mut ranges);
        self.lidar.add_noise(&mut ranges, &mut self.rng);
        self.ranges = ranges;
    }

    fn footprint_hits_wall(&mut self) -> bool {
        let s = &self.state;
        // Fast path: the whole footprint is inside the clearance disc.
        if self.track.clearance_m(s.x_m, s.y_m)
            > self.vehicle.footprint_radius_m() + self.track.resolution_m()
        {
            return false;
        }
        let mut buf = std::mem::take(&mut self.footprint_buf);
        self.vehicle
            .footprint_points(s, self.track.resolution_m() / 2.0, &mut buf);
        let hit = buf.iter().any(|p| !self.track.is_drivable(p[0], p[1]));
        self.footprint_buf = buf;
        hit
    }

    /// Advances one `dt` with normalised `steering` (+1 = right) and `motor`
    /// (+1 = full throttle, < 0 brakes).
    ///
    /// # Errors
    /// [`Error::NonFinite`] for NaN or infinite commands (the state is
    /// unchanged).
    pub fn step(&mut self, steering: f64, motor: f64) -> Result<StepOutcome> {
        let bad = [steering, motor].iter().filter(|v| !v.is_finite()).count();
        if bad > 0 {
            return Err(Error::NonFinite {
                name: "action",
                count: bad,
            });
        }
        let steering = steering.clamp(-1.0, 1.0);
        let motor = motor.clamp(-1.0, 1.0);
        let before = self.state;
        self.vehicle
            .step(&mut self.state, steering, motor, self.config.dt_s);
        self.steps = self.steps.saturating_add(1);
        let collision = self.footprint_hits_wall();
        if collision && !self.config.terminate_on_collision {
            // Stop at the wall: back to the last free pose, speed lost.
            self.state = VehicleState {
                speed_mps: 0.0,
                yaw_rate_radps: 0.0,
                slip_rad: 0.0,
                ..before
            };
        }
        self.collided |= collision;
        self.update_progress();
        if self.steps % self.config.lidar_every_n_steps as u64 == 0 {
            self.scan();
        }
        let cfg = &self.config;
        let (vx, vy) = self.state.body_velocity();
        let v = (vx * vx + vy * vy).sqrt();
        let reward = RewardTerms {
            velocity: if v > cfg.reward_min_speed {
                v / cfg.reward_speed_scale
            } else {
                -1.0
            },
            steering: if (steering / 5.0).abs() < 0.08 {
                0.1
            } else {
                -steering.abs() / 15.0
            },
            obstacle: self.track.clearance_m(self.state.x_m, self.state.y_m)
                - cfg.reward_obstacle_offset_m,
            collision: if collision {
                -cfg.reward_collision_penalty
            } else {
                0.0
            },
        };
        self.last_reward = reward;
        let laps_done = self.laps() >= cfg.laps;
        let terminated = (collision && cfg.terminate_on_collision) || laps_done;
        let truncated = !terminated && self.time_s() >= cfg.time_limit_s - 1e-9;
        Ok(StepOutcome {
            reward,
            terminated,
            truncated,
            collision,
        })
    }

    /// Progress along the track, unwrapped across the start line: a change
    /// of more than half a lap means the line was crossed.
    fn update_progress(&mut self) {
        if let Some(p) = self.track.progress_at_m(self.state.x_m, self.state.y_m) {
            let lap = self.track.lap_length_m();
            let mut d = p - self.last_progress_m;
            if d < -lap / 2.0 {
                d += lap;
            } else if d > lap / 2.0 {
                d -= lap;
            }
            self.net_progress_m += d;
            self.last_progress_m = p;
        }
    }

    /// Moves the car to `pose` at rest (as if it had driven there: progress
    /// and laps are updated, and a fresh scan is taken). For scripted runs
    /// and tests; the collision flag is not changed.
    ///
    /// # Errors
    /// [`Error::NonFinite`] for a non-finite pose.
    pub fn teleport(&mut self, pose: Pose) -> Result<()> {
        let bad = [pose.x_m, pose.y_m, pose.yaw_rad]
            .iter()
            .filter(|v| !v.is_finite())
            .count();
        if bad > 0 {
            return Err(Error::NonFinite {
                name: "pose",
                count: bad,
            });
        }
        self.state = VehicleState {
            x_m: pose.x_m,
            y_m: pose.y_m,
            yaw_rad: vehicle::wrap_angle(pose.yaw_rad),
            ..Default::default()
        };
        self.update_progress();
        self.scan();
        Ok(())
    }

    /// The episode's dynamic state (see [`RaceCarEpisode`]).
    pub fn episode(&self) -> RaceCarEpisode {
        RaceCarEpisode {
            rng_state: self.rng.state(),
            vehicle: self.state,
            ranges_m: self.ranges.clone(),
            steps: self.steps,
            last_progress_m: self.last_progress_m,
            net_progress_m: self.net_progress_m,
            collided: self.collided,
            last_reward: self.last_reward,
        }
    }

    /// Continues a saved episode (see [`RaceCarEpisode`]).
    ///
    /// # Errors
    /// [`Error::NonFinite`] for non-finite values; [`Error::Shape`] if the
    /// scan has another number of beams than this car's LiDAR;
    /// [`Error::InvalidParameter`] for a range outside `[0, max_range]`, a
    /// negative speed, a heading outside `[-pi, pi]` or the all-zero
    /// generator state. The car is unchanged on error.
    pub fn restore_episode(&mut self, e: &RaceCarEpisode) -> Result<()> {
        let v = &e.vehicle;
        let r = &e.last_reward;
        let scalars = [
            e.last_progress_m,
            e.net_progress_m,
            r.velocity,
            r.steering,
            r.obstacle,
            r.collision,
        ];
        let bad = v
            .to_array()
            .iter()
            .chain(&scalars)
            .chain(&e.ranges_m)
            .filter(|x| !x.is_finite())
            .count();
        if bad > 0 {
            return Err(Error::NonFinite {
                name: "episode",
                count: bad,
            });
        }
        if e.ranges_m.len() != self.ranges.len() {
            return Err(Error::Shape(format!(
                "the scan has {} ranges, this LiDAR {} beams",
                e.ranges_m.len(),
                self.ranges.len()
            )));
        }
        let max = self.lidar.params().max_range_m;
        if let Some(x) = e.ranges_m.iter().find(|&&x| !(0.0..=max).contains(&x)) {
            return Err(Error::param(
                "ranges_m",
                format!("{x} is outside [0, {max}]"),
            ));
        }
        if v.speed_mps < 0.0 {
            return Err(Error::param(
                "speed_mps",
                format!("must be >= 0, got {}", v.speed_mps),
            ));
        }
        // What the dynamics allow (with room for rounding and for one
        // step's overshoot of the top speed): a larger value is no
        // episode's, and a huge one would make the rewards infinite.
        let p = self.vehicle.params();
        let speed_limit = 2.0 * self.vehicle.top_speed_mps();
        let max_curvature = p.max_steering_rad.tan() / (p.l_front_m + p.l_rear_m);
        let bounds = [
            ("speed_mps", v.speed_mps, speed_limit),
            (
                "steering_rad",
                v.steering_rad.abs(),
                p.max_steering_rad * (1.0 + 1e-9),
            ),
            (
                "yaw_rate_radps",
                v.yaw_rate_radps.abs(),
                speed_limit * max_curvature,
            ),
            (
                "slip_rad",
                v.slip_rad.abs(),
                (p.l_rear_m * max_curvature).atan() * (1.0 + 1e-9),
            ),
        ];
        // How far the car can have gone in `steps` steps (the progress
        // field moves by up to two cells more per step than the car).
        let t = &self.track;
        let steps = e.steps.min(MAX_RESTORED_STEPS) as f64;
        let travel = steps * (speed_limit * self.config.dt_s + 2.0 * t.resolution_m());
        let [x0, y0] = t.origin_m();
        let reach = travel + self.vehicle.footprint_radius_m();
        let off_raster = |x: f64, lo: f64, cells: usize| {
            (lo - x)
                .max(x - (lo + cells as f64 * t.resolution_m()))
                .max(0.0)
        };
        let place = [
            ("steps", e.steps as f64, MAX_RESTORED_STEPS as f64),
            ("x_m", off_raster(v.x_m, x0, t.width()), reach),
            ("y_m", off_raster(v.y_m, y0, t.height()), reach),
            (
                "net_progress_m",
                e.net_progress_m.abs(),
                travel + t.lap_length_m(),
            ),
            (
                "last_progress_m",
                (e.last_progress_m - t.lap_length_m() / 2.0).abs(),
                t.lap_length_m() / 2.0,
            ),
        ];
        if let Some((name, value, limit)) = bounds
            .into_iter()
            .chain(place)
            .find(|&(_, x, limit)| x > limit)
        {
            return Err(Error::param(
                name,
                format!("{value} (in magnitude) is beyond what this car reaches ({limit})"),
            ));
        }
        let pi = std::f64::consts::PI;
        if !(-pi..=pi).contains(&v.yaw_rad) {
            return Err(Error::param(
                "yaw_rad",
                format!("must be in [-pi, pi], got {}", v.yaw_rad),
            ));
        }
        let rng = Rng::from_state(e.rng_state)
            .ok_or_else(|| Error::param("rng_state", "the all-zero state is not a generator's"))?;
        self.rng = rng;
        self.state = *v;
        self.ranges.copy_from_slice(&e.ranges_m);
        self.steps = e.steps;
        self.last_progress_m = e.last_progress_m;
        self.net_progress_m = e.net_progress_m;
        self.collided = e.collided;
        self.last_reward = *r;
        Ok(())
    }

    /// The track.
    pub fn track(&self) -> &Track {
        &self.track
    }
    /// The vehicle model.
    pub fn vehicle(&self) -> &Vehicle {
        &self.vehicle
    }
    /// The LiDAR.
    pub fn lidar(&self) -> &Lidar {
        &self.lidar
    }
    /// The settings.
    pub fn config(&self) -> &RaceCarConfig {
        &self.config
    }
    /// The true vehicle state.
    pub fn state(&self) -> &VehicleState {
        &self.state
    }
    /// The true centre-of-mass pose.
    pub fn pose(&self) -> Pose {
        Pose::new(self.state.x_m, self.state.y_m, self.state.yaw_rad)
    }
    /// The latest scan (m, noisy as configured), beam order of
    /// [`Lidar::angles`].
    pub fn ranges(&self) -> &[f64] {
        &self.ranges
    }
    /// Sensor pose of the latest scan's car pose.
    pub fn sensor_pose(&self) -> Pose {
        self.lidar.sensor_pose(self.pose())
    }
    /// Observed pose `(x, y, yaw)` with the configured noise (draws from
    /// the env's generator).
    pub fn observed_pose(&mut self) -> [f64; 3] {
        let s = self.config.pose_noise_std;
        let p = self.pose();
        if s == 0.0 {
            return [p.x_m, p.y_m, p.yaw_rad];
        }
        [
            p.x_m + s * self.rng.normal(),
            p.y_m + s * self.rng.normal(),
            vehicle::wrap_angle(p.yaw_rad + s * self.rng.normal()),
        ]
    }
    /// Observed body velocity `(v_x, v_y, yaw rate)` with the configured noise.
    pub fn observed_velocity(&mut self) -> [f64; 3] {
        let (vx, vy) = self.state.body_velocity();
        let w = self.state.yaw_rate_radps;
        let s = self.config.velocity_noise_std;
        if s == 0.0 {
            return [vx, vy, w];
        }
        [
            vx + s * self.rng.normal(),
            vy + s * self.rng.normal(),
            w + s * self.rng.normal(),
        ]
    }
    /// Steps since reset.
    pub fn steps(&self) -> u64 {
        self.steps
    }
    /// Simulated time since reset (s).
    pub fn time_s(&self) -> f64 {
        self.steps as f64 * self.config.dt_s
    }
    /// Net progress along the track since reset (m; negative when backwards).
    pub fn net_progress_m(&self) -> f64 {
        self.net_progress_m
    }
    /// Net laps since reset (net progress / lap length).
    pub fn laps(&self) -> f64 {
        self.net_progress_m / self.track.lap_length_m()
    }
    /// Whether any collision happened since reset.
    pub fn collided(&self) -> bool {
        self.collided
    }
    /// Distance from the centre of mass to the nearest wall (m).
    pub fn clearance_m(&self) -> f64 {
        self.track.clearance_m(self.state.x_m, self.state.y_m)
    }
    /// The last step's reward terms.
    pub fn last_reward(&self) -> RewardTerms {
        self.last_reward
    }
}
