//! The car: a bicycle model calibrated to racecar_gym's PyBullet racecar.
//!
//! # State and step (`dt`, default 0.01 s)
//!
//! State: centre-of-mass position `(x, y)` (m), yaw `psi` (rad, CCW),
//! speed `v >= 0` (m/s) and front-wheel angle `delta` (rad, positive left).
//!
//! 1. Steering: target `delta* = -s * delta_max` for the normalised command
//!    `s` in [-1, 1] (`s = +1` turns right, as in racecar_gym), reached
//!    through a first-order lag `delta += 0.1 (delta* - delta)` per 10 ms
//!    (the gain scales as `1 - 0.9^(dt / 0.01)` for other `dt`).
//! 2. Curvature with understeer: kinematic `k0 = tan(delta) / L`,
//!    `L = l_f + l_r`; lateral acceleration `x = |k0| v^2` saturates smoothly
//!    at `a_lat,max`: `a_lat = x / (1 + (x / a_lat,max)^4)^(1/4)`, so
//!    `k = k0 / (1 + (x / a_lat,max)^4)^(1/4)`. Yaw rate `omega = v k`;
//!    side-slip at the centre of mass `beta = atan(l_r k)`.
//! 3. Longitudinal acceleration `a(v, u)` for motor command `u` in [-1, 1]:
//!    * `u > 0`: the full-throttle curve `A(v)` compressed to the command's
//!      terminal speed `V(u)` and scaled by `K(u)`:
//!      `a = K(u) A(v * V(1) / V_eff)` while `v < V_eff`, where
//!      `V_eff = V(u) (1 - c_turn a_lat / a_lat,max)` (cornering drag);
//!      above `V_eff` the car decelerates towards it with the coasting
//!      drag, `a = -R(v) min(1, (v - V_eff) / 0.3)`.
//!    * `u = 0`: coasting, `a = -R(v)`.
//!    * `u < 0`: braking, `a = -(R(v) + |u| (B(v) - R(v)))`; the speed never
//!      goes below 0 (a negative command brakes, it does not reverse).
//!
//!    `A`, `R` and `B` are piecewise constant in speed, built from the measured
//!    speed-time curves ([`calibration`]): between consecutive samples
//!    `(t_k, v_k)` and `(t_{k+1}, v_{k+1})` the acceleration is
//!    `(v_{k+1} - v_k) / (t_{k+1} - t_k)`, so integrating reproduces the
//!    curves through their samples. `V(u)` and `K(u)` interpolate the partial
//!    throttle runs (`K` is solved so that the 1 s speed matches).
//! 4. Semi-implicit Euler: `v` first, then `psi += omega dt`,
//!    `(x, y) += v dt (cos(psi + beta), sin(psi + beta))`.
//!
//! Body-frame velocity: `(v cos beta, v sin beta)`, yaw rate `omega`.

use crate::error::{require_positive, Result};

/// racecar_gym measurements (reference notes, section 2.3), used both to
/// build the model and by the calibration test.
pub mod calibration {
    /// Full throttle from rest: `(t s, v m/s)`.
    pub const FULL_THROTTLE: [(f64, f64); 8] = [
        (0.0, 0.0),
        (0.25, 0.75),
        (0.5, 1.49),
        (1.0, 2.68),
        (1.5, 3.31),
        (2.0, 3.63),
        (3.0, 3.74),
        (4.0, 3.78),
    ];
    /// Coasting (`u = 0`) from top speed.
    pub const COAST: [(f64, f64); 5] = [
        (0.0, 3.78),
        (0.5, 2.74),
        (1.0, 1.75),
        (2.0, 0.70),
        (4.0, 0.20),
    ];
    /// Full brake (`u = -1`) from top speed.
    pub const BRAKE: [(f64, f64); 5] = [
        (0.0, 3.78),
        (0.2, 3.06),
        (0.5, 1.96),
        (1.0, 0.77),
        (2.0, 0.0),
    ];
    /// Partial throttle: `(u, terminal speed m/s, speed after 1 s m/s)`.
    pub const PARTIAL: [(f64, f64, f64); 3] =
        [(0.25, 3.29, 2.0), (0.5, 3.49, 2.2), (0.75, 3.66, 2.5)];
    /// Steady turns: `(steering, motor, speed m/s, radius m)`.
    pub const TURNS: [(f64, f64, f64, f64); 3] = [
        (1.0, 0.2, 2.84, 2.45),
        (1.0, 1.0, 3.4, 3.35),
        (0.5, 1.0, 3.6, 4.0),
    ];
}

/// Vehicle parameters (defaults: racecar_gym's car).
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleParams {
    /// Centre of mass to front axle (m).
    pub l_front_m: f64,
    /// Centre of mass to rear axle (m).
    pub l_rear_m: f64,
    /// Largest front-wheel angle (rad).
    pub max_steering_rad: f64,
    /// Fraction of the steering error removed per 10 ms.
    pub steering_lag_per_10ms: f64,
    /// Lateral acceleration at which the tyres saturate (m/s^2).
    pub max_lateral_accel_mps2: f64,
    /// Fractional loss of terminal speed at saturated lateral acceleration.
    pub cornering_drag: f64,
    /// Footprint relative to the centre of mass: `[x_min, x_max, y_min, y_max]` (m).
    pub footprint_m: [f64; 4],
}

impl Default for VehicleParams {
    fn default() -> Self {
        VehicleParams {
            l_front_m: 0.125,
            l_rear_m: 0.2,
            max_steering_rad: 0.21,
            steering_lag_per_10ms: 0.1,
            max_lateral_accel_mps2: 3.5,
            cornering_drag: 0.1,
            footprint_m: [-0.252, 0.2065, -0.147, 0.147],
        }
    }
}

/// Piecewise-constant acceleration vs speed: `(v_lo, v_hi, a)` segments.
#[derive(Debug, Clone)]
struct SpeedTable {
    segs: Vec<(f64, f64, f64)>,
}

impl SpeedTable {
    fn from_curve(curve: &[(f64, f64)]) -> Self {
        let segs = curve
            .windows(2)
            .map(|w| {
                let (t0, v0) = w[0];
                let (t1, v1) = w[1];
                (v0.min(v1), v0.max(v1), ((v1 - v0) / (t1 - t0)).abs())
            })
            .collect();
        SpeedTable { segs }
    }
    /// Magnitude of the acceleration at speed `v` (the nearest end segment
    /// outside the table).
    fn at(&self, v: f64) -> f64 {
        let mut best = self.segs[0];
        let mut lowest = f64::INFINITY;
        for &s in &self.segs {
            if v >= s.0 && v < s.1 {
                return s.2;
            }
            if s.0 < lowest {
                lowest = s.0;
            }
        }
        // Outside: use the segment whose range is nearest.
        let mut dmin = f64::INFINITY;
        for &s in &self.segs {
            let d = if v < s.0 { s.0 - v } else { v - s.1 };
            if d < dmin {
                dmin = d;
                best = s;
            }
        }
        best.2
    }
}

/// Time for the full-throttle curve to reach speed `v` (linear between samples).
fn full_throttle_time(v: f64) -> f64 {
    let c = &calibration::FULL_THROTTLE;
    for w in c.windows(2) {
        let ((t0, v0), (t1, v1)) = (w[0], w[1]);
        if v <= v1 {
            return t0 + (t1 - t0) * (v - v0) / (v1 - v0);
        }
    }
    c[c.len() - 1].0
}

/// The longitudinal model; see the module docs.
#[derive(Debug, Clone)]
pub struct Powertrain {
    full: SpeedTable,
    coast: SpeedTable,
    brake: SpeedTable,
    top_speed: f64,
    /// `(u, V(u), K(u))`, ascending in `u`, ending at `u = 1`.
    throttle: Vec<(f64, f64, f64)>,
}

impl Default for Powertrain {
    fn default() -> Self {
        let top_speed = calibration::FULL_THROTTLE[calibration::FULL_THROTTLE.len() - 1].1;
        let mut throttle: Vec<(f64, f64, f64)> = calibration::PARTIAL
            .iter()
            .map(|&(u, vt, v1)| {
                // Compressed curve: reaching v1 takes (vt/top) t_full(v1 top/vt) / K.
                let k = (vt / top_speed) * full_throttle_time(v1 * top_speed / vt);
                (u, vt, k)
            })
            .collect();
        throttle.push((1.0, top_speed, 1.0));
        Powertrain {
            full: SpeedTable::from_curve(&calibration::FULL_THROTTLE),
            coast: SpeedTable::from_curve(&calibration::COAST),
            brake: SpeedTable::from_curve(&calibration::BRAKE),
            top_speed,
            throttle,
        }
    }
}

impl Powertrain {
    /// `(V(u), K(u))` for `0 < u <= 1`. Below the first measured command the
    /// terminal speed falls as `(u / u_0)^0.3` and the gain linearly to 0.
    fn throttle_params(&self, u: f64) -> (f64, f64) {
        let (u0, v0, k0) = self.throttle[0];
        if u <= u0 {
            let f = u / u0;
            return (v0 * f.powf(0.3), k0 * f);
        }
        for w in self.throttle.windows(2) {
            let ((ua, va, ka), (ub, vb, kb)) = (w[0], w[1]);
            if u <= ub {
                let f = (u - ua) / (ub - ua);
                return (va + f * (vb - va), ka + f * (kb - ka));
            }
        }
        let last = self.throttle[self.throttle.len() - 1];
        (last.1, last.2)
    }

    /// Longitudinal acceleration (m/s^2) at speed `v` for command `u`,
    /// with the cornering load `lat_frac = a_lat / a_lat,max` in [0, 1].
    pub fn accel(&self, v: f64, u: f64, lat_frac: f64, cornering_drag: f64) -> f64 {
        let u = u.clamp(-1.0, 1.0);
        let coast = self.coast.at(v);
        if u > 0.0 {
            let (vt, k) = self.throttle_params(u);
            let v_eff = vt * (1.0 - cornering_drag * lat_frac.clamp(0.0, 1.0));
            if v < v_eff {
                k * self.full.at(v * self.top_speed / v_eff)
            } else {
                -coast * ((v - v_eff) / 0.3).min(1.0)
            }
        } else if u == 0.0 {
            -coast
        } else {
            let brake = self.brake.at(v);
            -(coast + (-u) * (brake - coast).max(0.0))
        }
    }
}

/// Car state; see the module docs.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VehicleState {
    /// Centre-of-mass x (m).
    pub x_m: f64,
    /// Centre-of-mass y (m).
    pub y_m: f64,
    /// Heading (rad, CCW from +x), wrapped to [-pi, pi).
    pub yaw_rad: f64,
    /// Speed along the direction of travel (m/s, >= 0).
    pub speed_mps: f64,
    /// Front-wheel angle (rad, positive left).
    pub steering_rad: f64,
    /// Yaw rate of the last step (rad/s).
    pub yaw_rate_radps: f64,
    /// Side-slip angle of the last step (rad).
    pub slip_rad: f64,
}

impl VehicleState {
    /// The fields in declaration order: `[x_m, y_m, yaw_rad, speed_mps,
    /// steering_rad, yaw_rate_radps, slip_rad]`.
    pub fn to_array(&self) -> [f64; 7] {
        [
            self.x_m,
            self.y_m,
            self.yaw_rad,
            self.speed_mps,
            self.steering_rad,
            self.yaw_rate_radps,
            self.slip_rad,
        ]
    }

    /// The state of [`VehicleState::to_array`]'s layout.
    pub fn from_array(v: [f64; 7]) -> VehicleState {
        let [x_m, y_m, yaw_rad, speed_mps, steering_rad, yaw_rate_radps, slip_rad] = v;
        VehicleState {
            x_m,
            y_m,
            yaw_rad,
            speed_mps,
            steering_rad,
            yaw_rate_radps,
            slip_rad,
        }
    }

    /// Body-frame velocity `(v_x, v_y)` (m/s).
    pub fn body_velocity(&self) -> (f64, f64) {
        (
            self.speed_mps * self.slip_rad.cos(),
            self.speed_mps * self.slip_rad.sin(),
        )
    }
}

/// The car model: parameters plus powertrain tables.
#[derive(Debug, Clone)]
pub struct Vehicle {
    params: VehicleParams,
    powertrain: Powertrain,
}

impl Vehicle {
    /// A vehicle with the given parameters.
    ///
    /// # Errors
    /// [`crate::Error::InvalidParameter`] for non-positive lengths, limits or
    /// a lag outside (0, 1].
    pub fn new(params: VehicleParams) -> Result<Vehicle> {
        require_positive("l_front_m", params.l_front_m)?;
        require_positive("l_rear_m", params.l_rear_m)?;
        require_positive("max_steering_rad", params.max_steering_rad)?;
        require_positive("max_lateral_accel_mps2", params.max_lateral_accel_mps2)?;
        crate::error::require_probability("steering_lag_per_10ms", params.steering_lag_per_10ms)?;
        require_positive("steering_lag_per_10ms", params.steering_lag_per_10ms)?;
        crate::error::require_probability("cornering_drag", params.cornering_drag)?;
        let f = params.footprint_m;
        if !(f[0] < 0.0 && f[1] > 0.0 && f[2] < 0.0 && f[3] > 0.0) {
            return Err(crate::Error::param(
                "footprint_m",
                "must surround the centre of mass: x_min < 0 < x_max, y_min < 0 < y_max",
            ));
        }
        Ok(Vehicle {
            params,
            powertrain: Powertrain::default(),
        })
    }

    /// The parameters.
    pub fn params(&self) -> &VehicleParams {
        &self.params
    }

    /// Terminal speed at full throttle (m/s): a step may pass it by at most
    /// one step's acceleration.
    pub fn top_speed_mps(&self) -> f64 {
        self.powertrain.top_speed
    }

    /// Advances `state` by `dt_s` under normalised `steering` and `motor`
    /// commands (both clipped to [-1, 1]).
    pub fn step(&self, state: &mut VehicleState, steering: f64, motor: f64, dt_s: f64) {
        let p = &self.params;
        let target = -steering.clamp(-1.0, 1.0) * p.max_steering_rad;
        let gain = 1.0 - (1.0 - p.steering_lag_per_10ms).powf(dt_s / 0.01);
        state.steering_rad += gain * (target - state.steering_rad);

        let wheelbase = p.l_front_m + p.l_rear_m;
        let v = state.speed_mps;
        let k0 = state.steering_rad.tan() / wheelbase;
        let x = k0.abs() * v * v;
        let sat = (1.0 + (x / p.max_lateral_accel_mps2).powi(4)).powf(0.25);
        let lat_frac = (x / sat) / p.max_lateral_accel_mps2;
        let a = self.powertrain.accel(v, motor, lat_frac, p.cornering_drag);
        let v_new = (v + a * dt_s).max(0.0);
        // Curvature at the new speed (semi-implicit).
        let x_new = k0.abs() * v_new * v_new;
        let k = k0 / (1.0 + (x_new / p.max_lateral_accel_mps2).powi(4)).powf(0.25);
        let omega = v_new * k;
        let beta = (p.l_rear_m * k).atan();
        state.speed_mps = v_new;
        state.yaw_rate_radps = omega;
        state.slip_rad = beta;
        state.yaw_rad = wrap_angle(state.yaw_rad + omega * dt_s);
        let heading = state.yaw_rad + beta;
        state.x_m += v_new * dt_s * heading.cos();
        state.y_m += v_new * dt_s * heading.sin();
    }

    /// Intervals `(nx, ny)` of the footprint's sample lattice at
    /// `spacing_m` ([`footprint_points`](Vehicle::footprint_points) gives
    /// `(nx + 1) (ny + 1)` points; saturating for a tiny spacing).
    pub fn footprint_intervals(&self, spacing_m: f64) -> (usize, usize) {
        let [x0, x1, y0, y1] = self.params.footprint_m;
        let n = |extent: f64| (extent / spacing_m).ceil().max(1.0) as usize;
        (n(x1 - x0), n(y1 - y0))
    }

    /// World coordinates of points covering the footprint of a car at
    /// `state`, spaced at most `spacing_m` apart (boundary and interior).
    pub fn footprint_points(&self, state: &VehicleState, spacing_m: f64, out: &mut Vec<[f64; 2]>) {
        out.clear();
        let [x0, x1, y0, y1] = self.params.footprint_m;
        let (nx, ny) = self.footprint_intervals(spacing_m);
        let (c, s) = (state.yaw_rad.cos(), state.yaw_rad.sin());
        for i in 0..=nx {
            let bx = x0 + (x1 - x0) * i as f64 / nx as f64;
            for j in 0..=ny {
                let by = y0 + (y1 - y0) * j as f64 / ny as f64;
                out.push([state.x_m + c * bx - s * by, state.y_m + s * bx + c * by]);
            }
        }
    }

    /// Distance from the centre of mass to the farthest footprint corner (m).
    pub fn footprint_radius_m(&self) -> f64 {
        let [x0, x1, y0, y1] = self.params.footprint_m;
        let fx = x0.abs().max(x1);
        let fy = y0.abs().max(y1);
        (fx * fx + fy * fy).sqrt()
    }
}

/// Wraps an angle to [-pi, pi).
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    (a + PI).rem_euclid(TAU) - PI
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn speed_table_reproduces_samples() {
        let t = SpeedTable::from_curve(&calibration::FULL_THROTTLE);
        assert!((t.at(0.1) - 3.0).abs() < 1e-9);
        assert!((t.at(3.0) - 1.26).abs() < 1e-9);
        // Past the top speed: the last segment's (small) value.
        assert!(t.at(5.0) < 0.05);
    }

    #[test]
    fn partial_throttle_gain_is_below_one_and_increasing() {
        let p = Powertrain::default();
        let ks: Vec<f64> = p.throttle.iter().map(|t| t.2).collect();
        assert!(ks.windows(2).all(|w| w[0] < w[1]), "{ks:?}");
        assert!(ks[0] > 0.5 && ks[0] < 1.0);
    }
}
