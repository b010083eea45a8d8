//! The read-only plan of a tiled VSA-OGM map and the bookkeeping state
//! every tiled map keeps beside its memories.
//!
//! As RustFFT splits a planner's plans from the buffers they run on, a
//! [`VsaPlan`] holds what depends only on the settings (the grid, the
//! parameters, the tile layout, the axis vectors and the tables derived
//! from them); it is `Send + Sync` and used through `&self`, so one plan in
//! an [`Arc`](std::sync::Arc) serves any number of maps of the same
//! settings ([`super::VsaOgm::with_plan`]). The state of one map is its
//! memories (the exact mapper's half spectra, the spiking mapper's
//! resonators) plus a [`TileCache`]: which groups hold points, which
//! heatmaps are stale, the cached tile heatmaps and decoded grid. Both
//! mappers locate points, assemble heatmaps and decode the grid through
//! the plan and the cache, one implementation each.

use super::decode::{decode_grid, MAX_ENTROPY_RADIUS};
use super::vsa_nufft::NufftTables;
use super::vsa_ogm::{cell_encoding_phases, TileLayout, VsaOgmConfig, MAX_DIM, MAX_STATE_BYTES};
use super::vsa_query::QueryTables;
use super::{Heatmaps, ValidatedBatch};
use crate::error::{require_positive, Error, Result};
use crate::geometry::GridSpec;
use crate::vsa::fastmath::{MAX_PHASE, MAX_PHASE_F32};
use crate::vsa::{half_len, half_weight, AxisPair};
use ndarray::{Array2, ArrayView2};
use std::f64::consts::PI;
use std::sync::OnceLock;

/// Settings-only data of a tiled VSA-OGM map (see the module docs).
#[derive(Debug, Clone)]
pub struct VsaPlan {
    pub(crate) spec: GridSpec,
    pub(crate) config: VsaOgmConfig,
    pub(crate) layout: TileLayout,
    pub(crate) axes: AxisPair,
    /// `phi^X_k / l`, `phi^Y_k / l` (rad per metre).
    pub(crate) rate_x: Vec<f64>,
    pub(crate) rate_y: Vec<f64>,
    /// The same rates in f32, for the single-precision kernel.
    pub(crate) rate_x32: Vec<f32>,
    pub(crate) rate_y32: Vec<f32>,
    /// Whether every encoding phase `a_k x_l + b_k y_l` of a point in its
    /// tile stays within [`MAX_PHASE_F32`] (`pi (q_x + q_y) res / l`), so
    /// updates may use the f32 kernel; else they use the f64 one.
    pub(crate) single_precision: bool,
    /// `w_k` of the half spectrum.
    pub(crate) weights: Vec<f64>,
    /// The cell phasors `A_ik`, `B_jk` packed in f32 for the query kernel.
    pub(crate) query: QueryTables,
    /// The non-uniform FFT tables of dense scan updates, made on first use
    /// (maps that never see a dense scan, e.g. the spiking mapper's, do not
    /// pay for them).
    nufft: OnceLock<NufftTables>,
}

impl VsaPlan {
    /// The plan of a map over `spec` with `config`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] if `dim` is outside `[2, MAX_DIM]`, `length_scale_m` is not
    /// finite and positive, `tiles` is outside `[1, min(nx, ny)]`, an
    /// entropy radius exceeds 64, the state would exceed 4 GiB, or the
    /// length scale is so small against the world that encoding phases
    /// exceed 1e6 rad.
    pub fn new(spec: GridSpec, config: VsaOgmConfig) -> Result<Self> {
        if !(2..=MAX_DIM).contains(&config.dim) {
            return Err(Error::param(
                "dim",
                format!("must lie in [2, {MAX_DIM}], got {}", config.dim),
            ));
        }
        require_positive("length_scale_m", config.length_scale_m)?;
        for r in config.entropy_radius_cells {
            if r > MAX_ENTROPY_RADIUS {
                return Err(Error::param(
                    "entropy_radius_cells",
                    format!("must be <= {MAX_ENTROPY_RADIUS}, got {r}"),
                ));
            }
        }
        let layout = TileLayout::new(spec, config.tiles)?;
        let k = half_len(config.dim);
        let groups = 2 * layout.n_tiles();
        let state_bytes = groups
            .checked_mul(2 * k + layout.q_x * layout.q_y)
            .and_then(|n| n.checked_add(2 * k * (layout.q_x + layout.q_y)))
            .and_then(|n| n.checked_mul(8));
        if state_bytes.is_none_or(|b| b > MAX_STATE_BYTES) {
            return Err(Error::param(
                "dim",
                "dimension x tiles gives a state above 4 GiB",
            ));
        }
        let [x_min, x_max, y_min, y_max] = spec.bounds();
        let extent = (x_max - x_min).max(y_max - y_min) + spec.resolution_m();
        if PI * 2.0 * extent / config.length_scale_m > MAX_PHASE {
            return Err(Error::param(
                "length_scale_m",
                format!(
                    "{} m is too small for a world of {extent} m",
                    config.length_scale_m
                ),
            ));
        }
        let axes = AxisPair::from_seed(config.dim, config.seed)?;
        let l = config.length_scale_m;
        let rate_x: Vec<f64> = axes.x.iter().map(|p| p / l).collect();
        let rate_y: Vec<f64> = axes.y.iter().map(|p| p / l).collect();
        let weights = (0..k).map(|i| half_weight(config.dim, i)).collect();
        let res = spec.resolution_m();
        // |phi_k| <= pi and 0 <= x_l < q_x res (likewise y); the margin
        // covers rounding of the local coordinates.
        let tile_phase = PI * (layout.q_x + layout.q_y) as f64 * res / l * (1.0 + 1e-6);
        let single_precision = tile_phase <= MAX_PHASE_F32 as f64;
        let px = cell_encoding_phases(&axes.x, layout.q_x, res, l);
        let py = cell_encoding_phases(&axes.y, layout.q_y, res, l);
        let query = QueryTables::from_phases(px.view(), py.view());
        Ok(VsaPlan {
            spec,
            config,
            layout,
            axes,
            rate_x32: rate_x.iter().map(|&v| v as f32).collect(),
            rate_y32: rate_y.iter().map(|&v| v as f32).collect(),
            rate_x,
            rate_y,
            single_precision,
            weights,
            query,
            nufft: OnceLock::new(),
        })
    }

    /// The non-uniform FFT tables of this plan's tiles, visited in chunks
    /// of `chunk` bins (built on first use; `chunk` must be the same at
    /// every call).
    pub(crate) fn nufft(&self, chunk: usize) -> &NufftTables {
        let t = self.nufft.get_or_init(|| {
            let res = self.spec.resolution_m();
            NufftTables::new(
                &self.rate_x,
                &self.rate_y,
                self.layout.q_x as f64 * res,
                self.layout.q_y as f64 * res,
                chunk,
            )
        });
        debug_assert_eq!(t.chunk(), chunk);
        t
    }

    /// The grid.
    pub fn spec(&self) -> &GridSpec {
        &self.spec
    }

    /// The parameters.
    pub fn config(&self) -> &VsaOgmConfig {
        &self.config
    }

    /// The tile layout.
    pub fn layout(&self) -> &TileLayout {
        &self.layout
    }

    /// The axis vectors (half-spectrum phases) of the seed.
    pub fn axes(&self) -> &AxisPair {
        &self.axes
    }

    /// Half-spectrum length `K = D / 2 + 1`.
    pub fn half(&self) -> usize {
        self.rate_x.len()
    }

    /// Memory groups: one per class and tile, `2 T^2`.
    pub fn groups(&self) -> usize {
        2 * self.layout.n_tiles()
    }

    /// Cells per tile, `q_x q_y`.
    pub fn cells_per_tile(&self) -> usize {
        self.layout.q_x * self.layout.q_y
    }

    /// The group of `tile` for a label (1 = occupied: groups `0..T^2`;
    /// 0 = empty: groups `T^2..2 T^2`).
    pub fn group(&self, label: u8, tile: usize) -> usize {
        if label == 1 {
            tile
        } else {
            self.layout.n_tiles() + tile
        }
    }

    /// The validated points of a batch as `(group, x_l, y_l)` (tile-local
    /// metres), occupied points first, each class in input order: the
    /// order in which both mappers add them.
    pub(crate) fn locate_batch(
        &self,
        points: ArrayView2<f64>,
        batch: &ValidatedBatch,
    ) -> Vec<(usize, f64, f64)> {
        let mut out = Vec::with_capacity(batch.occupied.len() + batch.empty.len());
        for (label, indices) in [(1u8, &batch.occupied), (0u8, &batch.empty)] {
            for &i in indices.iter() {
                let (tile, xl, yl) = self
                    .layout
                    .locate(points[[i, 0]], points[[i, 1]])
                    .expect("validated points lie in the world");
                out.push((self.group(label, tile), xl, yl));
            }
        }
        out
    }

    /// Encoding phases of the tile-local cell centres along x, `(q_x, K)`
    /// (see [`cell_encoding_phases`]).
    pub fn cell_phases_x(&self) -> Array2<f64> {
        cell_encoding_phases(
            &self.axes.x,
            self.layout.q_x,
            self.spec.resolution_m(),
            self.config.length_scale_m,
        )
    }

    /// Encoding phases of the tile-local cell centres along y, `(q_y, K)`.
    pub fn cell_phases_y(&self) -> Array2<f64> {
        cell_encoding_phases(
            &self.axes.y,
            self.layout.q_y,
            self.spec.resolution_m(),
            self.config.length_scale_m,
        )
    }

    /// The tile index and encoding phases `(phi^X_k x_l + phi^Y_k y_l) / l`
    /// (length `K`) of a world point, or `None` outside the world.
    pub fn point_phases(&self, x: f64, y: f64) -> Option<(usize, Vec<f64>)> {
        let (tile, xl, yl) = self.layout.locate(x, y)?;
        Some((
            tile,
            self.rate_x
                .iter()
                .zip(&self.rate_y)
                .map(|(a, b)| a * xl + b * yl)
                .collect(),
        ))
    }
}

/// Per-group bookkeeping and cached outputs of one tiled map (state; see
/// the module docs).
#[derive(Debug, Clone)]
pub(crate) struct TileCache {
    /// Whether group `g` has received points (its memory may be non-zero).
    pub filled: Vec<bool>,
    /// Whether group `g`'s cached heatmap is out of date.
    pub stale: Vec<bool>,
    /// Cached tile heatmaps, `(q_x, q_y)` row-major per group.
    pub heat: Vec<f64>,
    pub decoded: Option<Array2<f64>>,
    /// Points dropped outside the world since the last reset.
    pub dropped: u64,
}

/// Largest magnitude a loaded memory value may have: memories are sums of
/// weighted unit phasors, so no run comes near it, and a larger value
/// (3e38) overflows the f32 readout into NaN heatmaps.
pub(crate) const MAX_ABS_MEMORY: f64 = 1e15;

impl TileCache {
    /// Marks the groups of a loaded map as used: flagged in the file, or
    /// holding a non-zero memory whatever the flag (updates skip the
    /// memories of unused groups, which must therefore be zero).
    pub fn restore_filled(&mut self, filled: &[u8], nonzero: impl Fn(usize) -> bool) {
        for (g, &f) in filled.iter().enumerate() {
            let used = f == 1 || nonzero(g);
            self.filled[g] = used;
            self.stale[g] = used;
        }
    }

    pub fn new(plan: &VsaPlan) -> Self {
        let groups = plan.groups();
        TileCache {
            filled: vec![false; groups],
            stale: vec![false; groups],
            heat: vec![0.0; groups * plan.cells_per_tile()],
            decoded: None,
            dropped: 0,
        }
    }

    /// Group `g` received points.
    pub fn touch(&mut self, g: usize) {
        self.filled[g] = true;
        self.stale[g] = true;
        self.decoded = None;
    }

    /// The groups whose heatmaps must be recomputed.
    pub fn stale_groups(&self) -> Vec<usize> {
        (0..self.stale.len()).filter(|&g| self.stale[g]).collect()
    }

    /// Stores group `g`'s recomputed tile heatmap.
    pub fn store(&mut self, g: usize, values: impl IntoIterator<Item = f64>, cells: usize) {
        for (dst, v) in self.heat[g * cells..(g + 1) * cells].iter_mut().zip(values) {
            *dst = v;
        }
        self.stale[g] = false;
    }

    /// Empties the map's bookkeeping (clearing only the heatmaps of
    /// groups that held points: the others are zero).
    pub fn reset(&mut self, cells: usize) {
        for g in 0..self.filled.len() {
            if self.filled[g] {
                self.heat[g * cells..(g + 1) * cells].fill(0.0);
            }
        }
        self.filled.fill(false);
        self.stale.fill(false);
        self.decoded = None;
        self.dropped = 0;
    }

    /// The world heatmaps of both classes from the (fresh) tile heatmaps.
    pub fn heatmaps(&self, plan: &VsaPlan) -> Heatmaps {
        Heatmaps {
            occupied: self.assemble(plan, 0),
            empty: self.assemble(plan, 1),
        }
    }

    /// The world heatmap of `class` from the tile heatmaps, copied tile
    /// row by tile row (cropped at the grid's edge).
    fn assemble(&self, plan: &VsaPlan, class: usize) -> Array2<f64> {
        let (qx, qy) = (plan.layout.q_x, plan.layout.q_y);
        let n_tiles = plan.layout.n_tiles();
        let (nx, ny) = plan.spec.shape();
        let mut out = Array2::zeros((nx, ny));
        let dst = out.as_slice_mut().expect("standard layout");
        for (ix, row) in dst.chunks_exact_mut(ny).enumerate() {
            let tx = ix / qx;
            for (ty, part) in row.chunks_mut(qy).enumerate() {
                let g = class * n_tiles + plan.layout.tile_index(tx, ty);
                let src = g * qx * qy + (ix - tx * qx) * qy;
                part.copy_from_slice(&self.heat[src..src + part.len()]);
            }
        }
        out
    }

    /// The decoded grid of the tile heatmaps (the mapper refreshes stale
    /// groups first), kept until the next change.
    pub fn grid(&mut self, plan: &VsaPlan) -> Array2<f64> {
        if let Some(g) = &self.decoded {
            return g.clone();
        }
        let has_data = self.filled.iter().any(|&f| f);
        let (shape, radii) = (plan.spec.shape(), plan.config.entropy_radius_cells);
        let grid = decode_grid(has_data, shape, radii, || self.heatmaps(plan));
        self.decoded = Some(grid.clone());
        grid
    }
}
