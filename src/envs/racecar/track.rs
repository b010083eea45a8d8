//! Race tracks: the drivable area, the wall-distance field and the progress
//! (distance-along-track) field.
//!
//! # Grid convention
//!
//! A track is a raster of square cells of side `resolution_m`. Cell
//! `(ix, iy)` covers `[ox + ix*res, ox + (ix+1)*res) x [oy + iy*res, oy + (iy+1)*res)`,
//! `ix` along world x, `iy` along world y (the ROS map convention with the
//! image rows flipped, so that `iy` grows with y). Everything outside the
//! drivable area is wall: the raster is cropped to the drivable area plus a
//! margin of wall cells, so a ray or a car always meets a wall before the
//! raster ends.
//!
//! # Fields
//!
//! * `clearance`: the exact Euclidean distance transform (Felzenszwalb and
//!   Huttenlocher) from each cell centre to the nearest wall-cell centre, in
//!   cells. It drives the LiDAR's sphere tracing and the obstacle reward.
//! * `progress`: a shortest-path distance (metres) from the start line over
//!   the 8-connected drivable cells, steps of `res` and `sqrt(2) res`
//!   (Dijkstra; a breadth-first search with diagonal steps weighted by their
//!   length). The start line is the band of drivable cells within
//!   `0.75 res` of the line through the start pose perpendicular to its
//!   heading (thick enough that no 8-connected step can cross it); the search
//!   leaves it only forwards, so the field grows from 0 just ahead of the line
//!   to the lap length just behind it and is continuous everywhere else.

use crate::error::{Error, Result};
use crate::geometry::Pose;
use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// Wall cells kept around the drivable area when cropping.
const CROP_MARGIN_CELLS: usize = 2;
/// Half-width of the start-line band in cells (>= 1/sqrt(2), see module docs).
const START_LINE_HALF_WIDTH_CELLS: f64 = 0.75;

/// A race track on a raster; see the module docs for conventions.
#[derive(Debug, Clone)]
pub struct Track {
    name: String,
    width: usize,
    height: usize,
    resolution_m: f64,
    origin_m: [f64; 2],
    /// 1 = wall, 0 = drivable; index `iy * width + ix`.
    wall: Vec<u8>,
    /// Distance from each cell centre to the nearest wall-cell centre (cells).
    clearance_cells: Vec<f32>,
    /// The same in quarter cells, rounded down and capped at 255 (0 = wall):
    /// a compact copy for the LiDAR march, which is latency-bound on loads.
    clearance_quarters: Vec<u8>,
    /// Distance along the track from the start line (m); NaN on walls.
    progress_m: Vec<f32>,
    lap_length_m: f64,
    start: Pose,
    drivable_bounds_m: [f64; 4],
    drivable_area_m2: f64,
}

impl Track {
    /// A track from a drivable mask (`true` = free), row-major with
    /// `mask[iy * width + ix]`, `iy` growing with world y.
    ///
    /// Only the 8-connected free component containing the start position is
    /// drivable; everything else becomes wall.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a non-positive resolution, a mask of
    /// the wrong size, a start outside the raster or on a non-free cell, or a
    /// drivable area that is not a closed loop through the start line.
    pub fn from_mask(
        name: &str,
        mask: &[bool],
        width: usize,
        height: usize,
        resolution_m: f64,
        origin_m: [f64; 2],
        start: Pose,
    ) -> Result<Track> {
        crate::error::require_positive("resolution_m", resolution_m)?;
        if width == 0 || height == 0 || mask.len() != width * height {
            return Err(Error::Shape(format!(
                "track mask has {} cells, expected {width} x {height}",
                mask.len()
            )));
        }
        if !(start.x_m.is_finite() && start.y_m.is_finite() && start.yaw_rad.is_finite()) {
            return Err(Error::param("start_pose", "must be finite"));
        }
        let sx = ((start.x_m - origin_m[0]) / resolution_m).floor();
        let sy = ((start.y_m - origin_m[1]) / resolution_m).floor();
        if sx < 0.0 || sy < 0.0 || sx >= width as f64 || sy >= height as f64 {
            return Err(Error::param(
                "start_pose",
                format!(
                    "({}, {}) lies outside the map [{}, {}] x [{}, {}]",
                    start.x_m,
                    start.y_m,
                    origin_m[0],
                    origin_m[0] + width as f64 * resolution_m,
                    origin_m[1],
                    origin_m[1] + height as f64 * resolution_m
                ),
            ));
        }
        let (sx, sy) = (sx as usize, sy as usize);
        if !mask[sy * width + sx] {
            return Err(Error::param(
                "start_pose",
                format!(
                    "({}, {}) is not on a free cell of the map",
                    start.x_m, start.y_m
                ),
            ));
        }
        let component = flood_fill_8(mask, width, height, sx, sy);
        // Bounding box of the component, then crop with a wall margin.
        let (mut x0, mut x1, mut y0, mut y1) = (usize::MAX, 0, usize::MAX, 0);
        let mut n_free = 0usize;
        for iy in 0..height {
            for ix in 0..width {
                if component[iy * width + ix] {
                    x0 = x0.min(ix);
                    x1 = x1.max(ix);
                    y0 = y0.min(iy);
                    y1 = y1.max(iy);
                    n_free += 1;
                }
            }
        }
        let m = CROP_MARGIN_CELLS;
        let cw = x1 - x0 + 1 + 2 * m;
        let ch = y1 - y0 + 1 + 2 * m;
        let mut wall = vec![1u8; cw * ch];
        for iy in y0..=y1 {
            for ix in x0..=x1 {
                if component[iy * width + ix] {
                    wall[(iy - y0 + m) * cw + (ix - x0 + m)] = 0;
                }
            }
        }
        let origin = [
            origin_m[0] + (x0 as f64 - m as f64) * resolution_m,
            origin_m[1] + (y0 as f64 - m as f64) * resolution_m,
        ];
        let drivable_bounds_m = [
            origin_m[0] + x0 as f64 * resolution_m,
            origin_m[0] + (x1 + 1) as f64 * resolution_m,
            origin_m[1] + y0 as f64 * resolution_m,
            origin_m[1] + (y1 + 1) as f64 * resolution_m,
        ];
        let clearance_cells = distance_transform(&wall, cw, ch);
        let clearance_quarters = clearance_cells
            .iter()
            .map(|&c| (c * 4.0).floor().min(255.0) as u8)
            .collect();
        let mut track = Track {
            name: name.to_string(),
            width: cw,
            height: ch,
            resolution_m,
            origin_m: origin,
            wall,
            clearance_cells,
            clearance_quarters,
            progress_m: Vec::new(),
            lap_length_m: 0.0,
            start,
            drivable_bounds_m,
            drivable_area_m2: n_free as f64 * resolution_m * resolution_m,
        };
        let (progress, lap) = track.progress_field()?;
        track.progress_m = progress;
        track.lap_length_m = lap;
        Ok(track)
    }

    /// A fingerprint of what a lap is driven on: raster size, cell size,
    /// origin, start pose and walls (FNV-1a). A track loaded again from an
    /// edited file has another one (a pickled env checks it).
    pub fn fingerprint(&self) -> u64 {
        let mut bytes = Vec::with_capacity(64 + self.wall.len());
        for v in [self.width as u64, self.height as u64] {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        let s = self.start;
        for v in [
            self.resolution_m,
            self.origin_m[0],
            self.origin_m[1],
            s.x_m,
            s.y_m,
            s.yaw_rad,
        ] {
            bytes.extend_from_slice(&v.to_bits().to_le_bytes());
        }
        bytes.extend_from_slice(&self.wall);
        crate::persist::fnv1a64(&bytes)
    }

    /// Track name (file stem or `procedural-<seed>`).
    pub fn name(&self) -> &str {
        &self.name
    }
    /// Raster width (cells along x) after cropping.
    pub fn width(&self) -> usize {
        self.width
    }
    /// Raster height (cells along y) after cropping.
    pub fn height(&self) -> usize {
        self.height
    }
    /// Cell side (m).
    pub fn resolution_m(&self) -> f64 {
        self.resolution_m
    }
    /// World position of the raster's lower-left corner (m).
    pub fn origin_m(&self) -> [f64; 2] {
        self.origin_m
    }
    /// Start pose (the centre of mass of the car at reset, "grid" mode).
    pub fn start(&self) -> Pose {
        self.start
    }
    /// Length of one lap along the progress field (m).
    pub fn lap_length_m(&self) -> f64 {
        self.lap_length_m
    }
    /// `(x_min, x_max, y_min, y_max)` of the drivable area (m).
    pub fn drivable_bounds_m(&self) -> [f64; 4] {
        self.drivable_bounds_m
    }
    /// Drivable area (m^2).
    pub fn drivable_area_m2(&self) -> f64 {
        self.drivable_area_m2
    }
    /// Wall raster (1 = wall), `iy * width + ix`.
    pub fn wall_cells(&self) -> &[u8] {
        &self.wall
    }
    /// Distance-transform raster in quarter cells (floor, capped at 255;
    /// 0 exactly on walls), `iy * width + ix`.
    pub fn clearance_quarter_cells(&self) -> &[u8] {
        &self.clearance_quarters
    }
    /// Distance-transform raster in cells, `iy * width + ix`.
    pub fn clearance_cells(&self) -> &[f32] {
        &self.clearance_cells
    }

    /// The cell holding world point `(x, y)`, or `None` off the raster.
    #[inline]
    pub fn cell_of(&self, x_m: f64, y_m: f64) -> Option<(usize, usize)> {
        let fx = (x_m - self.origin_m[0]) / self.resolution_m;
        let fy = (y_m - self.origin_m[1]) / self.resolution_m;
        if fx >= 0.0 && fy >= 0.0 && fx < self.width as f64 && fy < self.height as f64 {
            Some((fx as usize, fy as usize))
        } else {
            None
        }
    }

    /// Centre of cell `(ix, iy)` in world metres.
    pub fn cell_centre(&self, ix: usize, iy: usize) -> (f64, f64) {
        (
            self.origin_m[0] + (ix as f64 + 0.5) * self.resolution_m,
            self.origin_m[1] + (iy as f64 + 0.5) * self.resolution_m,
        )
    }

    /// Whether world point `(x, y)` is drivable (off the raster is wall).
    #[inline]
    pub fn is_drivable(&self, x_m: f64, y_m: f64) -> bool {
        match self.cell_of(x_m, y_m) {
            Some((ix, iy)) => self.wall[iy * self.width + ix] == 0,
            None => false,
        }
    }

    /// Distance from `(x, y)` to the nearest wall (m): the distance
    /// transform at the cell, less half a cell (centre to wall surface);
    /// 0 on or off walls.
    pub fn clearance_m(&self, x_m: f64, y_m: f64) -> f64 {
        match self.cell_of(x_m, y_m) {
            Some((ix, iy)) => {
                let c = self.clearance_cells[iy * self.width + ix] as f64;
                ((c - 0.5) * self.resolution_m).max(0.0)
            }
            None => 0.0,
        }
    }

    /// Distance along the track from the start line at `(x, y)` (m), in
    /// `[0, lap_length)`; `None` on walls.
    pub fn progress_at_m(&self, x_m: f64, y_m: f64) -> Option<f64> {
        let (ix, iy) = self.cell_of(x_m, y_m)?;
        let p = self.progress_m[iy * self.width + ix];
        if p.is_nan() {
            None
        } else {
            Some(p as f64)
        }
    }

    /// Progress raster (m, NaN on walls), `iy * width + ix`.
    pub fn progress_cells_m(&self) -> &[f32] {
        &self.progress_m
    }

    /// Dijkstra from the start-line band, leaving it forwards only.
    fn progress_field(&self) -> Result<(Vec<f32>, f64)> {
        let (w, h) = (self.width, self.height);
        let res = self.resolution_m;
        let (hx, hy) = (self.start.yaw_rad.cos(), self.start.yaw_rad.sin());
        let along = |ix: usize, iy: usize| {
            let (cx, cy) = self.cell_centre(ix, iy);
            (cx - self.start.x_m) * hx + (cy - self.start.y_m) * hy
        };
        let (sx, sy) = self
            .cell_of(self.start.x_m, self.start.y_m)
            .ok_or_else(|| Error::param("start_pose", "outside the track raster"))?;
        // The start-line band: drivable cells near the perpendicular line,
        // connected to the start cell within the band.
        let band = |ix: usize, iy: usize| {
            self.wall[iy * w + ix] == 0 && along(ix, iy).abs() <= START_LINE_HALF_WIDTH_CELLS * res
        };
        let mut on_line = vec![false; w * h];
        let mut stack = vec![(sx, sy)];
        on_line[sy * w + sx] = true;
        while let Some((ix, iy)) = stack.pop() {
            for (nx, ny) in neighbours8(ix, iy, w, h) {
                if !on_line[ny * w + nx] && band(nx, ny) {
                    on_line[ny * w + nx] = true;
                    stack.push((nx, ny));
                }
            }
        }
        let mut dist = vec![f32::NAN; w * h];
        let mut best = vec![f64::INFINITY; w * h];
        let mut heap = BinaryHeap::new();
        for (i, &l) in on_line.iter().enumerate() {
            if l {
                best[i] = 0.0;
                heap.push(QueueItem { d: 0.0, i });
            }
        }
        let mut lap = 0.0f64;
        while let Some(QueueItem { d, i }) = heap.pop() {
            if d > best[i] {
                continue;
            }
            dist[i] = d as f32;
            let (ix, iy) = (i % w, i / w);
            for (nx, ny) in neighbours8(ix, iy, w, h) {
                let j = ny * w + nx;
                if self.wall[j] != 0 {
                    continue;
                }
                let step = if nx != ix && ny != iy {
                    res * std::f64::consts::SQRT_2
                } else {
                    res
                };
                if on_line[j] {
                    // Arriving back at the line from behind closes the lap.
                    if !on_line[i] && along(ix, iy) < 0.0 {
                        lap = lap.max(d + step);
                    }
                    continue;
                }
                if on_line[i] && along(nx, ny) <= 0.0 {
                    continue; // leave the line forwards only
                }
                let nd = d + step;
                if nd < best[j] {
                    best[j] = nd;
                    heap.push(QueueItem { d: nd, i: j });
                }
            }
        }
        if lap <= 0.0 {
            return Err(Error::param(
                "track",
                "the drivable area is not a closed loop through the start line \
                 (the search from the line forwards never returned to it from behind)",
            ));
        }
        Ok((dist, lap))
    }
}

#[derive(PartialEq)]
struct QueueItem {
    d: f64,
    i: usize,
}
impl Eq for QueueItem {}
impl Ord for QueueItem {
    fn cmp(&self, other: &Self) -> Ordering {
        // Min-heap on distance, ties by index for determinism.
        other
            .d
            .partial_cmp(&self.d)
            .unwrap_or(Ordering::Equal)
            .then_with(|| other.i.cmp(&self.i))
    }
}
impl PartialOrd for QueueItem {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

fn neighbours8(ix: usize, iy: usize, w: usize, h: usize) -> impl Iterator<Item = (usize, usize)> {
    const D: [(isize, isize); 8] = [
        (1, 0),
        (-1, 0),
        (0, 1),
        (0, -1),
        (1, 1),
        (1, -1),
        (-1, 1),
        (-1, -1),
    ];
    D.iter().filter_map(move |&(dx, dy)| {
        let nx = ix as isize + dx;
        let ny = iy as isize + dy;
        (nx >= 0 && ny >= 0 && (nx as usize) < w && (ny as usize) < h)
            .then_some((nx as usize, ny as usize))
    })
}

/// The 8-connected component of `mask` containing `(sx, sy)`.
fn flood_fill_8(mask: &[bool], w: usize, h: usize, sx: usize, sy: usize) -> Vec<bool> {
    let mut out = vec![false; w * h];
    let mut stack = vec![(sx, sy)];
    out[sy * w + sx] = true;
    while let Some((ix, iy)) = stack.pop() {
        for (nx, ny) in neighbours8(ix, iy, w, h) {
            let j = ny * w + nx;
            if mask[j] && !out[j] {
                out[j] = true;
                stack.push((nx, ny));
            }
        }
    }
    out
}

/// Exact Euclidean distance transform: for each cell, the distance (cells)
/// from its centre to the nearest cell with `wall != 0` (0 on walls).
/// Felzenszwalb-Huttenlocher lower envelope of parabolas, columns then rows.
pub(crate) fn distance_transform(wall: &[u8], w: usize, h: usize) -> Vec<f32> {
    const INF: f64 = 1e20;
    let mut g = vec![0f64; w * h];
    let mut f = vec![0f64; w.max(h)];
    let mut out = vec![0f64; w.max(h)];
    let mut v = vec![0usize; w.max(h)];
    let mut z = vec![0f64; w.max(h) + 1];
    // Columns (along y).
    for ix in 0..w {
        for iy in 0..h {
            f[iy] = if wall[iy * w + ix] != 0 { 0.0 } else { INF };
        }
        dt_1d(&f[..h], &mut out[..h], &mut v, &mut z);
        for iy in 0..h {
            g[iy * w + ix] = out[iy];
        }
    }
    // Rows (along x).
    let mut res = vec![0f32; w * h];
    for iy in 0..h {
        f[..w].copy_from_slice(&g[iy * w..(iy + 1) * w]);
        dt_1d(&f[..w], &mut out[..w], &mut v, &mut z);
        for ix in 0..w {
            res[iy * w + ix] = out[ix].sqrt() as f32;
        }
    }
    res
}

/// 1-D squared distance transform of sampled function `f`.
fn dt_1d(f: &[f64], d: &mut [f64], v: &mut [usize], z: &mut [f64]) {
    let n = f.len();
    let mut k = 0usize;
    v[0] = 0;
    z[0] = f64::NEG_INFINITY;
    z[1] = f64::INFINITY;
    for q in 1..n {
        loop {
            let p = v[k];
            let s = ((f[q] + (q * q) as f64) - (f[p] + (p * p) as f64)) / (2.0 * (q - p) as f64);
            if s <= z[k] && k > 0 {
                k -= 1;
            } else if s <= z[k] {
                // k == 0 and z[0] = -inf: cannot happen, kept for clarity.
                break;
            } else {
                k += 1;
                v[k] = q;
                z[k] = s;
                z[k + 1] = f64::INFINITY;
                break;
            }
        }
    }
    k = 0;
    for (q, dq) in d.iter_mut().enumerate().take(n) {
        while z[k + 1] < q as f64 {
            k += 1;
        }
        let p = v[k];
        let dx = q as f64 - p as f64;
        *dq = dx * dx + f[p];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A rectangular ring corridor: outer 40 x 30 cells, inner wall block.
    fn ring() -> Track {
        let (w, h) = (40, 30);
        let mut mask = vec![false; w * h];
        for iy in 1..h - 1 {
            for ix in 1..w - 1 {
                let inner = (8..w - 8).contains(&ix) && (8..h - 8).contains(&iy);
                mask[iy * w + ix] = !inner;
            }
        }
        // Start on the bottom straight, facing +x; cells are 0.1 m.
        Track::from_mask(
            "ring",
            &mask,
            w,
            h,
            0.1,
            [0.0, 0.0],
            Pose::new(2.0, 0.45, 0.0),
        )
        .unwrap()
    }

    #[test]
    fn distance_transform_matches_brute_force() {
        let (w, h) = (13, 9);
        let mut wall = vec![0u8; w * h];
        for &(x, y) in &[(0, 0), (5, 4), (12, 8), (7, 1)] {
            wall[y * w + x] = 1;
        }
        let d = distance_transform(&wall, w, h);
        for iy in 0..h {
            for ix in 0..w {
                let mut best = f64::INFINITY;
                for jy in 0..h {
                    for jx in 0..w {
                        if wall[jy * w + jx] != 0 {
                            let dx = ix as f64 - jx as f64;
                            let dy = iy as f64 - jy as f64;
                            best = best.min((dx * dx + dy * dy).sqrt());
                        }
                    }
                }
                assert!((d[iy * w + ix] as f64 - best).abs() < 1e-5, "({ix},{iy})");
            }
        }
    }

    #[test]
    fn progress_grows_forwards_and_wraps_behind_the_line() {
        let t = ring();
        let p_ahead = t.progress_at_m(2.5, 0.45).unwrap();
        let p_behind = t.progress_at_m(1.5, 0.45).unwrap();
        assert!(p_ahead < 0.6, "{p_ahead}");
        assert!(p_behind > t.lap_length_m() - 0.7, "{p_behind}");
        // Lap of the ring's centre line is about 2 * (3.2 + 2.2) m; the
        // shortest path hugs the inner wall, so it is shorter.
        assert!(t.lap_length_m() > 7.0 && t.lap_length_m() < 11.0);
        assert!(t.progress_at_m(-1.0, 0.0).is_none());
    }

    #[test]
    fn rejects_open_corridors_and_bad_starts() {
        let (w, h) = (30, 10);
        let mut mask = vec![false; w * h];
        for iy in 2..8 {
            for ix in 1..w - 1 {
                mask[iy * w + ix] = true;
            }
        }
        let r = Track::from_mask(
            "bar",
            &mask,
            w,
            h,
            0.1,
            [0.0, 0.0],
            Pose::new(1.5, 0.5, 0.0),
        );
        assert!(matches!(r, Err(Error::InvalidParameter { .. })));
        let r = Track::from_mask(
            "bar",
            &mask,
            w,
            h,
            0.1,
            [0.0, 0.0],
            Pose::new(1.5, 0.05, 0.0),
        );
        assert!(matches!(r, Err(Error::InvalidParameter { .. })));
        let r = Track::from_mask("bar", &mask[1..], w, h, 0.1, [0.0, 0.0], Pose::default());
        assert!(matches!(r, Err(Error::Shape(_))));
    }
}
