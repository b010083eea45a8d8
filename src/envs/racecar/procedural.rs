//! A seeded procedural track generator: closed, smooth corridors of constant
//! width with varying curvature, so the env runs with no map files.
//!
//! The centre line is a perturbed ellipse in polar form,
//! `r(theta) = R (1 + sum_{k=2..=6} a_k cos(k theta + phi_k))`,
//! `c(theta) = (s_x r cos theta, s_y r sin theta)`, with amplitudes
//! `a_k ~ U(0, amplitude / (k - 1))`, phases `phi_k ~ U(0, 2 pi)` and axis
//! scales `s_x, s_y ~ U(0.75, 1.25)`. A draw is kept when the centre line's
//! radius of curvature never falls below `min_turn_radius_m` and no two parts
//! of it more than 6 m apart along the line come closer than
//! `width + wall gap` (so corridors never touch); otherwise the next draw is
//! tried. The corridor is every cell whose centre lies within `width / 2` of
//! the centre line. The start is the centre line at `theta = 0`, facing
//! along increasing `theta` (counter-clockwise), moved to world (0, 0).

use super::track::Track;
use crate::error::{require_positive, Error, Result};
use crate::geometry::Pose;
use crate::rng::Rng;
use std::f64::consts::TAU;

/// Parameters of [`generate`].
#[derive(Debug, Clone, PartialEq)]
pub struct ProceduralParams {
    /// Corridor width (m); racecar_gym's tracks are about 1.8 m wide.
    pub width_m: f64,
    /// Mean radius `R` of the centre line (m).
    pub mean_radius_m: f64,
    /// Relative amplitude of the shape harmonics.
    pub amplitude: f64,
    /// Smallest radius of curvature of the centre line (m).
    pub min_turn_radius_m: f64,
    /// Cell side of the raster (m).
    pub resolution_m: f64,
}

impl Default for ProceduralParams {
    fn default() -> Self {
        ProceduralParams {
            width_m: 1.8,
            mean_radius_m: 10.0,
            amplitude: 0.45,
            min_turn_radius_m: 2.0,
            resolution_m: 0.05,
        }
    }
}

/// Minimum wall thickness between two stretches of corridor (m).
const WALL_GAP_M: f64 = 1.0;
/// Draws tried before giving up.
const MAX_ATTEMPTS: usize = 500;

/// Generates the track for `seed`; the same seed always gives the same track.
///
/// # Errors
/// [`Error::InvalidParameter`] for non-positive or inconsistent parameters,
/// or when no valid track is found within the attempt budget.
pub fn generate(seed: u64, p: &ProceduralParams) -> Result<Track> {
    require_positive("width_m", p.width_m)?;
    require_positive("mean_radius_m", p.mean_radius_m)?;
    require_positive("min_turn_radius_m", p.min_turn_radius_m)?;
    require_positive("resolution_m", p.resolution_m)?;
    if !(0.0..0.8).contains(&p.amplitude) {
        return Err(Error::param("amplitude", "must be in [0, 0.8)"));
    }
    if p.min_turn_radius_m <= p.width_m / 2.0 {
        return Err(Error::param(
            "min_turn_radius_m",
            "must exceed half the corridor width",
        ));
    }
    let mut rng = Rng::new(seed);
    for _ in 0..MAX_ATTEMPTS {
        let line = draw_centre_line(&mut rng, p);
        if valid(&line, p) {
            return rasterise(seed, &line, p);
        }
    }
    Err(Error::param(
        "amplitude",
        "no valid track found for these parameters; lower the amplitude or the minimum radius",
    ))
}

fn draw_centre_line(rng: &mut Rng, p: &ProceduralParams) -> Vec<[f64; 2]> {
    let harmonics: Vec<(f64, f64, f64)> = (2..=6)
        .map(|k| {
            let a = rng.uniform_range(0.0, p.amplitude / (k as f64 - 1.0));
            (k as f64, a, rng.uniform_range(0.0, TAU))
        })
        .collect();
    let sx = rng.uniform_range(0.75, 1.25);
    let sy = rng.uniform_range(0.75, 1.25);
    // Dense enough that consecutive points are under a quarter cell apart.
    let approx_len = TAU * p.mean_radius_m * 1.25 * (1.0 + p.amplitude * 3.0);
    let n = ((approx_len / (p.resolution_m / 4.0)).ceil() as usize).max(256);
    (0..n)
        .map(|i| {
            let th = i as f64 * TAU / n as f64;
            let r: f64 = p.mean_radius_m
                * (1.0
                    + harmonics
                        .iter()
                        .map(|&(k, a, ph)| a * (k * th + ph).cos())
                        .sum::<f64>());
            [sx * r * th.cos(), sy * r * th.sin()]
        })
        .collect()
}

fn valid(line: &[[f64; 2]], p: &ProceduralParams) -> bool {
    let n = line.len();
    let dist = |a: [f64; 2], b: [f64; 2]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
    // Radius of curvature from the circumcircle of points a few cells apart.
    let stride = ((0.25 / dist(line[0], line[1]).max(1e-9)).ceil() as usize).max(1);
    for i in 0..n {
        let a = line[(i + n - stride) % n];
        let b = line[i];
        let c = line[(i + stride) % n];
        let cross = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
        let radius = dist(a, b) * dist(b, c) * dist(a, c) / (2.0 * cross.abs()).max(1e-12);
        if radius < p.min_turn_radius_m {
            return false;
        }
    }
    // Corridor separation, on a subsample (about every 0.25 m).
    let arc: Vec<f64> = std::iter::once(0.0)
        .chain((1..n).scan(0.0, |s, i| {
            *s += dist(line[i - 1], line[i]);
            Some(*s)
        }))
        .collect();
    let total = arc[n - 1] + dist(line[n - 1], line[0]);
    let min_sep = p.width_m + WALL_GAP_M;
    let idx: Vec<usize> = (0..n).step_by(stride).collect();
    for (a, &i) in idx.iter().enumerate() {
        for &j in &idx[a + 1..] {
            let along = (arc[j] - arc[i]).min(total - (arc[j] - arc[i]));
            if along > 6.0 && dist(line[i], line[j]) < min_sep {
                return false;
            }
        }
    }
    true
}

fn rasterise(seed: u64, line: &[[f64; 2]], p: &ProceduralParams) -> Result<Track> {
    let res = p.resolution_m;
    let half = p.width_m / 2.0;
    let margin = half + 1.0;
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for q in line {
        x0 = x0.min(q[0]);
        x1 = x1.max(q[0]);
        y0 = y0.min(q[1]);
        y1 = y1.max(q[1]);
    }
    let origin = [x0 - margin, y0 - margin];
    let w = ((x1 - x0 + 2.0 * margin) / res).ceil() as usize;
    let h = ((y1 - y0 + 2.0 * margin) / res).ceil() as usize;
    let mut mask = vec![false; w * h];
    let r_cells = (half / res).ceil() as isize + 1;
    for q in line {
        let cx = ((q[0] - origin[0]) / res).floor() as isize;
        let cy = ((q[1] - origin[1]) / res).floor() as isize;
        for dy in -r_cells..=r_cells {
            for dx in -r_cells..=r_cells {
                let (ix, iy) = (cx + dx, cy + dy);
                if ix < 0 || iy < 0 || ix >= w as isize || iy >= h as isize {
                    continue;
                }
                let px = origin[0] + (ix as f64 + 0.5) * res - q[0];
                let py = origin[1] + (iy as f64 + 0.5) * res - q[1];
                if px * px + py * py <= half * half {
                    mask[iy as usize * w + ix as usize] = true;
                }
            }
        }
    }
    // Start at theta = 0, facing along the line; shift so it is world (0, 0).
    let s = line[0];
    let t = line[1];
    let yaw = (t[1] - s[1]).atan2(t[0] - s[0]);
    let shifted = [origin[0] - s[0], origin[1] - s[1]];
    Track::from_mask(
        &format!("procedural-{seed}"),
        &mask,
        w,
        h,
        res,
        shifted,
        Pose::new(0.0, 0.0, yaw),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_track_and_seeds_differ() {
        let p = ProceduralParams::default();
        let a = generate(3, &p).unwrap();
        let b = generate(3, &p).unwrap();
        let c = generate(4, &p).unwrap();
        assert_eq!(a.wall_cells(), b.wall_cells());
        assert!(a.wall_cells() != c.wall_cells());
        assert!(a.lap_length_m() > 30.0 && a.lap_length_m() < 200.0);
        // About 1.8 m wide: the widest clearance is about half the width.
        let max_c = a.clearance_cells().iter().cloned().fold(0.0f32, f32::max) as f64;
        let max_m = max_c * p.resolution_m;
        assert!((max_m - 0.9).abs() < 0.12, "max clearance {max_m}");
    }

    #[test]
    fn rejects_bad_parameters() {
        let p = ProceduralParams {
            width_m: -1.0,
            ..Default::default()
        };
        assert!(generate(0, &p).is_err());
        let p = ProceduralParams {
            min_turn_radius_m: 0.5,
            ..Default::default()
        };
        assert!(generate(0, &p).is_err());
    }
}
