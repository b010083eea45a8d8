//! Exact VSA-OGM: hyperdimensional occupancy grid mapping in exact
//! arithmetic (the reference the spiking mapper is measured against).
//!
//! # Model
//!
//! Axis vectors X, Y of dimension `D` ([`crate::vsa::AxisPair`], seeded).
//! The world grid (`nx x ny` cells of `res` metres) is split into `T x T`
//! tiles of `q_x = ceil(nx / T)` by `q_y = ceil(ny / T)` cells (the last
//! tiles may reach past the grid; output is cropped). Tile `(tx, ty)` has
//! index `ty T + tx` and origin `(x_min + tx q_x res, y_min + ty q_y res)`.
//! A point goes to the tile of its cell and is encoded in tile-local
//! coordinates `(x_l, y_l)` = point minus tile origin (metres):
//!
//! `S(p) = IFFT(e^{i (phi^X_k x_l + phi^Y_k y_l) / l})`, `||S(p)|| = 1`.
//!
//! Each tile keeps one memory per class, a plain sum (bundle)
//! `M_{c,t} = sum_{p in class c, tile t} S(p)`. The heatmap of a cell with
//! tile-local centre `c = ((i + 1/2) res, (j + 1/2) res)` is
//!
//! `h_c(cell) = <M_{c,t} / ||M_{c,t}||, S(c)>` (0 for an empty memory),
//!
//! approximately a sum of `sinc(dx/l) sinc(dy/l)` kernels over the tile's
//! points, scaled by `1/||M||`. [`super::decode::entropy_decode`] turns the
//! two heatmaps into `P_occ`.
//!
//! # Computation
//!
//! Memories are kept as half spectra (`K = D/2 + 1` complex bins, f32: the
//! paper's memory size, see [`Mapper::memory_bytes`]). A
//! tile's heatmap is `Re sum_k w_k F_k conj(A_ik) conj(B_jk) / (D ||M||)`
//! with per-axis cell phasor tables `A_ik = e^{i phi^X_k c_i / l}`,
//! `B_jk = e^{i phi^Y_k c_j / l}`: one real matrix product
//! `(q_x x 2K) (2K x q_y)` per tile and class (`vsa_query`): f32 tables,
//! `L = w F conj(A)` formed in f32 one L1-sized chunk of bins at a time,
//! f32 products, f32 lane sums of at most 64 terms added in f64, and the
//! factor `1 / (D ||M||)` applied in f64 (heatmaps within ~1e-7 of the f64
//! values; tested to 1e-5 of the heatmap maximum on every path). An
//! AVX-512 kernel (4 x 5 register blocks of 16 lanes) is chosen at run
//! time, else AVX2 + FMA, else portable code (capped by the environment
//! variable `SPIKEMAP_SIMD`, see [`crate::simd`]). Only tiles touched since the
//! last query are recomputed, in fixed batches of two tile-classes.
//! [`Mapper::update_scan`] sums a dense scan (on average at least 32
//! points per touched memory, and cheaper so by a cost model: the race
//! car's 22 680 points) by a non-uniform FFT (`vsa_nufft`: per memory and
//! sub-tile of at most `4 pi` rad of phase extent, a frequency grid spread
//! from the points in f64, then a `w x w = 8 x 8` window of it interpolated
//! per bin in f32), and a sparse one (MarsExplorer) ray by ray, the evenly
//! spaced interpolated points of a ray in closed form (per run of points in
//! one tile, see below). Work is split in fixed chunks (frequency bins,
//! tiles) over the current rayon pool, so results are bitwise identical at
//! any thread count; run inside `ThreadPool::install` to choose the count.
//!
//! Updates add `e^{i (a_k x_l + b_k y_l)}` (`a_k = phi^X_k / l`,
//! `b_k = phi^Y_k / l`) to every bin of the point's memory, accumulating
//! straight into the memory in fixed chunks of 256 bins. A scan's ray is
//! cut into runs of at most 32 consecutive interpolated points in one tile;
//! a run of `n` points with tile-local midpoint `m` and step `s` adds
//! `e^{i (a_k m_x + b_k m_y)} U_{n-1}(cos(delta_k / 2))`,
//! `delta_k = a_k s_x + b_k s_y`, with `U` the Chebyshev polynomial of the
//! second kind (`U_{n-1}(cos h) = sin(n h) / sin h`; exact, no singular
//! case), and the end point is a run of one, or derived from the run
//! before it: for a run of `n >= 2` from the ray's step, for `M = 1` (one
//! free point `p` per ray, `e = 2 p - o`) from `p`'s squared phasor and one
//! phasor per pair of tiles and end slot shared by several rays (its
//! error is twice the free point's). Phasors and run sums are
//! computed in f32 (`fastmath::sincos32`, see `vsa_kernels` for the error
//! terms) and added to the f32 memory (scans: up to 64 run sums per memory
//! in an f32 partial sum first; batches of points: each phasor added to the
//! memory in input order, so splitting a batch changes nothing).
//!
//! # Accuracy contract (f32 memories)
//!
//! Each point's phasor carries an absolute error of about
//! `2e-7 + |phase| 2^-23` with `|phase| <= pi (q_x + q_y) res / l` (a
//! doubled end point at `M = 1`: up to twice that,
//! `2 (2e-7 + |phase_p| 2^-23) + 4e-7`), and each addition to a memory
//! rounds by at most `2^-24` of the memory's magnitude, so memories equal
//! the exact f64 sums to about `1e-6` of the point count plus
//! `sqrt(f) 2^-24` of their magnitude after `f` additions. A scan summed
//! by the non-uniform FFT carries per bin an interpolation error of ~5e-8
//! and an f32 rounding of the grid and window sums of ~2e-7 of the
//! memory's point count (one rounding into the memory per scan; tested to
//! 1e-6 of the point count against f64 sums, `tests/vsa_ogm.rs`). Tested: scan and
//! flattened points agree to 2e-6 (at `M = 1` to 1e-5, where memories hold
//! only a few doubled points); heatmaps are within 1e-5 of their maximum of
//! a plain f64 implementation (`tests/vsa_ogm.rs`), and the standard
//! drive's ROC AUC equals the f64 reference's to 3 digits. When a tile's
//! phase range `pi (q_x + q_y) res / l` exceeds 400 rad
//! (`fastmath::MAX_PHASE_F32`), both update paths use the f64 per-point
//! kernel instead (accurate to ~1e-15 per phasor, summed in f64 per update
//! and memory, then rounded once into the memory).

use super::vsa_kernels::{self as kernels, Origin, Ray, Run, CHUNK, MAX_RUN};
use super::vsa_nufft::{self as nufft, PointGroup, SlotGrids, SpreadScratch, SubGrid};
use super::vsa_plan::{TileCache, VsaPlan, MAX_ABS_MEMORY};
use super::vsa_query::{query_groups, with_thread_scratch, GroupSpectrum};
use super::{validate_batch, Heatmaps, Mapper, UpdateReport};
use crate::error::{Error, Result};
use crate::geometry::{GridSpec, Scan};
use crate::parallel::{map_items, map_items_with};
use crate::persist::{expect_eq, StateReader, StateWriter};
use crate::vsa::{half_len, AxisPair};
use ndarray::{Array2, ArrayView1, ArrayView2};
use rayon::prelude::*;
use std::sync::Arc;

const STATE_KIND: &str = "VsaOgm";
const STATE_VERSION: u32 = 1;
/// Groups per query work item: the kernel passes over the cell tables once
/// per batch; larger batches measured no faster (their f64 accumulators
/// leave L1).
const QUERY_BATCH: usize = 2;
/// Scan updates sum up to this many run sums per slot in f32 before adding
/// them to the memory (relative rounding ~`SCAN_FLUSH_TERMS` 2^-24 of the
/// partial sum at worst, ~8 2^-24 typically; fewer additions to the memory,
/// whose own rounding then grows with the flushes, not the terms).
const SCAN_FLUSH_TERMS: u32 = 64;
/// Scans with fewer points than this per touched memory on average are
/// summed ray by ray without consulting the non-uniform FFT's cost model
/// (its cost per bin and memory, `2 w^2 = 128` f32 multiply-adds, is that
/// of ~16 direct phasors).
const NUFFT_MIN_POINTS_PER_SLOT: usize = 32;
/// Cost model of the ray sums (f32 multiply-add equivalents per bin): per
/// ray, about three `sincos` (step phase, run midpoints, end point) of ~25;
/// per point, two for the Chebyshev recurrence (counted apart).
const DIRECT_PER_RAY: usize = 75;
/// Refuse configurations whose state would exceed this many bytes.
pub(crate) const MAX_STATE_BYTES: usize = 1 << 32;
/// Largest hypervector dimension accepted (2^24), checked before any size
/// is derived from it so that no size arithmetic can overflow.
pub const MAX_DIM: usize = 1 << 24;

/// Parameters of [`VsaOgm`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VsaOgmConfig {
    /// Hypervector dimension `D` (>= 2).
    pub dim: usize,
    /// Length scale `l` in metres: the first zero of the similarity kernel.
    pub length_scale_m: f64,
    /// Tiles per axis `T` (`1 <= T <= min(nx, ny)`).
    pub tiles: usize,
    /// Entropy-disk radii in cells, `[occupied, empty]` (<= 64).
    pub entropy_radius_cells: [usize; 2],
    /// Seed of the axis vectors.
    pub seed: u64,
}

impl Default for VsaOgmConfig {
    /// The paper's MarsExplorer settings: D = 4096, l = 3 m, 4 tiles per
    /// axis, entropy radii 1 and 1, seed 0.
    fn default() -> Self {
        VsaOgmConfig {
            dim: 4096,
            length_scale_m: 3.0,
            tiles: 4,
            entropy_radius_cells: [1, 1],
            seed: 0,
        }
    }
}

impl VsaOgmConfig {
    /// The paper's race-car settings: D = 10000, l = 1 m, 8 tiles per axis,
    /// entropy radii 1 and 1, seed 0 (the race-car benchmark workload,
    /// [`crate::scene::workloads::race_car`]).
    pub fn race_car() -> Self {
        VsaOgmConfig {
            dim: 10_000,
            length_scale_m: 1.0,
            tiles: 8,
            ..VsaOgmConfig::default()
        }
    }
}

/// How the grid is cut into tiles (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TileLayout {
    pub(crate) spec: GridSpec,
    pub(crate) tiles: usize,
    pub(crate) q_x: usize,
    pub(crate) q_y: usize,
    /// `ix / q_x` and `iy / q_y` by a multiplication (every located point
    /// needs both; a hardware division costs ~10x more).
    div_x: ExactDivisor,
    div_y: ExactDivisor,
}

/// Division of a cell index (`< 2^32`; grids hold at most
/// [`crate::geometry::grid::MAX_CELLS`] cells) by a fixed divisor `d >= 1`
/// as `floor(n / d) = (c n) >> 64` with `c = ceil(2^64 / d)`, exact for
/// every 32-bit `n` and `d >= 2` (Lemire, Kaser and Kurz, "Faster
/// remainder by direct computation", 2019); `c = 0` stands for `d = 1`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct ExactDivisor {
    c: u64,
}

impl ExactDivisor {
    fn new(d: usize) -> Self {
        debug_assert!(d >= 1 && d <= u32::MAX as usize);
        ExactDivisor {
            c: if d == 1 { 0 } else { u64::MAX / d as u64 + 1 },
        }
    }

    #[inline(always)]
    fn div(self, n: usize) -> usize {
        debug_assert!(n <= u32::MAX as usize);
        if self.c == 0 {
            n
        } else {
            ((self.c as u128 * n as u128) >> 64) as usize
        }
    }
}

impl TileLayout {
    /// `tiles` per axis over `spec`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] unless `1 <= tiles <= min(nx, ny)`.
    pub fn new(spec: GridSpec, tiles: usize) -> Result<Self> {
        let (nx, ny) = spec.shape();
        if tiles == 0 || tiles > nx || tiles > ny {
            return Err(Error::param(
                "tiles",
                format!(
                    "must lie in [1, min(nx, ny)] = [1, {}], got {tiles}",
                    nx.min(ny)
                ),
            ));
        }
        let (q_x, q_y) = (nx.div_ceil(tiles), ny.div_ceil(tiles));
        Ok(TileLayout {
            spec,
            tiles,
            q_x,
            q_y,
            div_x: ExactDivisor::new(q_x),
            div_y: ExactDivisor::new(q_y),
        })
    }
    /// Tiles per axis `T`.
    pub fn tiles_per_axis(&self) -> usize {
        self.tiles
    }
    /// Number of tiles `T^2`.
    pub fn n_tiles(&self) -> usize {
        self.tiles * self.tiles
    }
    /// Cells per tile along x, `q_x = ceil(nx / T)`.
    pub fn q_x(&self) -> usize {
        self.q_x
    }
    /// Cells per tile along y, `q_y = ceil(ny / T)`.
    pub fn q_y(&self) -> usize {
        self.q_y
    }
    /// Index `ty T + tx` of tile `(tx, ty)`.
    pub fn tile_index(&self, tx: usize, ty: usize) -> usize {
        ty * self.tiles + tx
    }
    /// Tile `(tx, ty)` holding cell `(ix, iy)`.
    pub fn tile_of_cell(&self, ix: usize, iy: usize) -> (usize, usize) {
        (self.div_x.div(ix), self.div_y.div(iy))
    }
    /// World coordinates (m) of the lower-left corner of tile `(tx, ty)`.
    pub fn tile_origin_m(&self, tx: usize, ty: usize) -> (f64, f64) {
        let [x_min, _, y_min, _] = self.spec.bounds();
        let res = self.spec.resolution_m();
        (
            x_min + (tx * self.q_x) as f64 * res,
            y_min + (ty * self.q_y) as f64 * res,
        )
    }
    /// Offset (m) of tile `(tx, ty)`'s origin from the world minimum.
    fn tile_offset_m(&self, tx: usize, ty: usize) -> (f64, f64) {
        let res = self.spec.resolution_m();
        ((tx * self.q_x) as f64 * res, (ty * self.q_y) as f64 * res)
    }
    /// The tile index and tile-local coordinates (m) of a world point, or
    /// `None` outside the world. Local coordinates are
    /// `(x - x_min) - tx q_x res`, likewise for y.
    pub fn locate(&self, x: f64, y: f64) -> Option<(usize, f64, f64)> {
        let (ix, iy) = self.spec.cell_of(x, y)?;
        let (tx, ty) = self.tile_of_cell(ix, iy);
        let [x_min, _, y_min, _] = self.spec.bounds();
        let (ox, oy) = self.tile_offset_m(tx, ty);
        Some((self.tile_index(tx, ty), (x - x_min) - ox, (y - y_min) - oy))
    }
    /// Tile-local coordinate (m) of the centre of local cell `i`.
    pub fn cell_centre_local(&self, i: usize) -> f64 {
        (i as f64 + 0.5) * self.spec.resolution_m()
    }
}

/// Encoding phases `phi_k * c_i / l` (rad) of the tile-local cell centres
/// `c_i = (i + 1/2) res`, `i < n_cells`, for half-spectrum axis phases
/// `axis`: shape `(n_cells, K)`. The query vector of local cell `(i, j)` has
/// spectrum `e^{i (PX[i, k] + PY[j, k])}`.
pub fn cell_encoding_phases(
    axis: &[f64],
    n_cells: usize,
    resolution_m: f64,
    length_scale_m: f64,
) -> Array2<f64> {
    Array2::from_shape_fn((n_cells, axis.len()), |(i, k)| {
        axis[k] * (i as f64 + 0.5) * resolution_m / length_scale_m
    })
}

/// Accumulator slots touched by one update: slot `s` is memory group
/// `groups[s]` (group = class * T^2 + tile, class 0 = occupied, 1 = empty).
struct Slots {
    groups: Vec<usize>,
    slot_of: Vec<u32>,
}

impl Slots {
    fn new(n_groups: usize) -> Self {
        Slots {
            groups: Vec::new(),
            slot_of: vec![u32::MAX; n_groups],
        }
    }
    fn slot(&mut self, group: usize) -> u32 {
        if self.slot_of[group] == u32::MAX {
            self.slot_of[group] = self.groups.len() as u32;
            self.groups.push(group);
        }
        self.slot_of[group]
    }
}

/// The exact VSA-OGM mapper (see the module docs): a shared read-only
/// [`VsaPlan`] and this map's state (its memories and a tile cache).
#[derive(Debug, Clone)]
pub struct VsaOgm {
    plan: Arc<VsaPlan>,
    /// Half spectra, group-major: group `g` at `[2 K g, 2 K (g + 1))`,
    /// real parts then imaginary parts.
    memory: Vec<f32>,
    cache: TileCache,
}

impl VsaOgm {
    /// A mapper over `spec` with `config`.
    ///
    /// # Errors
    /// As [`VsaPlan::new`].
    pub fn new(spec: GridSpec, config: VsaOgmConfig) -> Result<Self> {
        Ok(VsaOgm::with_plan(Arc::new(VsaPlan::new(spec, config)?)))
    }

    /// An empty map on a shared plan (maps of the same settings share
    /// one plan's tables).
    pub fn with_plan(plan: Arc<VsaPlan>) -> Self {
        VsaOgm {
            memory: vec![0.0; plan.groups() * 2 * plan.half()],
            cache: TileCache::new(&plan),
            plan,
        }
    }

    /// The read-only plan.
    pub fn plan(&self) -> &Arc<VsaPlan> {
        &self.plan
    }

    /// The parameters.
    pub fn config(&self) -> &VsaOgmConfig {
        &self.plan.config
    }

    /// The tile layout.
    pub fn layout(&self) -> &TileLayout {
        &self.plan.layout
    }

    /// The axis vectors (half-spectrum phases) of this mapper's seed.
    pub fn axes(&self) -> &AxisPair {
        &self.plan.axes
    }

    /// Encoding phases of the tile-local cell centres along x, `(q_x, K)`
    /// (see [`cell_encoding_phases`]).
    pub fn cell_phases_x(&self) -> Array2<f64> {
        self.plan.cell_phases_x()
    }

    /// Encoding phases of the tile-local cell centres along y, `(q_y, K)`.
    pub fn cell_phases_y(&self) -> Array2<f64> {
        self.plan.cell_phases_y()
    }

    /// The tile index and encoding phases `(phi^X_k x_l + phi^Y_k y_l) / l`
    /// (length `K`) of a world point, or `None` outside the world.
    pub fn point_phases(&self, x: f64, y: f64) -> Option<(usize, Vec<f64>)> {
        self.plan.point_phases(x, y)
    }

    /// Half spectrum `F_k` (length `K`) of the memory of `tile` for the
    /// occupied (`occupied = true`) or empty class, as `(re, im)`.
    ///
    /// # Panics
    /// If `tile >= T^2`.
    pub fn memory_spectrum(&self, occupied: bool, tile: usize) -> (&[f32], &[f32]) {
        assert!(tile < self.plan.layout.n_tiles(), "tile out of range");
        let g = if occupied {
            0
        } else {
            self.plan.layout.n_tiles()
        } + tile;
        let k = self.half();
        self.memory[2 * k * g..2 * k * (g + 1)].split_at(k)
    }

    /// Forgets the cached heatmaps and grid, so the next
    /// [`Mapper::heatmaps`] or [`Mapper::grid`] recomputes every tile that
    /// holds data (for benchmarks of the query; results are unchanged).
    pub fn invalidate_heatmaps(&mut self) {
        self.cache.stale.copy_from_slice(&self.cache.filled);
        self.cache.decoded = None;
    }

    fn half(&self) -> usize {
        self.plan.half()
    }

    /// Accumulates into the memories of `slots`, chunk by chunk of
    /// [`CHUNK`] bins: `work(c0, c1, out)` adds to `out[2 s]`, `out[2 s + 1]`
    /// (real and imaginary parts of slot `s`'s memory, bins `c0..c1`) in
    /// place. Chunks run in parallel over the current pool when worth it
    /// (`work_per_chunk` ~ ns, see [`crate::parallel::worth_parallel`]);
    /// chunk boundaries do not depend on the thread count.
    fn apply_chunks<F>(&mut self, slots: &Slots, work_per_chunk: usize, work: F)
    where
        F: Fn(usize, usize, &mut [&mut [f32]]) + Sync,
    {
        let k = self.half();
        if slots.groups.is_empty() || k == 0 {
            return;
        }
        let n_chunks = k.div_ceil(CHUNK);
        // Per chunk, the slots' memory slices for its bins, in slot order.
        let mut jobs: Vec<Vec<&mut [f32]>> = (0..n_chunks)
            .map(|_| Vec::with_capacity(2 * slots.groups.len()))
            .collect();
        let mut by_group: Vec<Option<&mut [f32]>> =
            self.memory.chunks_mut(2 * k).map(Some).collect();
        for &g in &slots.groups {
            let (re, im) = by_group[g]
                .take()
                .expect("slots hold distinct groups")
                .split_at_mut(k);
            for (job, (r, i)) in jobs
                .iter_mut()
                .zip(re.chunks_mut(CHUNK).zip(im.chunks_mut(CHUNK)))
            {
                job.push(r);
                job.push(i);
            }
        }
        let run = |(c, out): (usize, &mut Vec<&mut [f32]>)| {
            let c0 = c * CHUNK;
            work(c0, (c0 + CHUNK).min(k), out)
        };
        if crate::parallel::worth_parallel(n_chunks, work_per_chunk) {
            jobs.par_iter_mut().enumerate().for_each(run);
        } else {
            jobs.iter_mut().enumerate().for_each(run);
        }
        for &g in &slots.groups {
            self.cache.touch(g);
        }
    }

    /// Ray-structured update (the closed form behind [`Mapper::update_scan`]):
    /// each ray's interpolated points are cut into runs of consecutive
    /// points in one tile (at most [`MAX_RUN`]), each run summed by the f32
    /// kernel from its midpoint (see [`kernels::add_runs`]); end points are
    /// runs of one. `None` if this mapper's tiles are too large for the
    /// f32 kernel, in which case the caller falls back to the flattened
    /// points (f64).
    fn update_rays(&mut self, scan: &Scan) -> Option<UpdateReport> {
        if !self.plan.single_precision {
            return None;
        }
        if let Some(report) = self.update_dense(scan) {
            return Some(report);
        }
        let m = scan.interpolation;
        let [x_min, _, y_min, _] = self.plan.spec.bounds();
        let [sx, sy] = [scan.origin[0], scan.origin[1]];
        let tiles = self.plan.layout.tiles;
        let mut slots = Slots::new(2 * self.plan.layout.n_tiles());
        let mut rays = Vec::with_capacity(scan.n_rays());
        let mut runs: Vec<Run> = Vec::with_capacity(2 * scan.n_rays());
        let mut report = UpdateReport::default();
        let (mut long_rays, mut points_in_runs) = (0usize, 0usize);
        // M = 1: rays whose end may be derived from their free point and the
        // sensor origin, as ((free tile, end tile, end slot), ray).
        let mut doubling: Vec<((usize, usize, u32), usize)> = Vec::new();
        for (i, row) in scan.ends.rows().into_iter().enumerate() {
            let (dx, dy) = (row[0] - sx, row[1] - sy);
            let first = runs.len();
            // The open run: (tile, slot, j0, j1).
            let mut open: Option<(usize, u32, usize, usize)> = None;
            let mut close = |(tile, slot, j0, j1): (usize, u32, usize, usize)| {
                // Midpoint at t = (j0 + j1) / (2 (M + 1)), in the tile's
                // frame; for one point the same arithmetic as `Scan::points`
                // and `TileLayout::locate`.
                let t = (j0 + j1) as f64 / (2 * (m + 1)) as f64;
                let (offx, offy) = self.plan.layout.tile_offset_m(tile % tiles, tile / tiles);
                let x = (sx + t * dx - x_min) - offx;
                let y = (sy + t * dy - y_min) - offy;
                runs.push(Run {
                    mid: [x as f32, y as f32],
                    n: (j1 - j0 + 1) as u32,
                    slot,
                });
            };
            for j in 1..=m {
                // Same arithmetic as `Scan::points`, so points land in the same cells.
                let t = j as f64 / (m + 1) as f64;
                match self.plan.layout.locate(sx + t * dx, sy + t * dy) {
                    Some((tile, _, _)) => {
                        report.accepted += 1;
                        let slot = slots.slot(self.plan.group(0, tile));
                        match open.as_mut() {
                            Some(r) if r.1 == slot && r.3 + 1 - r.2 < MAX_RUN as usize => r.3 = j,
                            _ => {
                                if let Some(r) = open.take() {
                                    close(r);
                                }
                                open = Some((tile, slot, j, j));
                            }
                        }
                    }
                    None => {
                        report.dropped_outside += 1;
                        if let Some(r) = open.take() {
                            close(r);
                        }
                    }
                }
            }
            // (tile, n) of a run that ends with point M, the one before the end point.
            let last = open.map(|(tile, _, j0, j1)| (tile, j1 + 1 - j0));
            if let Some(r) = open.take() {
                close(r);
            }
            match self.plan.layout.locate(row[0], row[1]) {
                Some((tile, xl, yl)) => {
                    report.accepted += 1;
                    // After a run of >= 2 points in the same tile (the ray's
                    // step phase is computed anyway), the kernel derives the
                    // end point's phasor from that run's (`n = 0`).
                    let derived = last.is_some_and(|(t, n)| t == tile && n >= 2);
                    let slot = slots.slot(self.plan.group(scan.end_labels[i], tile));
                    if let Some((free_tile, 1)) = last.filter(|_| m == 1) {
                        doubling.push(((free_tile, tile, slot), i));
                    }
                    runs.push(Run {
                        mid: [xl as f32, yl as f32],
                        n: if derived { 0 } else { 1 },
                        slot,
                    });
                }
                None => report.dropped_outside += 1,
            }
            let ray_runs = &runs[first..];
            if ray_runs.iter().any(|r| r.n > 1) {
                long_rays += 1;
                points_in_runs += ray_runs.iter().map(|r| r.n as usize + 1).sum::<usize>();
            }
            let quarter = 0.25 / (m + 1) as f64;
            rays.push(Ray {
                quarter_step: [(dx * quarter) as f32, (dy * quarter) as f32],
                runs: first..runs.len(),
                end_origin: None,
            });
        }
        let origins = self.derive_ends_by_doubling([sx, sy], &mut doubling, &mut rays, &mut runs);
        // ~ns per chunk: a sincos per run, origin and long ray, an FMA per point.
        let work = CHUNK * (runs.len() + origins.len() + long_rays + points_in_runs / 16) / 2;
        self.apply_runs(&slots, &rays, &runs, &origins, SCAN_FLUSH_TERMS, work);
        self.cache.dropped = self
            .cache
            .dropped
            .saturating_add(report.dropped_outside as u64);
        Some(report)
    }

    /// A dense scan by the non-uniform FFT of `vsa_nufft` (when its cost
    /// model beats the ray sums: at least [`NUFFT_MIN_POINTS_PER_SLOT`]
    /// points per touched memory on average, and fewer multiply-adds than
    /// [`DIRECT_PER_RAY`] per ray and bin): the scan's points (same
    /// arithmetic as [`Scan::points`] and [`TileLayout::locate`], so they
    /// land in the same cells) are grouped by memory and sub-tile, each
    /// group's frequency grid is spread in f64 (groups in parallel), and the
    /// memories receive the interpolated sums in chunks of bins. `None`
    /// (nothing changed) otherwise.
    fn update_dense(&mut self, scan: &Scan) -> Option<UpdateReport> {
        let m = scan.interpolation;
        let n_rays = scan.n_rays();
        if n_rays * (m + 1) < 2 * NUFFT_MIN_POINTS_PER_SLOT {
            return None;
        }
        let [sx, sy] = [scan.origin[0], scan.origin[1]];
        let mut slots = Slots::new(2 * self.plan.layout.n_tiles());
        // (slot, tile-local point), in scan order.
        let mut located: Vec<(u32, [f64; 2])> = Vec::with_capacity(n_rays * (m + 1));
        let mut report = UpdateReport::default();
        let layout = &self.plan.layout;
        let mut add =
            |x: f64, y: f64, label: u8, report: &mut UpdateReport| match layout.locate(x, y) {
                Some((tile, xl, yl)) => {
                    report.accepted += 1;
                    located.push((slots.slot(self.plan.group(label, tile)), [xl, yl]));
                }
                None => report.dropped_outside += 1,
            };
        // A ray's free points lie at t_j = j / (M + 1), as in `Scan::points`.
        let ts: Vec<f64> = (1..=m).map(|j| j as f64 / (m + 1) as f64).collect();
        for (i, row) in scan.ends.rows().into_iter().enumerate() {
            let (dx, dy) = (row[0] - sx, row[1] - sy);
            // The free points, then the end (one call site, inlined).
            for j in 0..=m {
                let (x, y, label) = match ts.get(j) {
                    Some(&t) => (sx + t * dx, sy + t * dy, 0),
                    None => (row[0], row[1], scan.end_labels[i]),
                };
                add(x, y, label, &mut report);
            }
        }
        // None inside the world: nothing to spread (the ray path counts the drops).
        if report.accepted == 0 || report.accepted < NUFFT_MIN_POINTS_PER_SLOT * slots.groups.len()
        {
            return None;
        }
        let plan = Arc::clone(&self.plan);
        let tables = plan.nufft(CHUNK);
        // Group by (slot, sub-tile), in order of first appearance.
        let (nsx, nsy) = tables.sub_tiles();
        let mut group_of = vec![u32::MAX; slots.slot_of.len() * nsx * nsy];
        let mut groups: Vec<PointGroup> = Vec::new();
        for &(slot, [x, y]) in &located {
            let (sub, uv) = tables.locate(x, y);
            let key = (slot as usize * nsx + sub.0) * nsy + sub.1;
            if group_of[key] == u32::MAX {
                group_of[key] = groups.len() as u32;
                groups.push(PointGroup {
                    slot,
                    sub,
                    points: Vec::new(),
                });
            }
            groups[group_of[key] as usize].points.push(uv);
        }
        let (per_point, per_bin_group) = tables.costs();
        let k = self.half();
        let fft_cost = report.accepted * per_point + k * groups.len() * per_bin_group;
        let ray_cost = k * (DIRECT_PER_RAY * n_rays + 2 * report.accepted);
        if fft_cost >= ray_cost {
            return None;
        }
        let half_nodes = tables.half_nodes();
        // ~ns: f32 multiply-add equivalents, ~16 per ns.
        let spread_work = report.accepted / groups.len() * per_point / 16;
        let grids: Vec<SubGrid> = map_items_with(
            groups.len(),
            spread_work,
            || SpreadScratch::new(tables),
            |scratch, g| {
                let group = &groups[g];
                let (mut re, mut im) = (vec![0.0; half_nodes], vec![0.0; half_nodes]);
                nufft::spread(tables, &group.points, scratch, &mut re, &mut im);
                SubGrid {
                    re,
                    im,
                    slot: group.slot,
                    sub: group.sub,
                }
            },
        );
        let grids = SlotGrids::new(tables, &grids);
        let work = CHUNK * groups.len() * per_bin_group / 16;
        self.apply_chunks(&slots, work, |c0, c1, out| {
            nufft::interpolate(tables, &grids, c0, c1, out);
        });
        self.cache.dropped = self
            .cache
            .dropped
            .saturating_add(report.dropped_outside as u64);
        Some(report)
    }

    /// Interpolation M = 1: a ray's end `e` is twice its free point `p` (a
    /// run of one) minus the sensor origin `o`, so in the tile frames of `p`
    /// (tile `t`) and `e` (tile `t'`), `e_l = 2 p_l - v` with the virtual
    /// origin `v = (o - w_min) + O_t' - 2 O_t` (`O` = tile offsets, `w_min` =
    /// world minimum; `v = o_l` when `t = t'`; `p` and `e` lie in the world,
    /// so `|v|` is at most a few world extents). Rays are grouped by `(t,
    /// t', end slot)`; each group of at least two rays (one gains nothing:
    /// a sincos either way), cut into groups of at most [`SCAN_FLUSH_TERMS`]
    /// (the terms of one f32 sum), gets an origin: its rays' end runs are
    /// removed and derived by the kernel instead (see [`kernels::Ray`]).
    fn derive_ends_by_doubling(
        &self,
        [sx, sy]: [f64; 2],
        candidates: &mut [((usize, usize, u32), usize)],
        rays: &mut [Ray],
        runs: &mut Vec<Run>,
    ) -> Vec<Origin> {
        let [x_min, _, y_min, _] = self.plan.spec.bounds();
        let tiles = self.plan.layout.tiles;
        let mut origins = Vec::new();
        candidates.sort_unstable();
        for same in candidates.chunk_by(|a, b| a.0 == b.0) {
            let (t, t_end, slot) = same[0].0;
            let (ox, oy) = self.plan.layout.tile_offset_m(t % tiles, t / tiles);
            let (ex, ey) = self.plan.layout.tile_offset_m(t_end % tiles, t_end / tiles);
            let v = [(sx - x_min) + ex - 2.0 * ox, (sy - y_min) + ey - 2.0 * oy];
            for group in same.chunks(SCAN_FLUSH_TERMS as usize) {
                if group.len() < 2 {
                    continue;
                }
                let origin = origins.len() as u32;
                origins.push(Origin { v, slot });
                for &(_, ray) in group {
                    rays[ray].end_origin = Some(origin);
                }
            }
        }
        if !origins.is_empty() {
            // Drop the derived end runs (each the last run of its ray).
            let all = std::mem::take(runs);
            for ray in rays.iter_mut() {
                let first = runs.len();
                let end = ray.runs.end - usize::from(ray.end_origin.is_some());
                runs.extend_from_slice(&all[ray.runs.start..end]);
                ray.runs = first..runs.len();
            }
        }
        origins
    }

    /// Adds `runs` (grouped by `rays`, with the rays' `origins`) to the
    /// memories of `slots` with the f32 kernel, `flush_terms` terms per f32
    /// partial sum.
    fn apply_runs(
        &mut self,
        slots: &Slots,
        rays: &[Ray],
        runs: &[Run],
        origins: &[Origin],
        flush_terms: u32,
        work_per_chunk: usize,
    ) {
        let plan = Arc::clone(&self.plan);
        let (rate_x, rate_y) = (&plan.rate_x32, &plan.rate_y32);
        self.apply_chunks(slots, work_per_chunk, |c0, c1, out| {
            kernels::add_runs(
                &rate_x[c0..c1],
                &rate_y[c0..c1],
                rays,
                runs,
                origins,
                flush_terms,
                out,
            );
        });
    }

    /// Recomputes the heatmaps of stale groups with the f32 query kernel
    /// [`query_groups`] (`G_k = w_k F_k`, `L = G conj(A)` formed in f32,
    /// `h = L R / (D ||M||)` with f32 products, f32 lane sums of at most 64
    /// terms, f64 beyond) over fixed batches of [`QUERY_BATCH`] groups. A
    /// group's result does not depend on its batch, so results are
    /// independent of the thread count; small jobs (MarsExplorer) run in
    /// the calling thread ([`map_items`]), each item with its thread's
    /// scratch ([`with_thread_scratch`]).
    fn refresh(&mut self) {
        let stale = self.cache.stale_groups();
        if stale.is_empty() {
            return;
        }
        let k = self.half();
        let cells = self.plan.layout.q_x * self.plan.layout.q_y;
        let d = self.plan.config.dim as f64;
        let this = &*self;
        // ~32 multiply-adds per ns on one AVX-512 core.
        let work = QUERY_BATCH * this.plan.query.work_per_group() / 32;
        let maps: Vec<Vec<f64>> = map_items(stale.len().div_ceil(QUERY_BATCH), work, |item| {
            with_thread_scratch(&this.plan.query, |scratch| {
                let batch = &stale[item * QUERY_BATCH..((item + 1) * QUERY_BATCH).min(stale.len())];
                let spectra: Vec<GroupSpectrum> = batch
                    .iter()
                    .map(|&g| {
                        let (re, im) = this.memory[2 * k * g..2 * k * (g + 1)].split_at(k);
                        GroupSpectrum { re, im }
                    })
                    .collect();
                let mut out = vec![0.0f64; batch.len() * cells];
                query_groups(
                    &this.plan.query,
                    &this.plan.weights,
                    d,
                    &spectra,
                    scratch,
                    &mut out,
                );
                out
            })
        });
        let heat = maps.iter().flat_map(|m| m.chunks_exact(cells));
        for (&g, map) in stale.iter().zip(heat) {
            self.cache.store(g, map.iter().copied(), cells);
        }
    }

    /// Loads a mapper written by [`Mapper::save`].
    ///
    /// # Errors
    /// [`Error::StateFormat`] for a corrupt, truncated or foreign file or
    /// one whose parameters are invalid; [`Error::Io`] for read failures.
    pub fn load(r: &mut dyn std::io::Read) -> Result<Self> {
        let mut rd = StateReader::open(r, STATE_KIND, STATE_VERSION)?;
        let bounds = rd.f64s()?;
        let resolution = rd.f64()?;
        let dim = rd.u64()?;
        let length_scale_m = rd.f64()?;
        let tiles = rd.u64()?;
        let r_occ = rd.u64()?;
        let r_emp = rd.u64()?;
        let seed = rd.u64()?;
        let dropped = rd.u64()?;
        let filled = rd.bytes()?;
        let memory = rd.f64s()?;
        rd.finish()?;
        if memory
            .iter()
            .any(|v| !v.is_finite() || v.abs() > MAX_ABS_MEMORY)
        {
            return Err(Error::StateFormat(format!(
                "memory holds invalid values (not finite, or beyond {MAX_ABS_MEMORY:e} in magnitude)"
            )));
        }
        let memory: Vec<f32> = memory.into_iter().map(|v| v as f32).collect();
        expect_eq("number of world bounds", bounds.len(), 4)?;
        let bad = |e: Error| Error::StateFormat(format!("stored parameters are invalid: {e}"));
        let spec =
            GridSpec::new([bounds[0], bounds[1], bounds[2], bounds[3]], resolution).map_err(bad)?;
        let to_usize = |v: u64| {
            usize::try_from(v).map_err(|_| Error::StateFormat("value out of range".into()))
        };
        let config = VsaOgmConfig {
            dim: to_usize(dim)?,
            length_scale_m,
            tiles: to_usize(tiles)?,
            entropy_radius_cells: [to_usize(r_occ)?, to_usize(r_emp)?],
            seed,
        };
        // The memory must have the length the parameters imply before they
        // size anything (`new` allocates per-tile tables from them).
        let implied = config
            .tiles
            .checked_mul(config.tiles)
            .and_then(|t| t.checked_mul(4)?.checked_mul(half_len(config.dim)));
        if config.dim > MAX_DIM || implied != Some(memory.len()) {
            return Err(Error::StateFormat(format!(
                "memory length mismatch: the file holds {} values, dim {} and tiles {} \
                 imply {}",
                memory.len(),
                config.dim,
                config.tiles,
                implied.map_or("more than fit in memory".into(), |n| n.to_string())
            )));
        }
        let mut m = VsaOgm::new(spec, config).map_err(bad)?;
        expect_eq("memory length", memory.len(), m.memory.len())?;
        expect_eq("group count", filled.len(), m.cache.filled.len())?;
        if memory.iter().any(|v| !v.is_finite()) || filled.iter().any(|&f| f > 1) {
            return Err(Error::StateFormat("memory holds invalid values".into()));
        }
        m.memory = memory;
        let k2 = 2 * m.half();
        let memory = &m.memory;
        m.cache.restore_filled(&filled, |g| {
            memory[k2 * g..k2 * (g + 1)].iter().any(|&v| v != 0.0)
        });
        m.cache.dropped = dropped;
        Ok(m)
    }
}

impl Mapper for VsaOgm {
    fn name(&self) -> &'static str {
        "vsa"
    }

    fn grid_spec(&self) -> &GridSpec {
        &self.plan.spec
    }

    fn update(&mut self, points: ArrayView2<f64>, labels: ArrayView1<u8>) -> Result<UpdateReport> {
        let batch = validate_batch(&self.plan.spec, points, labels)?;
        let mut slots = Slots::new(2 * self.plan.layout.n_tiles());
        let located: Vec<(u32, [f64; 2])> = self
            .plan
            .locate_batch(points, &batch)
            .into_iter()
            .map(|(g, xl, yl)| (slots.slot(g), [xl, yl]))
            .collect();
        if self.plan.single_precision {
            // Lone points: runs of one in a single pseudo-ray.
            let runs: Vec<Run> = located
                .iter()
                .map(|&(slot, [x, y])| Run {
                    mid: [x as f32, y as f32],
                    n: 1,
                    slot,
                })
                .collect();
            let rays = [Ray {
                quarter_step: [0.0; 2],
                runs: 0..runs.len(),
                end_origin: None,
            }];
            // One term per f32 sum: the memory is the f64 sum of the points'
            // f32 phasors in input order, however the batch is split.
            self.apply_runs(&slots, &rays, &runs, &[], 1, CHUNK * runs.len() / 2);
        } else {
            let mut per_slot: Vec<Vec<[f64; 2]>> = vec![Vec::new(); slots.groups.len()];
            for &(slot, p) in &located {
                per_slot[slot as usize].push(p);
            }
            let plan = Arc::clone(&self.plan);
            let (rate_x, rate_y) = (&plan.rate_x, &plan.rate_y);
            self.apply_chunks(&slots, CHUNK * located.len() * 2, |c0, c1, out| {
                // Summed in f64 per slot, rounded once into the memory.
                let (mut re, mut im) = (vec![0.0f64; c1 - c0], vec![0.0f64; c1 - c0]);
                for (s, pts) in per_slot.iter().enumerate() {
                    re.fill(0.0);
                    im.fill(0.0);
                    kernels::add_points(&rate_x[c0..c1], &rate_y[c0..c1], pts, &mut re, &mut im);
                    for (d, v) in out[2 * s].iter_mut().zip(&re) {
                        *d += *v as f32;
                    }
                    for (d, v) in out[2 * s + 1].iter_mut().zip(&im) {
                        *d += *v as f32;
                    }
                }
            });
        }
        self.cache.dropped = self
            .cache
            .dropped
            .saturating_add(batch.dropped_outside as u64);
        Ok(UpdateReport {
            accepted: batch.occupied.len() + batch.empty.len(),
            dropped_outside: batch.dropped_outside,
        })
    }

    /// Closed-form ray sums (see the module docs); equal to updating with
    /// `scan.points()` up to the f32 rounding of the terms (~1e-6 of the
    /// point count per bin).
    fn update_scan(&mut self, scan: &Scan) -> Result<UpdateReport> {
        scan.validate()?;
        match self.update_rays(scan) {
            Some(report) => Ok(report),
            None => {
                let (points, labels) = scan.points();
                self.update(points.view(), labels.view())
            }
        }
    }

    fn grid(&mut self) -> Array2<f64> {
        self.refresh();
        self.cache.grid(&self.plan)
    }

    /// Cosine similarities `<M / ||M||, S(cell)>` per class (0 in tiles
    /// without points of that class).
    fn heatmaps(&mut self) -> Heatmaps {
        self.refresh();
        self.cache.heatmaps(&self.plan)
    }

    fn reset(&mut self) {
        let k = self.half();
        for g in 0..self.cache.filled.len() {
            if self.cache.filled[g] {
                self.memory[2 * k * g..2 * k * (g + 1)].fill(0.0);
            }
        }
        self.cache.reset(self.plan.cells_per_tile());
    }

    /// `2 T^2 D` values of 4 bytes: the two memories per tile, each the
    /// information of `D` reals (held as `D/2 + 1` complex f32 bins, whose
    /// bin 0 and, for even `D`, last bin are real), as the public code's
    /// f32 real vectors.
    fn memory_bytes(&self) -> usize {
        2 * self.plan.layout.n_tiles() * self.plan.config.dim * std::mem::size_of::<f32>()
    }

    fn dropped_points(&self) -> u64 {
        self.cache.dropped
    }

    fn save(&self, w: &mut dyn std::io::Write) -> Result<()> {
        let mut st = StateWriter::new();
        st.f64s(&self.plan.spec.bounds())
            .f64(self.plan.spec.resolution_m())
            .u64(self.plan.config.dim as u64)
            .f64(self.plan.config.length_scale_m)
            .u64(self.plan.config.tiles as u64)
            .u64(self.plan.config.entropy_radius_cells[0] as u64)
            .u64(self.plan.config.entropy_radius_cells[1] as u64)
            .u64(self.plan.config.seed)
            .u64(self.cache.dropped);
        let filled: Vec<u8> = self.cache.filled.iter().map(|&f| f as u8).collect();
        let memory: Vec<f64> = self.memory.iter().map(|&v| v as f64).collect();
        st.bytes(&filled).f64s(&memory);
        st.finish(STATE_KIND, STATE_VERSION, w)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn exact_divisor_equals_integer_division() {
        let mut rng = Rng::new(3);
        let mut divisors: Vec<usize> = (1..=300).collect();
        divisors.extend((0..200).map(|_| 1 + (rng.uniform() * (1u64 << 26) as f64) as usize));
        divisors.extend([1 << 26, (1 << 26) - 1, u32::MAX as usize]);
        let mut ns: Vec<usize> = (0..=20_000).collect();
        ns.extend((0..2_000).map(|_| (rng.uniform() * u32::MAX as f64) as usize));
        ns.extend([
            1 << 26,
            (1 << 26) - 1,
            u32::MAX as usize - 1,
            u32::MAX as usize,
        ]);
        for &d in &divisors {
            let div = ExactDivisor::new(d);
            for &n in &ns {
                assert_eq!(div.div(n), n / d, "{n} / {d}");
            }
        }
    }
}
