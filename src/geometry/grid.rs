//! World bounds and cell indexing.
//!
//! # Grid convention (used by every mapper, env and wrapper)
//!
//! The world is the half-open rectangle `[x_min, x_max) x [y_min, y_max)` in
//! metres, cut into square cells of side `resolution_m`. There are
//! `nx = ceil((x_max - x_min) / resolution_m)` cells along x and `ny`
//! likewise along y (the last row/column may reach past `x_max`/`y_max`
//! when the extent is not a multiple of the resolution).
//!
//! Grids are arrays indexed `grid[ix, iy]`, shape `(nx, ny)`: the *first*
//! index runs along x from `x_min`, the second along y from `y_min`. Cell
//! `(ix, iy)` covers
//! `[x_min + ix*res, x_min + (ix+1)*res) x [y_min + iy*res, y_min + (iy+1)*res)`
//! and its centre is `(x_min + (ix + 0.5)*res, y_min + (iy + 0.5)*res)`.
//! A point maps to cell `(floor((x - x_min)/res), floor((y - y_min)/res))`.
//! To show a grid as an image with y up, plot `grid.T` with `origin="lower"`.

use crate::error::{require_positive, Error, Result};

/// World bounds and cell size; see the module docs for the convention.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridSpec {
    x_min: f64,
    x_max: f64,
    y_min: f64,
    y_max: f64,
    resolution_m: f64,
    nx: usize,
    ny: usize,
}

/// Number of cells covering `extent` (tolerant to rounding: 10.0 / 0.1 gives
/// 100, not 101).
fn cells_for(extent: f64, res: f64) -> usize {
    let n = extent / res;
    let rounded = n.round();
    if (n - rounded).abs() < 1e-9 * rounded.max(1.0) {
        rounded as usize
    } else {
        n.ceil() as usize
    }
}

impl GridSpec {
    /// A grid over `(x_min, x_max, y_min, y_max)` with square cells of
    /// `resolution_m` metres.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for non-finite bounds, an empty or
    /// inverted extent, a non-positive resolution, or more than 2^26 cells.
    pub fn new(bounds: [f64; 4], resolution_m: f64) -> Result<Self> {
        let [x_min, x_max, y_min, y_max] = bounds;
        if bounds.iter().any(|b| !b.is_finite()) {
            return Err(Error::param(
                "world_bounds",
                format!("must be finite, got {bounds:?}"),
            ));
        }
        if x_max <= x_min || y_max <= y_min {
            return Err(Error::param(
                "world_bounds",
                format!("need x_min < x_max and y_min < y_max, got {bounds:?}"),
            ));
        }
        require_positive("resolution", resolution_m)?;
        let nx = cells_for(x_max - x_min, resolution_m);
        let ny = cells_for(y_max - y_min, resolution_m);
        if nx.saturating_mul(ny) > 1 << 26 {
            return Err(Error::param(
                "resolution",
                format!("{nx} x {ny} cells is too many; use a coarser resolution"),
            ));
        }
        Ok(GridSpec {
            x_min,
            x_max,
            y_min,
            y_max,
            resolution_m,
            nx,
            ny,
        })
    }

    /// `(x_min, x_max, y_min, y_max)` in metres.
    pub fn bounds(&self) -> [f64; 4] {
        [self.x_min, self.x_max, self.y_min, self.y_max]
    }
    /// Cell side in metres.
    pub fn resolution_m(&self) -> f64 {
        self.resolution_m
    }
    /// Cells along x.
    pub fn nx(&self) -> usize {
        self.nx
    }
    /// Cells along y.
    pub fn ny(&self) -> usize {
        self.ny
    }
    /// `(nx, ny)`, the shape of every grid over this world.
    pub fn shape(&self) -> (usize, usize) {
        (self.nx, self.ny)
    }
    /// Whether `(x, y)` lies in the half-open world rectangle.
    pub fn contains(&self, x: f64, y: f64) -> bool {
        x >= self.x_min && x < self.x_max && y >= self.y_min && y < self.y_max
    }
    /// The cell holding `(x, y)`, or `None` outside the world.
    pub fn cell_of(&self, x: f64, y: f64) -> Option<(usize, usize)> {
        if !self.contains(x, y) {
            return None;
        }
        let ix = (((x - self.x_min) / self.resolution_m).floor() as usize).min(self.nx - 1);
        let iy = (((y - self.y_min) / self.resolution_m).floor() as usize).min(self.ny - 1);
        Some((ix, iy))
    }
    /// Centre of cell `(ix, iy)` in metres.
    pub fn cell_centre(&self, ix: usize, iy: usize) -> (f64, f64) {
        (
            self.x_min + (ix as f64 + 0.5) * self.resolution_m,
            self.y_min + (iy as f64 + 0.5) * self.resolution_m,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cell_counts_are_rounding_tolerant_and_round_up() {
        let g = GridSpec::new([0.0, 10.0, -2.0, 2.0], 0.1).unwrap();
        assert_eq!(g.shape(), (100, 40));
        let g = GridSpec::new([0.0, 10.5, 0.0, 3.0], 1.0).unwrap();
        assert_eq!(g.shape(), (11, 3));
    }

    #[test]
    fn indexing_follows_the_documented_convention() {
        let g = GridSpec::new([-5.0, 5.0, 0.0, 4.0], 1.0).unwrap();
        assert_eq!(g.cell_of(-5.0, 0.0), Some((0, 0)));
        assert_eq!(g.cell_of(-4.01, 3.99), Some((0, 3)));
        assert_eq!(g.cell_of(0.5, 1.0), Some((5, 1)));
        assert_eq!(g.cell_of(5.0, 1.0), None);
        assert_eq!(g.cell_of(0.0, -0.001), None);
        assert_eq!(g.cell_centre(5, 1), (0.5, 1.5));
    }

    #[test]
    fn bad_bounds_and_resolutions_are_rejected() {
        assert!(GridSpec::new([0.0, 0.0, 0.0, 1.0], 1.0).is_err());
        assert!(GridSpec::new([0.0, 1.0, 2.0, 1.0], 1.0).is_err());
        assert!(GridSpec::new([0.0, f64::NAN, 0.0, 1.0], 1.0).is_err());
        assert!(GridSpec::new([0.0, 1.0, 0.0, 1.0], 0.0).is_err());
        assert!(GridSpec::new([0.0, 1.0, 0.0, 1.0], -1.0).is_err());
        assert!(GridSpec::new([0.0, 1e6, 0.0, 1e6], 0.01).is_err());
    }
}
