//! The bicycle model against racecar_gym's measured curves (reference notes,
//! section 2.3): every tabulated value within 10%.

use spikemap::envs::racecar::vehicle::calibration;
use spikemap::envs::racecar::{Vehicle, VehicleParams, VehicleState};

const DT: f64 = 0.01;

fn car() -> Vehicle {
    Vehicle::new(VehicleParams::default()).unwrap()
}

/// Speeds at the given times (s) under constant commands from `start`.
fn speeds_at(start: VehicleState, steer: f64, motor: f64, times: &[f64]) -> Vec<f64> {
    let v = car();
    let mut s = start;
    let mut out = Vec::new();
    let mut step = 0usize;
    for &t in times {
        let n = (t / DT).round() as usize;
        while step < n {
            v.step(&mut s, steer, motor, DT);
            step += 1;
        }
        out.push(s.speed_mps);
    }
    out
}

fn within(got: f64, want: f64, rel: f64, what: &str) {
    let tol = rel * want.abs().max(0.2);
    assert!(
        (got - want).abs() <= tol,
        "{what}: got {got:.3}, want {want:.3} +- {tol:.3}"
    );
}

fn moving(speed: f64) -> VehicleState {
    VehicleState {
        speed_mps: speed,
        ..Default::default()
    }
}

#[test]
fn full_throttle_from_rest_and_top_speed() {
    let times: Vec<f64> = calibration::FULL_THROTTLE.iter().map(|s| s.0).collect();
    let got = speeds_at(VehicleState::default(), 0.0, 1.0, &times);
    for (g, &(t, want)) in got.iter().zip(&calibration::FULL_THROTTLE) {
        within(*g, want, 0.10, &format!("full throttle at {t} s"));
    }
    let top = speeds_at(VehicleState::default(), 0.0, 1.0, &[10.0])[0];
    within(top, 3.78, 0.10, "top speed");
    assert!(top <= 3.9, "top speed {top}");
}

#[test]
fn partial_throttle_terminal_and_one_second_speeds() {
    for &(u, terminal, at_1s) in &calibration::PARTIAL {
        let got = speeds_at(VehicleState::default(), 0.0, u, &[1.0, 10.0]);
        within(got[0], at_1s, 0.10, &format!("motor {u} at 1 s"));
        within(got[1], terminal, 0.10, &format!("motor {u} terminal"));
    }
}

#[test]
fn coasting_and_braking_from_top_speed() {
    let times: Vec<f64> = calibration::COAST.iter().map(|s| s.0).collect();
    let got = speeds_at(moving(3.78), 0.0, 0.0, &times);
    for (g, &(t, want)) in got.iter().zip(&calibration::COAST) {
        within(*g, want, 0.10, &format!("coasting at {t} s"));
    }
    let times: Vec<f64> = calibration::BRAKE.iter().map(|s| s.0).collect();
    let got = speeds_at(moving(3.78), 0.0, -1.0, &times);
    for (g, &(t, want)) in got.iter().zip(&calibration::BRAKE) {
        within(*g, want, 0.10, &format!("braking at {t} s"));
    }
    // Braking never reverses: the car stays at rest.
    let later = speeds_at(moving(3.78), 0.0, -1.0, &[3.0, 6.0]);
    assert_eq!(later, vec![0.0, 0.0]);
}

#[test]
fn steady_turns_understeer_as_measured() {
    let v = car();
    for &(steer, motor, speed, radius) in &calibration::TURNS {
        let mut s = VehicleState::default();
        for _ in 0..1500 {
            v.step(&mut s, steer, motor, DT);
        }
        let r = s.speed_mps / s.yaw_rate_radps.abs();
        within(
            s.speed_mps,
            speed,
            0.10,
            &format!("speed at steer {steer} motor {motor}"),
        );
        within(
            r,
            radius,
            0.10,
            &format!("radius at steer {steer} motor {motor}"),
        );
        // Steering +1 turns right: negative yaw rate.
        assert!(s.yaw_rate_radps < 0.0);
        // Understeer: wider than the kinematic L / tan(delta).
        let kin = 0.325 / (0.21 * steer).tan();
        assert!(r > kin * 1.2, "radius {r} vs kinematic {kin}");
    }
}

#[test]
fn steering_lag_is_ten_percent_per_step() {
    let v = car();
    let mut s = VehicleState::default();
    v.step(&mut s, -1.0, 0.0, DT);
    assert!((s.steering_rad - 0.021).abs() < 1e-12);
    v.step(&mut s, -1.0, 0.0, DT);
    assert!((s.steering_rad - (0.021 + 0.1 * (0.21 - 0.021))).abs() < 1e-12);
    // Commands beyond +-1 are clipped to the 0.21 rad limit.
    for _ in 0..2000 {
        v.step(&mut s, -5.0, 0.0, DT);
    }
    assert!((s.steering_rad - 0.21).abs() < 1e-9);
}

#[test]
fn rejects_bad_parameters() {
    let bad = VehicleParams {
        l_front_m: 0.0,
        ..Default::default()
    };
    assert!(Vehicle::new(bad).is_err());
    let bad = VehicleParams {
        steering_lag_per_10ms: 1.5,
        ..Default::default()
    };
    assert!(Vehicle::new(bad).is_err());
}
