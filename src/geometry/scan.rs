//! LiDAR scan -> labelled point cloud (the paper's Algorithm 1 and the
//! preprocessing after it).
//!
//! For ray `i` with range `r_i` and angle `theta_i`:
//!
//! 1. End point in the sensor frame: `(r_i cos theta_i, r_i sin theta_i)`
//!    ([`AngleConvention::Standard`], angles counter-clockwise from the
//!    sensor's forward x axis, as in ROS `LaserScan`), or
//!    `(r_i sin theta_i, r_i cos theta_i)` ([`AngleConvention::Paper`],
//!    Algorithm 1 as printed: angles clockwise from the y axis).
//! 2. Label 1 (occupied), but 0 (free) where the ray returned max range
//!    (`r_i >= max_range`; such ranges are clamped to `max_range`).
//! 3. `M` free points (label 0) evenly along the ray, strictly between the
//!    sensor and the end point: at fractions `j / (M + 1)`, `j = 1..=M`. (The
//!    paper says "between 0 and the length of the ray"; neither the sensor
//!    itself nor the hit, which is occupied, is repeated as a free point.)
//! 4. SE(2) transform by the pose `(x, y, yaw)`: `p_world = R(yaw) p + t`,
//!    yaw counter-clockwise from the world x axis.
//!
//! Point order: rows `0..n` are the `n` end points in ray order; row
//! `n + i*M + (j-1)` is interpolation `j` of ray `i`.

use crate::error::{require_finite, require_positive, Error, Result};
use nalgebra::{Isometry2, Point2, Vector2};
use ndarray::{Array1, Array2};

/// Most free points interpolated per ray.
pub const MAX_INTERPOLATION: usize = 10_000;
/// Most points (end points plus interpolated ones) one scan may expand to:
/// 2^26, 1 GiB of coordinates.
pub const MAX_SCAN_POINTS: usize = 1 << 26;

/// Most rays one scan may have (2^20; the race-car LiDAR has 1080).
pub const MAX_RAYS: usize = 1 << 20;

/// Checks a ray count from input against `1..=MAX_RAYS` before anything is
/// sized by it.
///
/// # Errors
/// [`Error::InvalidParameter`] naming `name` outside that range.
pub fn check_ray_count(name: &'static str, n_rays: usize) -> Result<()> {
    if (1..=MAX_RAYS).contains(&n_rays) {
        Ok(())
    } else {
        Err(Error::param(
            name,
            format!("must lie in [1, {MAX_RAYS}], got {n_rays}"),
        ))
    }
}

/// How a ray angle maps to a direction in the sensor frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AngleConvention {
    /// `(cos theta, sin theta)`: counter-clockwise from the forward x axis.
    #[default]
    Standard,
    /// `(sin theta, cos theta)`: Algorithm 1 of the paper, clockwise from y.
    Paper,
}

/// An agent pose in the world frame: position in metres, yaw in radians
/// counter-clockwise from the x axis.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose {
    /// x position (m).
    pub x_m: f64,
    /// y position (m).
    pub y_m: f64,
    /// Heading (rad).
    pub yaw_rad: f64,
}

impl Pose {
    /// A pose from position and heading.
    pub fn new(x_m: f64, y_m: f64, yaw_rad: f64) -> Self {
        Pose { x_m, y_m, yaw_rad }
    }
    fn isometry(&self) -> Isometry2<f64> {
        Isometry2::new(Vector2::new(self.x_m, self.y_m), self.yaw_rad)
    }
}

/// A labelled scan in the world frame, keeping the ray structure (which the
/// mappers may exploit: points along one ray are evenly spaced).
#[derive(Debug, Clone, PartialEq)]
pub struct Scan {
    /// Sensor position in the world frame (m).
    pub origin: [f64; 2],
    /// End point of each ray in the world frame, shape `(n, 2)`.
    pub ends: Array2<f64>,
    /// Label of each end point: 1 hit, 0 max range.
    pub end_labels: Array1<u8>,
    /// Free points interpolated per ray (`M`).
    pub interpolation: usize,
}

impl Scan {
    /// Number of rays.
    pub fn n_rays(&self) -> usize {
        self.ends.nrows()
    }

    /// Checks a scan built by hand as [`scan_to_points`] checks its inputs:
    /// `ends` of shape `(n, 2)` with `n` labels of 0 or 1, finite ends and
    /// origin, at most [`MAX_INTERPOLATION`] points per ray and
    /// [`MAX_SCAN_POINTS`] in all. Every mapper's `update_scan` calls it
    /// before it reads the scan.
    ///
    /// # Errors
    /// [`Error::Shape`], [`Error::NonFinite`], [`Error::InvalidLabel`] or
    /// [`Error::InvalidParameter`] (`interpolation`) for the first broken
    /// rule.
    pub fn validate(&self) -> Result<()> {
        let n = self.n_rays();
        if self.ends.ncols() != 2 || self.end_labels.len() != n {
            return Err(Error::Shape(format!(
                "scan ends have shape ({}, {}) for {} labels",
                n,
                self.ends.ncols(),
                self.end_labels.len()
            )));
        }
        let bad = self
            .ends
            .iter()
            .chain(self.origin.iter())
            .filter(|v| !v.is_finite())
            .count();
        if bad > 0 {
            return Err(Error::NonFinite {
                name: "scan",
                count: bad,
            });
        }
        if let Some((index, &value)) = self.end_labels.iter().enumerate().find(|(_, &l)| l > 1) {
            return Err(Error::InvalidLabel {
                index,
                value: value as f64,
            });
        }
        let total = self
            .interpolation
            .checked_add(1)
            .and_then(|p| p.checked_mul(n));
        if self.interpolation > MAX_INTERPOLATION || total.is_none_or(|t| t > MAX_SCAN_POINTS) {
            return Err(Error::param(
                "interpolation",
                format!(
                    "{} points per ray over {n} rays: at most {MAX_INTERPOLATION} per ray and \
                     {MAX_SCAN_POINTS} in all",
                    self.interpolation
                ),
            ));
        }
        Ok(())
    }

    /// The flat point cloud `(points (N, 2), labels (N,))`, `N = (M+1) n`,
    /// in the order documented in the module docs.
    ///
    /// # Panics
    /// For a scan [`validate`](Scan::validate) refuses (a hand-built one
    /// whose labels or ends do not match); scans from [`scan_to_points`]
    /// are valid.
    pub fn points(&self) -> (Array2<f64>, Array1<u8>) {
        let (mut pts, mut labels) = Default::default();
        self.points_into(&mut pts, &mut labels);
        (pts, labels)
    }

    /// [`Scan::points`] into `pts` and `labels`, whose buffers are reused
    /// when they already have the scan's shape (a mapper updated every
    /// step then allocates nothing for them).
    ///
    /// # Panics
    /// As [`Scan::points`].
    pub fn points_into(&self, pts: &mut Array2<f64>, labels: &mut Array1<u8>) {
        let n = self.n_rays();
        let m = self.interpolation;
        let total = n * (m + 1);
        if pts.dim() != (total, 2) {
            *pts = Array2::zeros((total, 2));
        }
        if labels.len() != total {
            *labels = Array1::zeros(total);
        }
        for i in 0..n {
            pts[[i, 0]] = self.ends[[i, 0]];
            pts[[i, 1]] = self.ends[[i, 1]];
            labels[i] = self.end_labels[i];
            let (dx, dy) = (
                self.ends[[i, 0]] - self.origin[0],
                self.ends[[i, 1]] - self.origin[1],
            );
            for j in 1..=m {
                let t = j as f64 / (m + 1) as f64;
                let row = n + i * m + (j - 1);
                pts[[row, 0]] = self.origin[0] + t * dx;
                pts[[row, 1]] = self.origin[1] + t * dy;
                labels[row] = 0;
            }
        }
    }
}

/// Converts one LiDAR scan to a labelled world-frame [`Scan`].
///
/// # Errors
/// [`Error::Shape`] if `ranges` and `angles` differ in length;
/// [`Error::NonFinite`] for NaN/inf ranges, angles or pose;
/// [`Error::InvalidParameter`] for negative ranges, a non-positive
/// `max_range`, more than [`MAX_INTERPOLATION`] points per ray, or more than
/// [`MAX_SCAN_POINTS`] points in all.
pub fn scan_to_points(
    ranges: &[f64],
    angles_rad: &[f64],
    max_range_m: f64,
    interpolation: usize,
    pose: Pose,
    convention: AngleConvention,
) -> Result<Scan> {
    if ranges.len() != angles_rad.len() {
        return Err(Error::Shape(format!(
            "ranges has {} entries but angles has {}",
            ranges.len(),
            angles_rad.len()
        )));
    }
    require_positive("max_range", max_range_m)?;
    require_finite("ranges", ranges)?;
    require_finite("angles", angles_rad)?;
    require_finite("pose", &[pose.x_m, pose.y_m, pose.yaw_rad])?;
    if let Some(i) = ranges.iter().position(|&r| r < 0.0) {
        return Err(Error::param(
            "ranges",
            format!("must be >= 0, found {} at index {i}", ranges[i]),
        ));
    }
    if interpolation > MAX_INTERPOLATION {
        return Err(Error::param(
            "interpolation",
            format!("more than {MAX_INTERPOLATION} points per ray, got {interpolation}"),
        ));
    }
    let total = (interpolation + 1).checked_mul(ranges.len());
    if total.is_none_or(|t| t > MAX_SCAN_POINTS) {
        return Err(Error::param(
            "interpolation",
            format!(
                "{} rays x {} points per ray exceeds {MAX_SCAN_POINTS} points per scan",
                ranges.len(),
                interpolation + 1
            ),
        ));
    }
    let iso = pose.isometry();
    let n = ranges.len();
    let mut ends = Array2::<f64>::zeros((n, 2));
    let mut end_labels = Array1::<u8>::zeros(n);
    for i in 0..n {
        let hit = ranges[i] < max_range_m;
        let r = ranges[i].min(max_range_m);
        let (s, c) = angles_rad[i].sin_cos();
        let local = match convention {
            AngleConvention::Standard => Point2::new(r * c, r * s),
            AngleConvention::Paper => Point2::new(r * s, r * c),
        };
        let w = iso * local;
        ends[[i, 0]] = w.x;
        ends[[i, 1]] = w.y;
        end_labels[i] = hit as u8;
    }
    // Finite inputs near f64's limit (a 1e308 m range from x = 1e308) can
    // still overflow: an infinite end is refused here, where its cause is.
    let overflowed = ends.iter().filter(|v| !v.is_finite()).count();
    if overflowed > 0 {
        return Err(Error::NonFinite {
            name: "ray ends (pose + range overflows f64)",
            count: overflowed,
        });
    }
    Ok(Scan {
        origin: [pose.x_m, pose.y_m],
        ends,
        end_labels,
        interpolation,
    })
}

/// `n` ray angles evenly over the full circle: `theta_k = k * 2 pi / n`.
pub fn full_circle_angles(n_rays: usize) -> Vec<f64> {
    let step = std::f64::consts::TAU / n_rays as f64;
    (0..n_rays).map(|k| k as f64 * step).collect()
}

/// `n` ray angles over a limited field of view:
/// `theta_k = start + s * k * span / n`, with `s = -1` when `clockwise`
/// (the racecar_gym LiDAR runs clockwise from its left-rear beam), else +1.
pub fn fov_angles(n_rays: usize, start_rad: f64, span_rad: f64, clockwise: bool) -> Vec<f64> {
    let step = span_rad / n_rays as f64 * if clockwise { -1.0 } else { 1.0 };
    (0..n_rays).map(|k| start_rad + k as f64 * step).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn labels_interpolation_and_pose_transform() {
        let ranges = [2.0, 5.0];
        let angles = [0.0, FRAC_PI_2];
        let scan = scan_to_points(
            &ranges,
            &angles,
            5.0,
            1,
            Pose::new(1.0, 2.0, FRAC_PI_2),
            AngleConvention::Standard,
        )
        .unwrap();
        let (p, l) = scan.points();
        assert_eq!(p.shape(), &[4, 2]);
        // Ray 0 points forward = world +y after the 90 degree yaw: hit at (1, 4).
        assert!(close(p[[0, 0]], 1.0) && close(p[[0, 1]], 4.0));
        // Ray 1 points left = world -x; max range, so free.
        assert!(close(p[[1, 0]], -4.0) && close(p[[1, 1]], 2.0));
        assert_eq!(l.to_vec(), vec![1, 0, 0, 0]);
        // Midpoints of both rays.
        assert!(close(p[[2, 0]], 1.0) && close(p[[2, 1]], 3.0));
        assert!(close(p[[3, 0]], -1.5) && close(p[[3, 1]], 2.0));
    }

    #[test]
    fn points_into_reuses_buffers_and_overwrites_them() {
        let scan = scan_to_points(
            &[2.0, 5.0, 1.0],
            &[0.0, FRAC_PI_2, PI],
            5.0,
            3,
            Pose::new(1.0, 2.0, 0.3),
            AngleConvention::Standard,
        )
        .unwrap();
        let (want_p, want_l) = scan.points();
        // Stale values of the right shape (kept allocation) and of another.
        let (mut p, mut l) = (Array2::from_elem((12, 2), 7.0), Array1::from_elem(12, 1u8));
        let kept = p.as_ptr();
        scan.points_into(&mut p, &mut l);
        assert_eq!((&p, &l), (&want_p, &want_l));
        assert_eq!(p.as_ptr(), kept, "a buffer of the scan's shape is reused");
        let (mut p, mut l) = (Array2::from_elem((3, 2), 7.0), Array1::from_elem(5, 1u8));
        scan.points_into(&mut p, &mut l);
        assert_eq!((p, l), (want_p, want_l));
    }

    #[test]
    fn paper_convention_swaps_axes() {
        let scan = scan_to_points(
            &[1.0],
            &[0.0],
            10.0,
            0,
            Pose::default(),
            AngleConvention::Paper,
        )
        .unwrap();
        assert!(close(scan.ends[[0, 0]], 0.0) && close(scan.ends[[0, 1]], 1.0));
    }

    #[test]
    fn angle_vectors() {
        let a = full_circle_angles(4);
        assert!(close(a[1], FRAC_PI_2) && close(a[3], 1.5 * PI));
        let f = fov_angles(1080, 2.36, 4.71, true);
        assert!(close(f[0], 2.36) && close(f[1080 - 1], 2.36 - 1079.0 * 4.71 / 1080.0));
    }

    #[test]
    fn bad_input_is_rejected() {
        let p = Pose::default();
        let c = AngleConvention::Standard;
        assert!(matches!(
            scan_to_points(&[1.0], &[0.0, 1.0], 5.0, 1, p, c),
            Err(Error::Shape(_))
        ));
        assert!(matches!(
            scan_to_points(&[f64::NAN, f64::INFINITY], &[0.0, 1.0], 5.0, 1, p, c),
            Err(Error::NonFinite { count: 2, .. })
        ));
        assert!(scan_to_points(&[-1.0], &[0.0], 5.0, 1, p, c).is_err());
        assert!(scan_to_points(&[1.0], &[0.0], 0.0, 1, p, c).is_err());
        assert!(scan_to_points(&[1.0], &[0.0], 5.0, 1, Pose::new(f64::NAN, 0.0, 0.0), c).is_err());
    }

    #[test]
    fn the_total_point_count_is_capped() {
        let n = MAX_SCAN_POINTS / 100 + 1;
        let (r, a) = (vec![1.0; n], vec![0.0; n]);
        let p = Pose::default();
        let e = scan_to_points(&r, &a, 5.0, 99, p, AngleConvention::Standard).unwrap_err();
        assert!(e.to_string().contains("points per scan"), "{e}");
        assert!(scan_to_points(&r, &a, 5.0, 98, p, AngleConvention::Standard).is_ok());
    }

    #[test]
    fn the_points_per_ray_are_capped() {
        let (p, c) = (Pose::default(), AngleConvention::Standard);
        let e = scan_to_points(&[1.0], &[0.0], 5.0, MAX_INTERPOLATION + 1, p, c).unwrap_err();
        assert!(e.to_string().contains("points per ray"), "{e}");
        assert!(scan_to_points(&[1.0], &[0.0], 5.0, MAX_INTERPOLATION, p, c).is_ok());
    }
}
