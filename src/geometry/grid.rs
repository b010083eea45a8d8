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

/// The most cells a grid may have (`nx * ny`), so that one grid of `f64`
/// is at most 512 MiB.
pub const MAX_CELLS: usize = 1 << 26;

/// The least number of representable `f64` steps a cell must span at the
/// largest world coordinate (|x| or |y|). With fewer, coordinates near the
/// bounds are rounded by a sizeable fraction of a cell and points are filed
/// into the wrong cells (at 1e17 m adjacent floats are 16 m apart).
pub const MIN_FLOAT_STEPS_PER_CELL: f64 = 1024.0;

/// Number of cells covering `extent` (tolerant to rounding: 10.0 / 0.1 gives
/// 100, not 101; never 0 for a positive extent), or `None` above
/// [`MAX_CELLS`] (checked in floating point, before any cast).
fn cells_for(extent: f64, res: f64) -> Option<usize> {
    let n = extent / res;
    if n.is_nan() || n > MAX_CELLS as f64 {
        return None;
    }
    let rounded = n.round();
    let cells = if (n - rounded).abs() < 1e-9 * rounded.max(1.0) {
        rounded
    } else {
        n.ceil()
    };
    Some((cells as usize).max(1))
}

/// Distance from `|v|` to the next larger `f64` (the float spacing there).
fn float_step(v: f64) -> f64 {
    let a = v.abs();
    f64::from_bits(a.to_bits() + 1) - a
}

impl GridSpec {
    /// A grid over `(x_min, x_max, y_min, y_max)` with square cells of
    /// `resolution_m` metres.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for non-finite bounds, an empty or
    /// inverted extent, a non-positive resolution, more than [`MAX_CELLS`]
    /// cells, or a resolution below [`MIN_FLOAT_STEPS_PER_CELL`] float
    /// steps at the largest coordinate.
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
        let largest = bounds.iter().fold(0.0f64, |m, b| m.max(b.abs()));
        let step = float_step(largest);
        if resolution_m < MIN_FLOAT_STEPS_PER_CELL * step {
            return Err(Error::param(
                "resolution",
                format!(
                    "{resolution_m} m is too fine for coordinates up to {largest} m, where \
                     floats are {step} m apart; shift the world towards the origin or use \
                     cells of at least {} m",
                    MIN_FLOAT_STEPS_PER_CELL * step
                ),
            ));
        }
        let too_many = || {
            Error::param(
                "resolution",
                format!(
                    "{} x {} m at {resolution_m} m gives more than {MAX_CELLS} cells; \
                     use a coarser resolution",
                    x_max - x_min,
                    y_max - y_min
                ),
            )
        };
        let extent_x = x_max - x_min;
        let extent_y = y_max - y_min;
        if !(extent_x.is_finite() && extent_y.is_finite()) {
            return Err(Error::param(
                "world_bounds",
                format!("the extent overflows, got {bounds:?}"),
            ));
        }
        let nx = cells_for(extent_x, resolution_m).ok_or_else(too_many)?;
        let ny = cells_for(extent_y, resolution_m).ok_or_else(too_many)?;
        if nx.checked_mul(ny).is_none_or(|n| n > MAX_CELLS) {
            return Err(too_many());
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
        // The quotients are >= 0 here, so truncation is the floor (and
        // avoids a libm call on the baseline target).
        let ix = (((x - self.x_min) / self.resolution_m) as usize).min(self.nx - 1);
        let iy = (((y - self.y_min) / self.resolution_m) as usize).min(self.ny - 1);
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
    fn an_axis_above_the_cap_is_refused_before_the_cast() {
        // `as usize` would saturate 1e30 to usize::MAX; the count is
        // refused in floating point first.
        assert_eq!(cells_for(1e30, 1.0), None);
        assert_eq!(cells_for(MAX_CELLS as f64 + 1.0, 1.0), None);
        assert_eq!(cells_for(MAX_CELLS as f64, 1.0), Some(MAX_CELLS));
    }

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

    #[test]
    fn a_tiny_axis_counts_one_cell_so_the_cap_holds() {
        // 1e12 x 1e-10 m at 1 m: the y axis is 1e-10 cells, which rounds to
        // 0 and would let 1e12 x 0 cells pass the cap.
        let e = GridSpec::new([0.0, 1e12, 0.0, 1e-10], 1.0).unwrap_err();
        assert!(e.to_string().contains("more than"), "{e}");
        let g = GridSpec::new([0.0, 4.0, 0.0, 1e-10], 1.0).unwrap();
        assert_eq!(g.shape(), (4, 1));
        assert!(GridSpec::new([-1e300, 1e300, 0.0, 1.0], 1.0).is_err());
    }

    #[test]
    fn a_resolution_below_the_float_spacing_is_rejected() {
        let e = GridSpec::new([1e17, 1e17 + 64.0, 0.0, 8.0], 1.0).unwrap_err();
        assert!(e.to_string().contains("too fine"), "{e}");
        assert!(GridSpec::new([1e6, 1e6 + 1.0, 0.0, 1.0], 0.001).is_ok());
    }

    #[test]
    fn an_extent_beyond_the_f64_range_is_named() {
        // Finite bounds whose difference is infinite: the error names the
        // overflow, not a cell count.
        let e = GridSpec::new([-1e308, 1e308, 0.0, 1.0], 1e300).unwrap_err();
        assert!(e.to_string().contains("extent overflows"), "{e}");
    }

    mod properties {
        use super::*;
        use proptest::prelude::*;

        /// Bounds spanning many magnitudes, offsets included.
        fn coord() -> impl Strategy<Value = f64> {
            prop_oneof![
                -1e3..1e3f64,
                (-20i32..20, -1.0..1.0f64).prop_map(|(e, m)| m * 10f64.powi(e * 15)),
                Just(0.0),
            ]
        }

        fn positive() -> impl Strategy<Value = f64> {
            (-40i32..40, 1.0..10.0f64).prop_map(|(e, m)| m * 10f64.powi(e))
        }

        proptest! {
            #![proptest_config(ProptestConfig::with_cases(4096))]

            /// A grid is refused or has 1..=MAX_CELLS cells, and every cell
            /// centre inside the world maps back to its own cell.
            #[test]
            fn accepted_grids_are_small_and_index_consistently(
                x0 in coord(), dx in positive(), y0 in coord(), dy in positive(),
                res in positive(), fx in 0.0..1.0f64, fy in 0.0..1.0f64,
            ) {
                let Ok(g) = GridSpec::new([x0, x0 + dx, y0, y0 + dy], res) else {
                    return Ok(());
                };
                let (nx, ny) = g.shape();
                prop_assert!(nx >= 1 && ny >= 1 && nx * ny <= MAX_CELLS);
                let ix = ((fx * nx as f64) as usize).min(nx - 1);
                let iy = ((fy * ny as f64) as usize).min(ny - 1);
                let (cx, cy) = g.cell_centre(ix, iy);
                if g.contains(cx, cy) {
                    prop_assert_eq!(g.cell_of(cx, cy), Some((ix, iy)));
                }
            }
        }
    }
}
