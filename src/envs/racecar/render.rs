//! An RGB top view: track, LiDAR beams and car.
//!
//! The image has row 0 at the top (largest y) and `px_per_m` pixels per
//! metre, chosen so the longer side of the track raster is `max_side_px`.
//! Colours: drivable area light grey, walls dark grey, beams orange with red
//! end points at hits, the car blue with a yellow nose.

use super::RaceCar;

/// An RGB image, `height * width * 3` bytes, row 0 at the top.
#[derive(Debug, Clone)]
pub struct RgbImage {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Pixel bytes, row-major RGB.
    pub data: Vec<u8>,
}

impl RgbImage {
    fn put(&mut self, col: isize, row: isize, rgb: [u8; 3]) {
        if col >= 0 && row >= 0 && (col as usize) < self.width && (row as usize) < self.height {
            let i = (row as usize * self.width + col as usize) * 3;
            self.data[i..i + 3].copy_from_slice(&rgb);
        }
    }
}

const FREE: [u8; 3] = [225, 225, 225];
const WALL: [u8; 3] = [45, 45, 50];
const BEAM: [u8; 3] = [255, 160, 60];
const HIT: [u8; 3] = [220, 30, 30];
const CAR: [u8; 3] = [30, 80, 220];
const NOSE: [u8; 3] = [250, 220, 40];

/// Draws the car's current state; `beam_stride` draws every n-th beam.
pub fn render(car: &RaceCar, max_side_px: usize, beam_stride: usize) -> RgbImage {
    let t = car.track();
    let res = t.resolution_m();
    let (wm, hm) = (t.width() as f64 * res, t.height() as f64 * res);
    let px_per_m = max_side_px.max(16) as f64 / wm.max(hm);
    let width = (wm * px_per_m).round().max(1.0) as usize;
    let height = (hm * px_per_m).round().max(1.0) as usize;
    let o = t.origin_m();
    let to_px = |x: f64, y: f64| {
        (
            ((x - o[0]) * px_per_m).floor() as isize,
            (height as f64 - (y - o[1]) * px_per_m).floor() as isize,
        )
    };
    let mut img = RgbImage {
        width,
        height,
        data: vec![0; width * height * 3],
    };
    for row in 0..height {
        let y = o[1] + (height as f64 - row as f64 - 0.5) / px_per_m;
        for col in 0..width {
            let x = o[0] + (col as f64 + 0.5) / px_per_m;
            let c = if t.is_drivable(x, y) { FREE } else { WALL };
            img.put(col as isize, row as isize, c);
        }
    }
    // Beams.
    let sensor = car.sensor_pose();
    let max = car.lidar().params().max_range_m;
    let (sx, sy) = to_px(sensor.x_m, sensor.y_m);
    for (&r, &a) in car
        .ranges()
        .iter()
        .zip(car.lidar().angles())
        .step_by(beam_stride.max(1))
    {
        let th = sensor.yaw_rad + a;
        let (ex, ey) = to_px(sensor.x_m + r * th.cos(), sensor.y_m + r * th.sin());
        line(&mut img, (sx, sy), (ex, ey), BEAM);
        if r < max {
            img.put(ex, ey, HIT);
        }
    }
    // Car footprint.
    let mut pts = Vec::new();
    // Half a pixel, but no finer than the image's side allows for a car
    // larger than the image (it is clipped): at most (2 side)^2 points.
    let fp = car.vehicle().params().footprint_m;
    let extent = (fp[1] - fp[0]).max(fp[3] - fp[2]);
    let spacing = (0.5 / px_per_m).max(extent / (2.0 * max_side_px.max(16) as f64));
    car.vehicle()
        .footprint_points(car.state(), spacing, &mut pts);
    let yaw = car.state().yaw_rad;
    let front = car.vehicle().params().footprint_m[1];
    for p in &pts {
        let (c, r) = to_px(p[0], p[1]);
        let along = (p[0] - car.state().x_m) * yaw.cos() + (p[1] - car.state().y_m) * yaw.sin();
        img.put(c, r, if along > front * 0.6 { NOSE } else { CAR });
    }
    img
}

/// Bresenham line.
fn line(img: &mut RgbImage, a: (isize, isize), b: (isize, isize), rgb: [u8; 3]) {
    let (mut x, mut y) = a;
    let dx = (b.0 - a.0).abs();
    let dy = -(b.1 - a.1).abs();
    let sx = if a.0 < b.0 { 1 } else { -1 };
    let sy = if a.1 < b.1 { 1 } else { -1 };
    let mut err = dx + dy;
    loop {
        img.put(x, y, rgb);
        if x == b.0 && y == b.1 {
            break;
        }
        let e2 = 2 * err;
        if e2 >= dy {
            err += dy;
            x += sx;
        }
        if e2 <= dx {
            err += dx;
            y += sy;
        }
    }
}
