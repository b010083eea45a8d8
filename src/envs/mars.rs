//! MarsExplorer: explore an unknown square grid world with a LiDAR.
//!
//! A rebuild of the environment of Koutras et al. (2021) as the seed paper
//! uses it (levels 1, 5, 10 = 20 x 20, 30 x 30, 40 x 40 cells).
//!
//! # World
//! `N x N` cells indexed `(ix, iy)`, `ix` along x (axis 0), `iy` along y
//! (axis 1). In the world frame of [`crate::geometry::GridSpec`] with bounds
//! `(0, N, 0, N)` and 1 m cells, cell `(ix, iy)` covers `[ix, ix+1) x [iy, iy+1)`
//! and the agent stands at its centre `(ix + 0.5, iy + 0.5)`, heading 0.
//!
//! # Layouts (the original generator's two modes)
//! Rectangular blocks with sides uniform in `[block_min, block_max]`
//! (inclusive) from their anchor (lowest corner), clipped to the map; blocks
//! may overlap. The start cell is always cleared (the original can start the
//! agent inside an obstacle, about a quarter of its level episodes).
//!
//! * [`LayoutKind::Random`]: `n_blocks` anchors uniform in
//!   `[margin, N-1-margin)^2`. [`MarsConfig::for_size`] scales the
//!   original's 12 blocks of 2 x 2 on 21 x 21 (density about 10%) with the
//!   area.
//! * [`LayoutKind::Grid`] (the original's "levels"): `rows x cols` anchors
//!   at `trunc(linspace(margin, N-1-margin, rows))` (same for columns), each
//!   moved along each axis by an offset uniform in `{-noise, ..., noise-1}`
//!   (`{0}` for noise 0: the original's asymmetric range) and clipped into
//!   the map.
//!
//! The paper names its levels 1, 5 and 10 after the original's training
//! levels and changes only the map side (20, 30, 40), so
//! [`MarsConfig::level`] uses those levels' layouts: a 3 x 3 grid with noise
//! 1 and 1 x 1 blocks (level 1), noise 2 and 1 x 1 (level 5), noise 3 and
//! 1..3 x 1..3 blocks (level 10; the original's `obstacle_size` bounds are
//! exclusive, so its `[2, 2]` is 1 x 1 and `[4, 4]` is 1..3). Level 1 is
//! then about 2% obstacles, against 10% for the random mode.
//!
//! # LiDAR
//! `n_rays` rays at `theta_k = 2 pi k / n_rays`, direction `(cos, sin)` in
//! `(x, y)`. As in the original, each ray is sampled at `ray_samples` evenly
//! spaced distances `t_j = j r / (ray_samples - 1)` from the agent's cell
//! centre, and each sample is rounded to the cell `(ix + round(t cos),
//! iy + round(t sin))` (rounding half up, so the table of cells per ray is
//! the same from every cell). Walking the cells in order, a ray stops at the
//! first cell outside the map (the border is not a wall) or at the first
//! obstacle cell, which is seen too. Every cell a ray passes becomes explored.
//!
//! The reported range of a ray is `r` (the maximum) when it hits nothing, and
//! otherwise the distance to the middle of the ray's chord through the hit
//! cell, so that the ray's end point `p + range (cos, sin)` lies inside the
//! obstacle cell (the original reports the distance to the cell's centre,
//! which can put the end point in a neighbouring cell).
//!
//! Differences from the original code, deliberately: samples outside the
//! map are dropped (the original clips them onto the border row and so
//! reveals border cells no ray reaches); cells behind the hit obstacle are
//! never revealed (the original's `range + 0.5` can reveal one on axis-aligned
//! rays).
//!
//! # Step
//! Actions move one cell: 0 `+x`, 1 `-x`, 2 `+y`, 3 `-y` (the original's
//! order; with y up these are right, left, up, down). An invalid move (into an
//! obstacle or off the map) leaves the agent in place and ends the episode.
//! The reward is given by [`MarsReward`]; the episode is truncated after
//! `max_steps` steps.
//!
//! # What the paper fixes and what is chosen here
//! The paper states: the map sides of levels 1, 5, 10; 32 rays over 360
//! degrees; the observation values (0 unknown, 0.3 free, 1.0 obstacle, 0.6
//! agent); four moves; the reward pieces (new cells, -0.5 per move, +100 on
//! reaching 95% coverage, -100 for an invalid move overriding the rest).
//! It is silent on the rest, taken from the original code unless said:
//!
//! * layouts: the original training levels of the paper's level numbers
//!   (above). This choice matters most for reaching the paper's level-1
//!   rewards (117-119): on the random mode (about 10% obstacles) a random
//!   walk over valid moves scores 69 on the eval layouts and PPO with the
//!   paper's protocol 27-58; on the level layouts the walk scores 113 and
//!   PPO with the paper's protocol at 100k steps 192 (plain), 287 (BHM),
//!   275 (VSA-OGM), 3 seeds each (`results/README.md`,
//!   `benches/learning.py`);
//! * start at the corner `(0, 0)`, never inside an obstacle;
//! * LiDAR range 6 cells (the original default), every ray's cells up to
//!   and including the first obstacle become explored;
//! * `max_steps = size^2` (400 at level 1, the original's 400 on 21 x 21);
//!   the limit truncates (`truncated`, not `terminated`);
//! * coverage counts every explored cell, obstacles included; the first
//!   scan at reset is not rewarded;
//! * the bonus is added to the step's reward (the paper's "increased
//!   reward"; the original replaces it, [`MarsReward::original`]);
//! * an invalid move leaves the agent in place and terminates.

use crate::error::{require_positive, Error, Result};
use crate::rng::Rng;

/// Value of an unexplored cell in the observation.
pub const UNKNOWN: f32 = 0.0;
/// Value of an explored free cell.
pub const FREE: f32 = 0.3;
/// Value of the agent's cell.
pub const AGENT: f32 = 0.6;
/// Value of an explored obstacle cell.
pub const OBSTACLE: f32 = 1.0;

/// The four moves. With y up: right, left, up, down.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// `ix + 1`.
    PlusX = 0,
    /// `ix - 1`.
    MinusX = 1,
    /// `iy + 1`.
    PlusY = 2,
    /// `iy - 1`.
    MinusY = 3,
}

impl Action {
    /// The action with index `index` (0..4).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for an index outside 0..4.
    pub fn from_index(index: i64) -> Result<Self> {
        match index {
            0 => Ok(Action::PlusX),
            1 => Ok(Action::MinusX),
            2 => Ok(Action::PlusY),
            3 => Ok(Action::MinusY),
            _ => Err(Error::param(
                "action",
                format!("must be 0, 1, 2 or 3, got {index}"),
            )),
        }
    }

    /// `(dx, dy)` of the move.
    pub fn delta(self) -> (i64, i64) {
        match self {
            Action::PlusX => (1, 0),
            Action::MinusX => (-1, 0),
            Action::PlusY => (0, 1),
            Action::MinusY => (0, -1),
        }
    }
}

/// Reward constants.
///
/// A valid move earns `new_cells - move_cost`, where `new_cells` counts the
/// cells explored for the first time by the scan after the move (free and
/// obstacle cells alike). When the explored fraction reaches
/// `coverage_threshold` the episode terminates and the reward becomes
/// `new_cells - move_cost + bonus`, or just `bonus` when `bonus_replaces`.
/// An invalid move terminates with `collision` (into an obstacle) or
/// `out_of_bounds` (off the map), replacing the other terms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarsReward {
    /// Cost per move (subtracted).
    pub move_cost: f64,
    /// Bonus on reaching the coverage threshold.
    pub bonus: f64,
    /// Whether the bonus replaces the step reward instead of adding to it.
    pub bonus_replaces: bool,
    /// Reward for moving into an obstacle (terminal).
    pub collision: f64,
    /// Reward for moving off the map (terminal).
    pub out_of_bounds: f64,
    /// Explored fraction of all cells that ends the episode.
    pub coverage_threshold: f64,
}

impl MarsReward {
    /// The seed paper's constants: move cost 0.5, +100 at 95% coverage
    /// (added), -100 for an invalid move.
    pub fn paper() -> Self {
        MarsReward {
            move_cost: 0.5,
            bonus: 100.0,
            bonus_replaces: false,
            collision: -100.0,
            out_of_bounds: -100.0,
            coverage_threshold: 0.95,
        }
    }

    /// The original code's defaults (`explorer-v01`): move cost 0.2, 400 at
    /// 95% coverage (replacing the step reward), -400 for an invalid move.
    pub fn original() -> Self {
        MarsReward {
            move_cost: 0.2,
            bonus: 400.0,
            bonus_replaces: true,
            collision: -400.0,
            out_of_bounds: -400.0,
            coverage_threshold: 0.95,
        }
    }

    fn validate(&self) -> Result<()> {
        let finite = [
            self.move_cost,
            self.bonus,
            self.collision,
            self.out_of_bounds,
        ];
        if finite.iter().any(|v| !v.is_finite()) {
            return Err(Error::param("reward", "constants must be finite"));
        }
        if !(self.coverage_threshold > 0.0 && self.coverage_threshold <= 1.0) {
            return Err(Error::param(
                "coverage_threshold",
                format!("must be in (0, 1], got {}", self.coverage_threshold),
            ));
        }
        Ok(())
    }
}

/// How [`MarsExplorer::reset`] places the obstacle blocks (see the module
/// docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LayoutKind {
    /// `n_blocks` anchors uniform in the margin box.
    Random,
    /// `rows x cols` anchors on an even grid, each moved by up to `noise`.
    Grid {
        /// Anchor rows (along x).
        rows: usize,
        /// Anchor columns (along y).
        cols: usize,
        /// Offsets are uniform in `{-noise, ..., noise - 1}` per axis.
        noise: usize,
    },
}

/// Configuration of a [`MarsExplorer`].
#[derive(Debug, Clone, PartialEq)]
pub struct MarsConfig {
    /// Side of the square map in cells.
    pub size: usize,
    /// How layouts are drawn.
    pub layout: LayoutKind,
    /// Number of obstacle blocks per layout ([`LayoutKind::Random`] only).
    pub n_blocks: usize,
    /// Smallest block side (cells).
    pub block_min: usize,
    /// Largest block side (cells, inclusive).
    pub block_max: usize,
    /// Anchors lie in `[margin, size-1-margin)` along each axis.
    pub margin: usize,
    /// LiDAR rays over 360 degrees.
    pub n_rays: usize,
    /// LiDAR range in cells (= metres).
    pub lidar_range_cells: f64,
    /// Samples per ray (the original uses 200).
    pub ray_samples: usize,
    /// Start cell `(ix, iy)`.
    pub start: (usize, usize),
    /// Steps after which the episode is truncated.
    pub max_steps: usize,
    /// Reward constants.
    pub reward: MarsReward,
}

/// Map side of the seed paper's levels: 1 -> 20, 5 -> 30, 10 -> 40.
///
/// # Errors
/// [`Error::InvalidParameter`] for any other level.
pub fn level_size(level: u32) -> Result<usize> {
    match level {
        1 => Ok(20),
        5 => Ok(30),
        10 => Ok(40),
        _ => Err(Error::param(
            "level",
            format!("the paper defines levels 1, 5 and 10, got {level}; pass a size instead"),
        )),
    }
}

impl MarsConfig {
    /// Defaults for an `size x size` map: `round(12 size^2 / 441)` blocks
    /// of 2 x 2 (the original's 12 blocks on 21 x 21, about 10% obstacles),
    /// margin 1, 32 rays of range 6, 200 samples per ray, start `(0, 0)`,
    /// `max_steps = size^2`, the paper's rewards.
    pub fn for_size(size: usize) -> Self {
        let area = (size * size) as f64;
        MarsConfig {
            size,
            layout: LayoutKind::Random,
            n_blocks: (12.0 * area / 441.0).round() as usize,
            block_min: 2,
            block_max: 2,
            margin: 1,
            n_rays: 32,
            lidar_range_cells: 6.0,
            ray_samples: 200,
            start: (0, 0),
            max_steps: size * size,
            reward: MarsReward::paper(),
        }
    }

    /// One of the paper's levels (1, 5, 10): [`MarsConfig::for_size`] at
    /// the level's side with the original level's grid layout (module docs).
    ///
    /// # Errors
    /// See [`level_size`].
    pub fn level(level: u32) -> Result<Self> {
        let size = level_size(level)?;
        let (noise, block_max) = match level {
            1 => (1, 1),
            5 => (2, 1),
            _ => (3, 3),
        };
        Ok(MarsConfig {
            layout: LayoutKind::Grid {
                rows: 3,
                cols: 3,
                noise,
            },
            block_min: 1,
            block_max,
            ..Self::for_size(size)
        })
    }

    /// Checks every field.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the first bad field.
    pub fn validate(&self) -> Result<()> {
        if self.size < 4 || self.size > 4096 {
            return Err(Error::param(
                "size",
                format!("must be in 4..=4096, got {}", self.size),
            ));
        }
        if 2 * self.margin + 1 >= self.size {
            return Err(Error::param(
                "margin",
                format!(
                    "leaves no room for anchors: need 2 * margin + 1 < size, got margin {} for size {}",
                    self.margin, self.size
                ),
            ));
        }
        if let LayoutKind::Grid { rows, cols, noise } = self.layout {
            if rows == 0 || cols == 0 || rows > self.size || cols > self.size {
                return Err(Error::param(
                    "grid",
                    format!(
                        "needs 1..={} anchor rows and columns, got {rows} x {cols}",
                        self.size
                    ),
                ));
            }
            if noise >= self.size {
                return Err(Error::param(
                    "noise",
                    format!("must be below the map side {}, got {noise}", self.size),
                ));
            }
        }
        if self.block_min == 0 || self.block_min > self.block_max {
            return Err(Error::param(
                "block_size",
                format!(
                    "need 1 <= block_min <= block_max, got ({}, {})",
                    self.block_min, self.block_max
                ),
            ));
        }
        if self.block_max > self.size {
            return Err(Error::param(
                "block_size",
                format!(
                    "blocks are at most the map side {}, got up to {}",
                    self.size, self.block_max
                ),
            ));
        }
        // Each reset paints up to `n_blocks block_max^2` cells: bounded so a
        // reset can not run for hours (or allocate an anchor list of GiB).
        let painted = (self.n_blocks as u128) * (self.block_max as u128).pow(2);
        if self.n_blocks > self.size * self.size || painted > MAX_BLOCK_CELLS as u128 {
            return Err(Error::param(
                "n_blocks",
                format!(
                    "at most size^2 = {} blocks and n_blocks * block_max^2 <= {MAX_BLOCK_CELLS} \
                     painted cells per reset, got {} blocks of up to {} x {}",
                    self.size * self.size,
                    self.n_blocks,
                    self.block_max,
                    self.block_max
                ),
            ));
        }
        if self.n_rays == 0 || self.n_rays > 4096 {
            return Err(Error::param(
                "n_rays",
                format!("must be in 1..=4096, got {}", self.n_rays),
            ));
        }
        require_positive("lidar_range", self.lidar_range_cells)?;
        if self.lidar_range_cells > 1024.0 {
            return Err(Error::param(
                "lidar_range",
                format!("must be at most 1024 cells, got {}", self.lidar_range_cells),
            ));
        }
        if self.ray_samples < 2 || self.ray_samples > 100_000 {
            return Err(Error::param(
                "ray_samples",
                format!("must be in 2..=100000, got {}", self.ray_samples),
            ));
        }
        if self.start.0 >= self.size || self.start.1 >= self.size {
            return Err(Error::param(
                "start",
                format!(
                    "{:?} is outside a {} x {} map",
                    self.start, self.size, self.size
                ),
            ));
        }
        if self.max_steps == 0 {
            return Err(Error::param("max_steps", "must be at least 1"));
        }
        self.reward.validate()
    }
}

/// Most obstacle cells one reset may paint (`n_blocks block_max^2`): far
/// above any MarsExplorer layout (the 21 x 21 original paints 48); at the
/// bound (2^22 blocks of 8 x 8 on 4096 x 4096) a reset from Python takes
/// ~1.4 s on the development VM.
pub const MAX_BLOCK_CELLS: u64 = 1 << 28;

/// `n` evenly spaced values from `lo` to `hi` (inclusive), truncated to
/// integers (numpy's `linspace(lo, hi, n, dtype=int)`).
fn grid_line(lo: usize, hi: usize, n: usize) -> Vec<usize> {
    if n == 1 {
        return vec![lo];
    }
    (0..n)
        .map(|k| (lo as f64 + (hi - lo) as f64 * k as f64 / (n - 1) as f64) as usize)
        .collect()
}

/// One cell a ray passes, relative to the agent's cell, with the ray's
/// chord through it (distances from the agent's cell centre).
#[derive(Debug, Clone, Copy)]
struct RayCell {
    dx: i32,
    dy: i32,
    /// Distance to the middle of the chord, clamped inside `(0, r)`.
    hit_range: f64,
}

/// The cells each ray visits, in order, from any cell (translation
/// invariant because samples are rounded half up relative to the centre).
fn ray_tables(n_rays: usize, range: f64, samples: usize) -> (Vec<f64>, Vec<Vec<RayCell>>) {
    let angles: Vec<f64> = (0..n_rays)
        .map(|k| 2.0 * std::f64::consts::PI * k as f64 / n_rays as f64)
        .collect();
    let tables = angles
        .iter()
        .map(|&theta| {
            let (s, c) = theta.sin_cos();
            let mut cells: Vec<RayCell> = Vec::new();
            let mut last = (0, 0);
            for j in 1..samples {
                let t = j as f64 * range / (samples - 1) as f64;
                let cell = ((t * c + 0.5).floor() as i32, (t * s + 0.5).floor() as i32);
                if cell != last && cell != (0, 0) {
                    last = cell;
                    cells.push(RayCell {
                        dx: cell.0,
                        dy: cell.1,
                        hit_range: chord_middle(c, s, cell, range),
                    });
                }
            }
            cells
        })
        .collect();
    (angles, tables)
}

/// Distance to the middle of the chord of the ray `t (c, s)`, `t in [0, r]`,
/// through the square `[dx - 0.5, dx + 0.5] x [dy - 0.5, dy + 0.5]` (slab
/// method), kept strictly below `r` so that a hit is never read as a miss.
fn chord_middle(c: f64, s: f64, cell: (i32, i32), range: f64) -> f64 {
    let mut t_in = 0.0_f64;
    let mut t_out = range;
    for (dir, centre) in [(c, cell.0 as f64), (s, cell.1 as f64)] {
        if dir.abs() < 1e-12 {
            continue; // parallel to this slab; the samples put it inside
        }
        let a = (centre - 0.5) / dir;
        let b = (centre + 0.5) / dir;
        t_in = t_in.max(a.min(b));
        t_out = t_out.min(a.max(b));
    }
    (0.5 * (t_in + t_out)).min(range * (1.0 - 1e-9))
}

/// What one step did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutcome {
    /// The step's reward.
    pub reward: f64,
    /// The episode ended (coverage reached or invalid move).
    pub terminated: bool,
    /// The step limit was reached without termination.
    pub truncated: bool,
    /// Cells explored for the first time in this step.
    pub new_cells: usize,
    /// The move went into an obstacle.
    pub collision: bool,
    /// The move went off the map.
    pub out_of_bounds: bool,
}

/// The MarsExplorer environment; see the module docs.
///
/// ```
/// use spikemap::envs::{Action, MarsConfig, MarsExplorer};
/// let mut env = MarsExplorer::new(MarsConfig::level(1)?)?;
/// env.reset(7);
/// let out = env.step(Action::PlusX)?;
/// assert!(out.reward >= -100.0);
/// # Ok::<(), spikemap::Error>(())
/// ```
#[derive(Debug, Clone)]
pub struct MarsExplorer {
    config: MarsConfig,
    angles: Vec<f64>,
    tables: Vec<Vec<RayCell>>,
    /// 1 where an obstacle is, `[ix * size + iy]`.
    obstacles: Vec<u8>,
    /// Observation values without the agent mark, `[ix * size + iy]`.
    explored: Vec<f32>,
    explored_count: usize,
    ranges: Vec<f64>,
    agent: (usize, usize),
    steps: usize,
    done: bool,
}

impl MarsExplorer {
    /// A new environment; call [`MarsExplorer::reset`] before stepping (it
    /// starts on an empty map).
    ///
    /// # Errors
    /// See [`MarsConfig::validate`].
    pub fn new(config: MarsConfig) -> Result<Self> {
        config.validate()?;
        let (angles, tables) =
            ray_tables(config.n_rays, config.lidar_range_cells, config.ray_samples);
        let n = config.size * config.size;
        let mut env = MarsExplorer {
            angles,
            tables,
            obstacles: vec![0; n],
            explored: vec![UNKNOWN; n],
            explored_count: 0,
            ranges: vec![config.lidar_range_cells; config.n_rays],
            agent: config.start,
            steps: 0,
            done: false,
            config,
        };
        env.start_episode();
        Ok(env)
    }

    /// The configuration.
    pub fn config(&self) -> &MarsConfig {
        &self.config
    }

    /// New random layout from `seed`, agent at the start cell, first scan.
    pub fn reset(&mut self, seed: u64) {
        let mut rng = Rng::new(seed);
        let size = self.config.size;
        self.obstacles.fill(0);
        let margin = self.config.margin;
        let sides = (self.config.block_max - self.config.block_min + 1) as u64;
        let anchors: Vec<(usize, usize)> = match self.config.layout {
            LayoutKind::Random => {
                let span = (size - 1 - 2 * margin) as u64;
                (0..self.config.n_blocks)
                    .map(|_| {
                        let ax = margin + rng.below(span) as usize;
                        (ax, margin + rng.below(span) as usize)
                    })
                    .collect()
            }
            LayoutKind::Grid { rows, cols, noise } => {
                let xs = grid_line(margin, size - 1 - margin, rows);
                let ys = grid_line(margin, size - 1 - margin, cols);
                let mut offset = || {
                    if noise == 0 {
                        0
                    } else {
                        rng.below(2 * noise as u64) as i64 - noise as i64
                    }
                };
                let mut out = Vec::with_capacity(rows * cols);
                for &x in &xs {
                    for &y in &ys {
                        let ax = (x as i64 + offset()).clamp(0, size as i64 - 1);
                        let ay = (y as i64 + offset()).clamp(0, size as i64 - 1);
                        out.push((ax as usize, ay as usize));
                    }
                }
                out
            }
        };
        for (ax, ay) in anchors {
            let wx = self.config.block_min + rng.below(sides) as usize;
            let wy = self.config.block_min + rng.below(sides) as usize;
            for ix in ax..(ax + wx).min(size) {
                for iy in ay..(ay + wy).min(size) {
                    self.obstacles[ix * size + iy] = 1;
                }
            }
        }
        let (sx, sy) = self.config.start;
        self.obstacles[sx * size + sy] = 0;
        self.start_episode();
    }

    /// Starts an episode on a given layout: `obstacles[ix * size + iy]`
    /// nonzero where an obstacle is.
    ///
    /// # Errors
    /// [`Error::Shape`] if the length is not `size^2`;
    /// [`Error::InvalidParameter`] if the start cell is blocked. The
    /// environment is unchanged on error.
    pub fn reset_with_layout(&mut self, obstacles: &[u8]) -> Result<()> {
        let size = self.config.size;
        if obstacles.len() != size * size {
            return Err(Error::Shape(format!(
                "layout has {} cells, expected {size} x {size}",
                obstacles.len()
            )));
        }
        let (sx, sy) = self.config.start;
        if obstacles[sx * size + sy] != 0 {
            return Err(Error::param(
                "layout",
                format!("the start cell {:?} is blocked", self.config.start),
            ));
        }
        for (dst, &src) in self.obstacles.iter_mut().zip(obstacles) {
            *dst = u8::from(src != 0);
        }
        self.start_episode();
        Ok(())
    }

    fn start_episode(&mut self) {
        self.explored.fill(UNKNOWN);
        self.explored_count = 0;
        self.agent = self.config.start;
        self.steps = 0;
        self.done = false;
        self.scan();
    }

    /// Casts the rays from the agent's cell, marks what they see as
    /// explored and returns how many cells were new.
    fn scan(&mut self) -> usize {
        let size = self.config.size as i64;
        let (ax, ay) = (self.agent.0 as i64, self.agent.1 as i64);
        let before = self.explored_count;
        self.reveal(self.agent.0 * self.config.size + self.agent.1);
        for k in 0..self.tables.len() {
            let mut range = self.config.lidar_range_cells;
            for i in 0..self.tables[k].len() {
                let cell = self.tables[k][i];
                let (cx, cy) = (ax + cell.dx as i64, ay + cell.dy as i64);
                if cx < 0 || cy < 0 || cx >= size || cy >= size {
                    break;
                }
                let idx = (cx * size + cy) as usize;
                self.reveal(idx);
                if self.obstacles[idx] != 0 {
                    range = cell.hit_range;
                    break;
                }
            }
            self.ranges[k] = range;
        }
        self.explored_count - before
    }

    #[inline]
    fn reveal(&mut self, idx: usize) {
        if self.explored[idx] == UNKNOWN {
            self.explored[idx] = if self.obstacles[idx] != 0 {
                OBSTACLE
            } else {
                FREE
            };
            self.explored_count += 1;
        }
    }

    /// Moves the agent one cell, scans and scores the step.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] if the episode has already ended (call
    /// [`MarsExplorer::reset`]); nothing changes then.
    pub fn step(&mut self, action: Action) -> Result<StepOutcome> {
        if self.done {
            return Err(Error::param(
                "step",
                "the episode has ended (terminated or truncated); call reset first",
            ));
        }
        self.steps += 1;
        let rw = self.config.reward;
        let size = self.config.size as i64;
        let (dx, dy) = action.delta();
        let (tx, ty) = (self.agent.0 as i64 + dx, self.agent.1 as i64 + dy);
        let mut out = StepOutcome {
            reward: 0.0,
            terminated: false,
            truncated: false,
            new_cells: 0,
            collision: false,
            out_of_bounds: false,
        };
        if tx < 0 || ty < 0 || tx >= size || ty >= size {
            out.out_of_bounds = true;
            out.terminated = true;
            out.reward = rw.out_of_bounds;
        } else if self.obstacles[(tx * size + ty) as usize] != 0 {
            out.collision = true;
            out.terminated = true;
            out.reward = rw.collision;
        } else {
            self.agent = (tx as usize, ty as usize);
            out.new_cells = self.scan();
            out.reward = out.new_cells as f64 - rw.move_cost;
            if self.coverage() >= rw.coverage_threshold {
                out.terminated = true;
                out.reward = if rw.bonus_replaces {
                    rw.bonus
                } else {
                    out.reward + rw.bonus
                };
            }
        }
        out.truncated = !out.terminated && self.steps >= self.config.max_steps;
        self.done = out.terminated || out.truncated;
        Ok(out)
    }

    /// Explored fraction of all cells (free and obstacle cells alike).
    pub fn coverage(&self) -> f64 {
        self.explored_count as f64 / (self.config.size * self.config.size) as f64
    }

    /// Number of explored cells.
    pub fn explored_cells(&self) -> usize {
        self.explored_count
    }

    /// Steps taken in this episode.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Whether the episode has ended.
    pub fn is_done(&self) -> bool {
        self.done
    }

    /// The agent's cell `(ix, iy)`.
    pub fn agent_cell(&self) -> (usize, usize) {
        self.agent
    }

    /// The agent's pose `(x, y, yaw)` in the world frame (cell centre,
    /// heading 0: the LiDAR angles are world angles).
    pub fn agent_pose(&self) -> (f64, f64, f64) {
        (self.agent.0 as f64 + 0.5, self.agent.1 as f64 + 0.5, 0.0)
    }

    /// Range of each ray (cells), `lidar_range` where nothing was hit.
    pub fn ranges(&self) -> &[f64] {
        &self.ranges
    }

    /// Angle of each ray (rad, counter-clockwise from +x).
    pub fn angles(&self) -> &[f64] {
        &self.angles
    }

    /// The layout: 1 where an obstacle is, `[ix * size + iy]`.
    pub fn obstacles(&self) -> &[u8] {
        &self.obstacles
    }

    /// The explored map without the agent mark, `[ix * size + iy]`:
    /// [`UNKNOWN`], [`FREE`] or [`OBSTACLE`].
    pub fn explored_map(&self) -> &[f32] {
        &self.explored
    }

    /// Puts the environment into a saved episode state: the layout and
    /// explored map (as [`MarsExplorer::obstacles`] and
    /// [`MarsExplorer::explored_map`] return them), the agent's cell, the
    /// steps taken and whether the episode has ended. The explored count
    /// and the last scan's ranges are functions of these and are rebuilt
    /// (a scan from the agent's cell), so `restore_episode` of a state read
    /// from another environment of the same configuration continues that
    /// episode exactly.
    ///
    /// # Errors
    /// [`Error::Shape`] if a map does not hold `size^2` cells;
    /// [`Error::InvalidParameter`] if a value is not one the environment can
    /// reach: obstacle values other than 0 or 1, explored values other than
    /// [`UNKNOWN`], [`FREE`] or [`OBSTACLE`] or disagreeing with the layout,
    /// the agent off the map, on an obstacle or on an unexplored cell, or
    /// `steps` above `max_steps`. The environment is unchanged on error.
    pub fn restore_episode(
        &mut self,
        obstacles: &[u8],
        explored: &[f32],
        agent: (usize, usize),
        steps: usize,
        done: bool,
    ) -> Result<()> {
        let size = self.config.size;
        for (name, len) in [("obstacles", obstacles.len()), ("explored", explored.len())] {
            if len != size * size {
                return Err(Error::Shape(format!(
                    "{name} has {len} cells, expected {size} x {size}"
                )));
            }
        }
        if let Some(v) = obstacles.iter().find(|&&v| v > 1) {
            return Err(Error::param(
                "obstacles",
                format!("values must be 0 or 1, got {v}"),
            ));
        }
        for (i, (&e, &o)) in explored.iter().zip(obstacles).enumerate() {
            let consistent = e == UNKNOWN || (e == FREE && o == 0) || (e == OBSTACLE && o == 1);
            if !consistent {
                return Err(Error::param(
                    "explored",
                    format!("cell {i} holds {e} over layout value {o}"),
                ));
            }
        }
        if agent.0 >= size || agent.1 >= size {
            return Err(Error::param(
                "agent",
                format!("{agent:?} is off the {size} x {size} map"),
            ));
        }
        let a = agent.0 * size + agent.1;
        if obstacles[a] != 0 || explored[a] == UNKNOWN {
            return Err(Error::param(
                "agent",
                format!("{agent:?} is on an obstacle or an unexplored cell"),
            ));
        }
        if steps > self.config.max_steps {
            return Err(Error::param(
                "steps",
                format!("{steps} is above max_steps = {}", self.config.max_steps),
            ));
        }
        // What a step would have ended: the step limit, the coverage
        // threshold (a reset's own scan may reach it: at step 0 it stands);
        // and nothing ends before the first step.
        let explored_count = explored.iter().filter(|&&e| e != UNKNOWN).count();
        let coverage = explored_count as f64 / (size * size) as f64;
        let unreachable = if done {
            (steps == 0).then_some("an episode ends at a step, not at reset")
        } else if steps == self.config.max_steps {
            Some("an episode at max_steps has ended (truncated)")
        } else if steps > 0 && coverage >= self.config.reward.coverage_threshold {
            Some("an episode past its coverage threshold has ended (terminated)")
        } else {
            None
        };
        if let Some(why) = unreachable {
            return Err(Error::param(
                "done",
                format!("done = {done} at step {steps} and coverage {coverage:.3}: {why}"),
            ));
        }
        self.obstacles.copy_from_slice(obstacles);
        self.explored.copy_from_slice(explored);
        self.explored_count = explored_count;
        self.agent = agent;
        self.steps = steps;
        self.done = done;
        // The last scan was taken from this cell over this layout: scanning
        // again rebuilds its ranges and reveals nothing new (in a state no
        // episode reached, it reveals what the agent's cell sees).
        self.scan();
        Ok(())
    }

    /// Writes the observation (explored map with [`AGENT`] at the agent's
    /// cell), `out[ix * size + iy]`.
    ///
    /// # Errors
    /// [`Error::Shape`] if `out` does not hold `size^2` values.
    pub fn write_observation(&self, out: &mut [f32]) -> Result<()> {
        if out.len() != self.explored.len() {
            return Err(Error::Shape(format!(
                "observation buffer holds {} values, expected {}",
                out.len(),
                self.explored.len()
            )));
        }
        out.copy_from_slice(&self.explored);
        out[self.agent.0 * self.config.size + self.agent.1] = AGENT;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn empty_env(size: usize) -> MarsExplorer {
        let mut env = MarsExplorer::new(MarsConfig::for_size(size)).unwrap();
        env.reset_with_layout(&vec![0; size * size]).unwrap();
        env
    }

    #[test]
    fn levels_have_the_paper_sizes_and_others_are_rejected() {
        assert_eq!(MarsConfig::level(1).unwrap().size, 20);
        assert_eq!(MarsConfig::level(5).unwrap().size, 30);
        assert_eq!(MarsConfig::level(10).unwrap().size, 40);
        assert!(matches!(
            MarsConfig::level(2),
            Err(Error::InvalidParameter { name: "level", .. })
        ));
    }

    #[test]
    fn invalid_configs_are_rejected() {
        let ok = MarsConfig::for_size(20);
        let bad = [
            MarsConfig {
                size: 2,
                ..ok.clone()
            },
            MarsConfig {
                margin: 10,
                ..ok.clone()
            },
            MarsConfig {
                block_min: 3,
                block_max: 2,
                ..ok.clone()
            },
            MarsConfig {
                n_rays: 0,
                ..ok.clone()
            },
            MarsConfig {
                lidar_range_cells: f64::NAN,
                ..ok.clone()
            },
            MarsConfig {
                start: (20, 0),
                ..ok.clone()
            },
            MarsConfig {
                max_steps: 0,
                ..ok.clone()
            },
            MarsConfig {
                reward: MarsReward {
                    coverage_threshold: 1.5,
                    ..MarsReward::paper()
                },
                ..ok.clone()
            },
        ];
        for cfg in bad {
            assert!(MarsExplorer::new(cfg.clone()).is_err(), "{cfg:?} accepted");
        }
        assert!(MarsExplorer::new(ok.clone()).is_ok());
        // Layouts whose reset would paint for hours (or list GiB of anchors)
        // are refused, naming the field; the largest allowed ones are not.
        let big = MarsConfig::for_size(4096);
        let too_many = [
            (&ok, 400 + 1, 1),
            (&ok, 1_000_000_000, 2),
            // Fewer than size^2 blocks, but 2^22 + 1 blocks of 8 x 8.
            (&big, (MAX_BLOCK_CELLS / 64) as usize + 1, 8),
        ];
        for (base, n_blocks, side) in too_many {
            let cfg = MarsConfig {
                n_blocks,
                block_min: 1,
                block_max: side,
                ..base.clone()
            };
            let err = MarsExplorer::new(cfg).unwrap_err();
            assert!(err.to_string().contains("n_blocks"), "{err}");
        }
        let wide = MarsConfig {
            block_max: 21,
            ..ok.clone()
        };
        assert!(MarsExplorer::new(wide)
            .unwrap_err()
            .to_string()
            .contains("block_size"));
        let full = MarsConfig {
            n_blocks: 400,
            block_min: 20,
            block_max: 20,
            ..ok.clone()
        };
        assert!(MarsExplorer::new(full).is_ok());
    }

    #[test]
    fn level_one_puts_single_cells_near_the_original_grid_anchors() {
        // linspace(1, 18, 3) = 1, 9.5, 18 -> 1, 9, 18; offsets in {-1, 0}.
        let mut env = MarsExplorer::new(MarsConfig::level(1).unwrap()).unwrap();
        let near = [0, 1, 8, 9, 17, 18];
        let mut seen = std::collections::HashSet::new();
        for seed in 0..300 {
            env.reset(seed);
            let cells: Vec<usize> = (0..400).filter(|&i| env.obstacles()[i] == 1).collect();
            assert!(
                (8..=9).contains(&cells.len()),
                "seed {seed}: {}",
                cells.len()
            );
            for i in cells {
                let (ix, iy) = (i / 20, i % 20);
                assert!(near.contains(&ix) && near.contains(&iy), "({ix}, {iy})");
                seen.insert((ix, iy));
            }
        }
        // Every offset of every anchor occurs (the start cell is cleared).
        assert_eq!(seen.len(), 36 - 1);
        // Level 10: blocks of 1..3 cells a side.
        let cfg = MarsConfig::level(10).unwrap();
        assert_eq!((cfg.block_min, cfg.block_max), (1, 3));
        assert_eq!(
            cfg.layout,
            LayoutKind::Grid {
                rows: 3,
                cols: 3,
                noise: 3
            }
        );
    }

    #[test]
    fn random_layouts_are_about_ten_percent_at_every_level_size_and_start_is_free() {
        for level in [1, 5, 10] {
            let size = level_size(level).unwrap();
            let mut env = MarsExplorer::new(MarsConfig::for_size(size)).unwrap();
            let n = env.config().size * env.config().size;
            let mut total = 0.0;
            for seed in 0..300 {
                env.reset(seed);
                assert_eq!(env.obstacles()[0], 0, "start blocked, seed {seed}");
                total += env.obstacles().iter().map(|&o| o as f64).sum::<f64>() / n as f64;
            }
            let mean = total / 300.0;
            assert!((0.08..0.12).contains(&mean), "size {size}: density {mean}");
        }
    }

    #[test]
    fn layouts_are_reproducible_and_differ_between_seeds() {
        let mut a = MarsExplorer::new(MarsConfig::for_size(20)).unwrap();
        let mut b = a.clone();
        a.reset(3);
        b.reset(3);
        assert_eq!(a.obstacles(), b.obstacles());
        b.reset(4);
        assert_ne!(a.obstacles(), b.obstacles());
    }

    #[test]
    fn blocks_stay_inside_the_margin_box() {
        // Anchors in [1, 18), 2 x 2 blocks: nothing in row/column 0.
        let mut env = MarsExplorer::new(MarsConfig::for_size(20)).unwrap();
        for seed in 0..100 {
            env.reset(seed);
            for i in 0..20 {
                assert_eq!(env.obstacles()[i], 0); // ix = 0
                assert_eq!(env.obstacles()[i * 20], 0); // iy = 0
            }
        }
    }

    #[test]
    fn ray_hits_the_first_obstacle_and_its_end_point_lies_in_it() {
        let size = 20;
        let mut layout = vec![0u8; size * size];
        layout[3 * size] = 1; // (3, 0): on ray 0 (+x) from (0, 0)
        layout[6 * size + 1] = 1; // (6, 1): behind it, never seen
        let mut env = MarsExplorer::new(MarsConfig::for_size(size)).unwrap();
        env.reset_with_layout(&layout).unwrap();
        let r0 = env.ranges()[0];
        assert!((r0 - 3.0).abs() < 1e-9, "range {r0}"); // chord [2.5, 3.5]
        assert_eq!(env.explored_map()[3 * size], OBSTACLE);
        assert_eq!(env.explored_map()[4 * size], UNKNOWN);
        // Every hit end point lies inside an obstacle cell; misses report r.
        for seed in 0..50 {
            env.reset(seed);
            let (x, y, _) = env.agent_pose();
            for (&r, &a) in env.ranges().iter().zip(env.angles()) {
                if r < 6.0 {
                    let (ex, ey) = (x + r * a.cos(), y + r * a.sin());
                    let (ix, iy) = (ex.floor() as usize, ey.floor() as usize);
                    assert_eq!(env.obstacles()[ix * size + iy], 1, "seed {seed}");
                    assert_eq!(env.explored_map()[ix * size + iy], OBSTACLE);
                } else {
                    assert_eq!(r, 6.0);
                }
            }
        }
    }

    #[test]
    fn empty_map_scan_sees_within_range_and_straight_rays_reach_six_cells() {
        let env = empty_env(20);
        // From (0, 0): the +x and +y rays see cells 1..=6.
        for d in 1..=6 {
            assert_eq!(env.explored_map()[d * 20], FREE);
            assert_eq!(env.explored_map()[d], FREE);
        }
        assert_eq!(env.explored_map()[7 * 20], UNKNOWN);
        for ix in 0..20 {
            for iy in 0..20 {
                if env.explored_map()[ix * 20 + iy] != UNKNOWN {
                    let d = ((ix * ix + iy * iy) as f64).sqrt();
                    assert!(d <= 6.0 + 0.75, "({ix}, {iy}) seen from (0, 0)");
                }
            }
        }
        assert!(env.ranges().iter().all(|&r| r == 6.0));
        // From the centre the visible set is symmetric under x -> -x.
        let mut cfg = MarsConfig::for_size(21);
        cfg.start = (10, 10);
        let mut env = MarsExplorer::new(cfg).unwrap();
        env.reset_with_layout(&[0; 441]).unwrap();
        let m = env.explored_map();
        for ix in 0..21 {
            for iy in 0..21 {
                assert_eq!(m[ix * 21 + iy], m[(20 - ix) * 21 + iy], "({ix}, {iy})");
            }
        }
    }

    #[test]
    fn moves_score_new_cells_minus_cost_and_invalid_moves_end_the_episode() {
        let mut env = empty_env(20);
        let before = env.explored_cells();
        let out = env.step(Action::PlusX).unwrap();
        assert_eq!(env.agent_cell(), (1, 0));
        assert!(out.new_cells > 0);
        assert_eq!(out.new_cells, env.explored_cells() - before);
        assert_eq!(out.reward, out.new_cells as f64 - 0.5);
        assert!(!out.terminated && !out.truncated);

        let out = env.step(Action::MinusY).unwrap();
        assert!(out.out_of_bounds && out.terminated);
        assert_eq!(out.reward, -100.0);
        assert_eq!(env.agent_cell(), (1, 0));
        assert!(env.step(Action::PlusX).is_err());

        let mut layout = vec![0u8; 400];
        layout[20] = 1; // (1, 0)
        env.reset_with_layout(&layout).unwrap();
        let out = env.step(Action::PlusX).unwrap();
        assert!(out.collision && out.terminated && !out.out_of_bounds);
        assert_eq!(out.reward, -100.0);
        assert_eq!(env.agent_cell(), (0, 0));
    }

    #[test]
    fn coverage_bonus_is_added_in_paper_mode_and_replaces_in_original_mode() {
        for (reward, replaces) in [(MarsReward::paper(), false), (MarsReward::original(), true)] {
            let mut cfg = MarsConfig::for_size(9);
            cfg.reward = reward;
            let mut env = MarsExplorer::new(cfg).unwrap();
            env.reset_with_layout(&[0; 81]).unwrap();
            assert!(env.coverage() < 0.95, "{}", env.coverage());
            let path = [Action::PlusX; 4].iter().chain(&[Action::PlusY; 4]);
            let mut terminal = None;
            for &a in path {
                let out = env.step(a).unwrap();
                if out.terminated {
                    terminal = Some(out);
                    break;
                }
                assert_eq!(out.reward, out.new_cells as f64 - reward.move_cost);
            }
            let out = terminal.expect("the path covers the map");
            assert!(env.coverage() >= 0.95 && !out.collision && !out.out_of_bounds);
            let expected = if replaces {
                reward.bonus
            } else {
                out.new_cells as f64 - reward.move_cost + reward.bonus
            };
            assert_eq!(out.reward, expected);
        }
    }

    #[test]
    fn truncation_after_max_steps() {
        let mut cfg = MarsConfig::for_size(20);
        cfg.max_steps = 3;
        let mut env = MarsExplorer::new(cfg).unwrap();
        env.reset_with_layout(&[0; 400]).unwrap();
        let moves = [Action::PlusX, Action::MinusX, Action::PlusX];
        let outs: Vec<_> = moves.iter().map(|&a| env.step(a).unwrap()).collect();
        assert!(!outs[1].truncated && outs[2].truncated && !outs[2].terminated);
        assert!(env.is_done());
    }

    #[test]
    fn observation_marks_the_agent_and_validates_its_buffer() {
        let mut env = MarsExplorer::new(MarsConfig::level(1).unwrap()).unwrap();
        env.reset(11);
        let mut obs = vec![0.0f32; 400];
        env.write_observation(&mut obs).unwrap();
        assert_eq!(obs[0], AGENT);
        assert!(obs
            .iter()
            .all(|v| [UNKNOWN, FREE, OBSTACLE, AGENT].contains(v)));
        assert!(env.write_observation(&mut [0.0; 10]).is_err());
        assert!(env.reset_with_layout(&[0; 10]).is_err());
        let mut blocked = vec![0u8; 400];
        blocked[0] = 1;
        assert!(env.reset_with_layout(&blocked).is_err());
        assert_eq!(env.obstacles(), {
            let mut e2 = env.clone();
            e2.reset(11);
            e2.obstacles().to_vec()
        });
    }

    #[test]
    fn a_restored_episode_goes_on_as_the_original() {
        let mut a = MarsExplorer::new(MarsConfig::level(1).unwrap()).unwrap();
        a.reset(7);
        let moves = [
            Action::from_index(0).unwrap(),
            Action::from_index(2).unwrap(),
        ];
        for &m in moves.iter().cycle().take(6) {
            if a.step(m).unwrap().terminated {
                break;
            }
        }
        let mut b = MarsExplorer::new(MarsConfig::level(1).unwrap()).unwrap();
        b.reset(99);
        b.restore_episode(
            a.obstacles(),
            a.explored_map(),
            a.agent_cell(),
            a.steps(),
            a.is_done(),
        )
        .unwrap();
        assert_eq!(b.explored_cells(), a.explored_cells());
        assert_eq!(b.ranges(), a.ranges());
        for k in 0..40 {
            if a.is_done() {
                break;
            }
            let m = Action::from_index(k % 4).unwrap();
            let (oa, ob) = (a.step(m).unwrap(), b.step(m).unwrap());
            assert_eq!(
                (oa.reward, oa.terminated, oa.new_cells),
                (ob.reward, ob.terminated, ob.new_cells)
            );
            assert_eq!(a.explored_map(), b.explored_map());
        }
    }

    #[test]
    fn a_state_no_episode_can_reach_is_refused_and_changes_nothing() {
        let mut env = empty_env(20);
        let before = (env.explored_map().to_vec(), env.agent_cell(), env.steps());
        let free = vec![0u8; 400];
        let mut blocked = free.clone();
        blocked[0] = 1;
        let explored = env.explored_map().to_vec();
        let mut wrong = explored.clone();
        wrong[0] = OBSTACLE; // an obstacle where the layout has none
        let mut odd = explored.clone();
        odd[0] = 0.5;
        type Episode<'a> = (&'a [u8], &'a [f32], (usize, usize), usize);
        let bad: [Episode; 6] = [
            (&free[..399], &explored, (0, 0), 0),
            (&free, &wrong, (0, 0), 0),
            (&free, &odd, (0, 0), 0),
            (&free, &explored, (20, 0), 0),
            (&blocked, &explored, (0, 0), 0),
            (&free, &explored, (0, 0), 401),
        ];
        for (obstacles, explored, agent, steps) in bad {
            assert!(env
                .restore_episode(obstacles, explored, agent, steps, false)
                .is_err());
            assert_eq!(
                (env.explored_map().to_vec(), env.agent_cell(), env.steps()),
                before
            );
        }
        // Ends no step would have left open, and one before any step.
        let max = env.config.max_steps;
        let all_seen = vec![FREE; 400];
        let ends: [(&[f32], usize, bool); 3] = [
            (&explored, max, false),
            (&explored, 0, true),
            (&all_seen, 5, false),
        ];
        for (explored, steps, done) in ends {
            let err = env
                .restore_episode(&free, explored, before.1, steps, done)
                .unwrap_err();
            assert!(err.to_string().contains("done"), "{err}");
            assert_eq!(
                (env.explored_map().to_vec(), env.agent_cell(), env.steps()),
                before
            );
        }
        // Reachable ends: at the limit, past the threshold (done), and a
        // reset whose own scan already covers the threshold (step 0).
        for (explored, steps, done) in [
            (&explored, max, true),
            (&all_seen, 5, true),
            (&all_seen, 0, false),
        ] {
            env.restore_episode(&free, explored, before.1, steps, done)
                .unwrap();
        }
    }
}
