//! Synthetic scenes with known ground truth: axis-aligned boxes (walls are
//! thin boxes) with exact ray casting. Used by the tests, the demo and the
//! fidelity study, so that every mapper is judged on the same scans.

use crate::error::Result;
use crate::geometry::{full_circle_angles, scan_to_points, AngleConvention, GridSpec, Pose, Scan};
use crate::rng::Rng;
use ndarray::Array2;

/// How far past the surface a simulated beam ends (m).
pub const HIT_DEPTH_M: f64 = 1e-6;

/// An axis-aligned solid rectangle `[x0, x1] x [y0, y1]` (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rect {
    /// Left edge.
    pub x0: f64,
    /// Bottom edge.
    pub y0: f64,
    /// Right edge.
    pub x1: f64,
    /// Top edge.
    pub y1: f64,
}

impl Rect {
    /// Rectangle from corners.
    pub fn new(x0: f64, y0: f64, x1: f64, y1: f64) -> Self {
        Rect { x0, y0, x1, y1 }
    }
    fn contains(&self, x: f64, y: f64) -> bool {
        x >= self.x0 && x <= self.x1 && y >= self.y0 && y <= self.y1
    }
    /// Distance along the unit direction `(dx, dy)` from `(ox, oy)` to the
    /// rectangle (slab method); 0 if the origin is inside.
    fn ray_distance(&self, ox: f64, oy: f64, dx: f64, dy: f64) -> Option<f64> {
        let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
        for (o, d, lo, hi) in [(ox, dx, self.x0, self.x1), (oy, dy, self.y0, self.y1)] {
            if d.abs() < 1e-15 {
                if o < lo || o > hi {
                    return None;
                }
            } else {
                let (a, b) = ((lo - o) / d, (hi - o) / d);
                t0 = t0.max(a.min(b));
                t1 = t1.min(a.max(b));
            }
        }
        (t1 >= t0.max(0.0)).then_some(t0.max(0.0))
    }
}

/// A LiDAR reading as a sensor reports it, before [`scan_to_points`].
#[derive(Debug, Clone, PartialEq)]
pub struct LidarReading {
    /// Sensor pose in the world frame.
    pub pose: Pose,
    /// Range per ray (m); `max_range_m` where nothing was hit.
    pub ranges: Vec<f64>,
    /// Ray angles in the sensor frame (rad, counter-clockwise from forward).
    pub angles: Vec<f64>,
    /// Sensor range (m).
    pub max_range_m: f64,
    /// Free points interpolated per ray (M).
    pub interpolation: usize,
}

impl LidarReading {
    /// The labelled world-frame scan of this reading.
    pub fn to_scan(&self) -> Result<Scan> {
        scan_to_points(
            &self.ranges,
            &self.angles,
            self.max_range_m,
            self.interpolation,
            self.pose,
            AngleConvention::Standard,
        )
    }
}

/// A scene of solid rectangles inside world bounds.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// World bounds `(x_min, x_max, y_min, y_max)` in metres.
    pub bounds: [f64; 4],
    /// The obstacles.
    pub obstacles: Vec<Rect>,
}

impl Scene {
    /// The standard scene: a 40 m x 40 m room (1 m thick outer walls), an
    /// inner wall with a doorway and five boxes, all on whole metres so that
    /// the 1 m ground truth is exact.
    pub fn standard() -> Self {
        let w = 40.0;
        let obstacles = vec![
            Rect::new(0.0, 0.0, w, 1.0),
            Rect::new(0.0, w - 1.0, w, w),
            Rect::new(0.0, 0.0, 1.0, w),
            Rect::new(w - 1.0, 0.0, w, w),
            // inner wall with a doorway between y = 18 and 23
            Rect::new(20.0, 1.0, 21.0, 18.0),
            Rect::new(20.0, 23.0, 21.0, 30.0),
            Rect::new(6.0, 6.0, 10.0, 9.0),
            Rect::new(12.0, 25.0, 15.0, 33.0),
            Rect::new(27.0, 8.0, 33.0, 11.0),
            Rect::new(28.0, 26.0, 31.0, 29.0),
            Rect::new(5.0, 30.0, 7.0, 32.0),
        ];
        Scene {
            bounds: [0.0, w, 0.0, w],
            obstacles,
        }
    }

    /// The poses of the standard drive: a loop through both rooms.
    pub fn standard_drive() -> Vec<Pose> {
        let waypoints = [
            (4.0, 4.0),
            (15.0, 4.0),
            (16.0, 15.0),
            (10.0, 20.0),
            (4.0, 26.0),
            (9.0, 36.0),
            (18.0, 36.0),
            (22.0, 20.5),
            (25.0, 33.0),
            (36.0, 35.0),
            (35.0, 20.0),
            (25.0, 16.0),
            (25.0, 4.0),
            (36.0, 4.0),
        ];
        waypoints
            .iter()
            .enumerate()
            .map(|(i, &(x, y))| {
                let (nx, ny) = waypoints[(i + 1) % waypoints.len()];
                Pose::new(x, y, (ny - y).atan2(nx - x))
            })
            .collect()
    }

    /// Whether `(x, y)` is inside an obstacle.
    pub fn is_occupied(&self, x: f64, y: f64) -> bool {
        self.obstacles.iter().any(|r| r.contains(x, y))
    }

    /// Exact range along `angle_rad` (world frame) from `(x, y)`, capped at
    /// `max_range_m`.
    pub fn cast(&self, x: f64, y: f64, angle_rad: f64, max_range_m: f64) -> f64 {
        let (dy, dx) = angle_rad.sin_cos();
        self.obstacles
            .iter()
            .filter_map(|r| r.ray_distance(x, y, dx, dy))
            .fold(max_range_m, f64::min)
    }

    /// A simulated LiDAR scan: `n_rays` over 360 degrees from `pose`, range
    /// noise uniform within `+-noise_frac` of the true range (0 for none).
    pub fn simulate_scan(
        &self,
        pose: Pose,
        n_rays: usize,
        max_range_m: f64,
        interpolation: usize,
        noise_frac: f64,
        rng: &mut Rng,
    ) -> Result<Scan> {
        crate::geometry::check_ray_count("n_rays", n_rays)?;
        self.simulate_scan_at(
            pose,
            &full_circle_angles(n_rays),
            max_range_m,
            interpolation,
            noise_frac,
            rng,
        )
    }

    /// Like [`Scene::simulate_scan`] with explicit ray angles (sensor frame,
    /// [`AngleConvention::Standard`]).
    pub fn simulate_scan_at(
        &self,
        pose: Pose,
        angles: &[f64],
        max_range_m: f64,
        interpolation: usize,
        noise_frac: f64,
        rng: &mut Rng,
    ) -> Result<Scan> {
        self.read_lidar(pose, angles, max_range_m, interpolation, noise_frac, rng)
            .to_scan()
    }

    /// The raw LiDAR reading (ranges per sensor-frame angle) from `pose`:
    /// exact ranges, ended [`HIT_DEPTH_M`] inside the surface, with uniform
    /// noise within `+-noise_frac` of the range on hits.
    pub fn read_lidar(
        &self,
        pose: Pose,
        angles: &[f64],
        max_range_m: f64,
        interpolation: usize,
        noise_frac: f64,
        rng: &mut Rng,
    ) -> LidarReading {
        let ranges = angles
            .iter()
            .map(|&a| {
                let mut r = self.cast(pose.x_m, pose.y_m, a + pose.yaw_rad, max_range_m);
                if r < max_range_m {
                    // Faces lie on cell boundaries; end the beam just inside
                    // the surface so the hit falls in the obstacle's cell.
                    r = (r + HIT_DEPTH_M).min(max_range_m);
                }
                if r < max_range_m && noise_frac > 0.0 {
                    (r * (1.0 + rng.uniform_range(-noise_frac, noise_frac))).min(max_range_m)
                } else {
                    r
                }
            })
            .collect();
        LidarReading {
            pose,
            ranges,
            angles: angles.to_vec(),
            max_range_m,
            interpolation,
        }
    }

    /// Ground truth per cell of `spec`: 1 where the cell centre is inside an
    /// obstacle.
    pub fn ground_truth(&self, spec: &GridSpec) -> Array2<u8> {
        Array2::from_shape_fn(spec.shape(), |(ix, iy)| {
            let (x, y) = spec.cell_centre(ix, iy);
            self.is_occupied(x, y) as u8
        })
    }

    /// Cells of `spec` holding at least one point of the scans (the
    /// "observed" cells on which accuracy is measured).
    pub fn observed_cells(spec: &GridSpec, scans: &[Scan]) -> Array2<bool> {
        let mut seen = Array2::from_elem(spec.shape(), false);
        for s in scans {
            let (p, _) = s.points();
            for row in p.rows() {
                if let Some(c) = spec.cell_of(row[0], row[1]) {
                    seen[c] = true;
                }
            }
        }
        seen
    }
}

/// The two benchmark workloads of the paper, shared by benches and tests so
/// that every mapper is timed on the same input.
pub mod workloads {
    use super::{LidarReading, Rect, Scene};
    use crate::geometry::{fov_angles, full_circle_angles, GridSpec, Pose, Scan};
    use crate::rng::Rng;

    /// MarsExplorer: 40 x 40 cells of 1 m, 32 rays over 360 degrees, range
    /// 6 m, M = 1 (64 points), from a pose near the standard scene's boxes.
    pub fn mars_explorer() -> (GridSpec, Scan) {
        let (spec, reading) = mars_explorer_reading();
        (spec, reading.to_scan().expect("valid scan"))
    }

    /// The reading behind [`mars_explorer`].
    pub fn mars_explorer_reading() -> (GridSpec, LidarReading) {
        let scene = Scene::standard();
        let spec = GridSpec::new(scene.bounds, 1.0).expect("valid grid");
        let angles = full_circle_angles(32);
        let pose = Pose::new(11.5, 7.5, 0.3);
        (
            spec,
            scene.read_lidar(pose, &angles, 6.0, 1, 0.0, &mut Rng::new(0)),
        )
    }

    /// Race car: 1080 beams over 4.71 rad (clockwise from the left-rear beam
    /// at +2.36 rad, as racecar_gym's LiDAR), range 15 m, M = 20 (22680
    /// points), in a 100 m x 100 m world at 1 m with a corridor of walls.
    pub fn race_car() -> (GridSpec, Scan) {
        let (spec, reading) = race_car_reading();
        (spec, reading.to_scan().expect("valid scan"))
    }

    /// The reading behind [`race_car`].
    pub fn race_car_reading() -> (GridSpec, LidarReading) {
        let w = 100.0;
        let scene = Scene {
            bounds: [0.0, w, 0.0, w],
            obstacles: vec![
                Rect::new(0.0, 0.0, w, 1.0),
                Rect::new(0.0, w - 1.0, w, w),
                Rect::new(0.0, 0.0, 1.0, w),
                Rect::new(w - 1.0, 0.0, w, w),
                Rect::new(30.0, 45.0, 70.0, 46.0),
                Rect::new(30.0, 55.0, 62.0, 56.0),
                Rect::new(66.0, 52.0, 68.0, 54.0),
                Rect::new(42.0, 49.0, 43.0, 51.0),
            ],
        };
        let spec = GridSpec::new(scene.bounds, 1.0).expect("valid grid");
        let angles = fov_angles(1080, 2.36, 4.71, true);
        let pose = Pose::new(50.0, 50.0, 0.05);
        (
            spec,
            scene.read_lidar(pose, &angles, 15.0, 20, 0.05, &mut Rng::new(0)),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ray_casting_hits_the_nearest_face() {
        let s = Scene::standard();
        // From (4, 4) looking -x: the outer wall's inner face at x = 1.
        assert!((s.cast(4.0, 4.0, std::f64::consts::PI, 20.0) - 3.0).abs() < 1e-12);
        // Looking +x from (4, 7.5): box at x = 6.
        assert!((s.cast(4.0, 7.5, 0.0, 20.0) - 2.0).abs() < 1e-12);
        // Capped at max range.
        assert_eq!(s.cast(4.0, 20.0, 0.0, 5.0), 5.0);
    }

    #[test]
    fn workloads_have_the_paper_sizes() {
        let (spec, scan) = workloads::mars_explorer();
        assert_eq!((spec.shape(), scan.points().0.nrows()), ((40, 40), 64));
        let (spec, scan) = workloads::race_car();
        assert_eq!((spec.shape(), scan.points().0.nrows()), ((100, 100), 22680));
        assert!(scan.end_labels.iter().filter(|&&l| l == 1).count() > 500);
    }

    #[test]
    fn drive_poses_are_free_and_truth_matches_obstacles() {
        let s = Scene::standard();
        assert!(Scene::standard_drive()
            .iter()
            .all(|p| !s.is_occupied(p.x_m, p.y_m)));
        let spec = GridSpec::new(s.bounds, 1.0).unwrap();
        let gt = s.ground_truth(&spec);
        assert_eq!(gt[[0, 10]], 1);
        assert_eq!(gt[[7, 7]], 1);
        assert_eq!(gt[[3, 3]], 0);
    }
}
