//! Race-car env: LiDAR exactness, noise, laps, collisions, episode ends,
//! determinism, and (when `../shared/data/tracks` exists) the real maps.

use spikemap::envs::racecar::*;
use spikemap::geometry::Pose;
use spikemap::rng::Rng;
use std::path::PathBuf;

/// A rectangular ring: free cells 1..39 x 1..29 minus the block 8..32 x 8..22,
/// 0.1 m cells. Walls: outside [0.1, 3.9] x [0.1, 2.9] and inside
/// [0.8, 3.2] x [0.8, 2.2].
fn ring() -> Track {
    let (w, h) = (40, 30);
    let mut mask = vec![false; w * h];
    for iy in 1..h - 1 {
        for ix in 1..w - 1 {
            let inner = (8..w - 8).contains(&ix) && (8..h - 8).contains(&iy);
            mask[iy * w + ix] = !inner;
        }
    }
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

/// Exact range from (x, y) along `theta` to the ring's walls.
fn ring_range(x: f64, y: f64, theta: f64) -> f64 {
    let (dx, dy) = (theta.cos(), theta.sin());
    // Exit from the outer box.
    let tx = if dx > 0.0 {
        (3.9 - x) / dx
    } else if dx < 0.0 {
        (0.1 - x) / dx
    } else {
        f64::INFINITY
    };
    let ty = if dy > 0.0 {
        (2.9 - y) / dy
    } else if dy < 0.0 {
        (0.1 - y) / dy
    } else {
        f64::INFINITY
    };
    let mut best = tx.min(ty);
    // Entry into the inner box (slab method).
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    for (o, d, lo, hi) in [(x, dx, 0.8, 3.2), (y, dy, 0.8, 2.2)] {
        if d.abs() < 1e-15 {
            if o < lo || o > hi {
                t1 = -1.0;
            }
        } else {
            let (a, b) = ((lo - o) / d, (hi - o) / d);
            t0 = t0.max(a.min(b));
            t1 = t1.min(a.max(b));
        }
    }
    if t1 >= t0 && t0 > 0.0 {
        best = best.min(t0);
    }
    best
}

fn exact_lidar() -> LidarParams {
    LidarParams {
        noise_frac: 0.0,
        forward_offset_m: 0.0,
        ..Default::default()
    }
}

fn car_on(track: Track, lidar: LidarParams, config: RaceCarConfig) -> RaceCar {
    RaceCar::new(track, VehicleParams::default(), lidar, config, 7).unwrap()
}

#[test]
fn lidar_ranges_are_exact_on_a_known_geometry() {
    let track = ring();
    let lidar = Lidar::new(exact_lidar()).unwrap();
    let mut out = Vec::new();
    for &(x, y, yaw) in &[
        (2.0, 0.45, 0.0),
        (0.45, 1.5, 1.0),
        (3.5, 2.55, -2.5),
        (0.3, 0.31, 0.7),
    ] {
        lidar.cast_exact(&track, Pose::new(x, y, yaw), false, &mut out);
        for (i, (&r, &a)) in out.iter().zip(lidar.angles()).enumerate() {
            let want = ring_range(x, y, yaw + a);
            assert!(
                (r - want).abs() < 1e-6,
                "pose ({x},{y},{yaw}) beam {i}: {r} vs {want}"
            );
        }
    }
}

#[test]
fn lidar_matches_a_fine_march_on_a_procedural_track() {
    let track = procedural::generate(11, &ProceduralParams::default()).unwrap();
    let lidar = Lidar::new(exact_lidar()).unwrap();
    let mut rng = Rng::new(5);
    let [x0, x1, y0, y1] = track.drivable_bounds_m();
    let mut out = Vec::new();
    let mut poses = 0;
    while poses < 15 {
        let (x, y) = (rng.uniform_range(x0, x1), rng.uniform_range(y0, y1));
        if !track.is_drivable(x, y) {
            continue;
        }
        poses += 1;
        let yaw = rng.uniform_range(-std::f64::consts::PI, std::f64::consts::PI);
        lidar.cast_exact(&track, Pose::new(x, y, yaw), false, &mut out);
        for (&r, &a) in out.iter().zip(lidar.angles()).step_by(7) {
            let (dx, dy) = ((yaw + a).cos(), (yaw + a).sin());
            let mut t = 0.0;
            while t < 15.0 && track.is_drivable(x + t * dx, y + t * dy) {
                t += 0.0005;
            }
            // No wall missed (the march may itself skip a clipped corner,
            // so it can only be longer), and the hit is a real wall.
            assert!(r <= t.min(15.0) + 0.001, "({x},{y}) beam {a}: {r} vs {t}");
            let e = 1e-6;
            assert!(r == 15.0 || !track.is_drivable(x + (r + e) * dx, y + (r + e) * dy));
            assert!(track.is_drivable(x + (r - e) * dx, y + (r - e) * dy));
        }
    }
}

#[test]
fn lidar_noise_is_uniform_within_five_percent_and_misses_read_max() {
    let track = ring();
    let exact = Lidar::new(LidarParams {
        max_range_m: 1.0,
        ..exact_lidar()
    })
    .unwrap();
    let noisy = Lidar::new(LidarParams {
        max_range_m: 1.0,
        noise_frac: 0.05,
        ..exact_lidar()
    })
    .unwrap();
    let pose = Pose::new(2.0, 0.45, 0.0);
    let (mut a, mut b) = (Vec::new(), Vec::new());
    exact.cast_exact(&track, pose, false, &mut a);
    noisy.cast_exact(&track, pose, false, &mut b);
    noisy.add_noise(&mut b, &mut Rng::new(1));
    let (mut misses, mut ratios) = (0, Vec::new());
    for (&e, &n) in a.iter().zip(&b) {
        if e >= 1.0 {
            assert_eq!(n, 1.0);
            misses += 1;
        } else {
            ratios.push(n / e);
        }
    }
    assert!(misses > 100 && ratios.len() > 100);
    assert!(ratios.iter().all(|r| (0.95..=1.05).contains(r)));
    let mean = ratios.iter().sum::<f64>() / ratios.len() as f64;
    assert!((mean - 1.0).abs() < 0.01, "mean ratio {mean}");
    // Spread over the whole band, not a constant factor.
    assert!(ratios.iter().any(|&r| r < 0.96) && ratios.iter().any(|&r| r > 1.04));
}

#[test]
fn parallel_scan_and_same_seed_give_identical_runs() {
    let run = |parallel: bool| {
        let cfg = RaceCarConfig {
            lidar_parallel: parallel,
            ..Default::default()
        };
        let t = procedural::generate(2, &ProceduralParams::default()).unwrap();
        let mut car = car_on(t, LidarParams::default(), cfg);
        let mut out = Vec::new();
        for k in 0..150 {
            car.step(0.2 * ((k as f64) * 0.05).sin(), 0.5).unwrap();
            out.extend_from_slice(car.ranges());
        }
        out
    };
    let a = run(false);
    assert_eq!(a, run(false));
    assert_eq!(a, run(true));
}

/// Cells with good clearance, sorted by progress: `(progress, x, y)`.
fn centre_cells(track: &Track) -> Vec<(f64, f64, f64)> {
    let mut cells = Vec::new();
    for iy in 0..track.height() {
        for ix in 0..track.width() {
            let (x, y) = track.cell_centre(ix, iy);
            if track.clearance_m(x, y) > 0.6 {
                if let Some(p) = track.progress_at_m(x, y) {
                    cells.push((p, x, y));
                }
            }
        }
    }
    cells.sort_by(|a, b| a.0.partial_cmp(&b.0).unwrap());
    cells
}

#[test]
fn laps_count_at_any_step_length_and_backwards_driving_undoes_them() {
    let track = procedural::generate(0, &ProceduralParams::default()).unwrap();
    let lap = track.lap_length_m();
    let cells = centre_cells(&track);
    for jump_m in [0.3, 2.0, 9.0, lap / 2.5] {
        let mut car = car_on(
            track.clone(),
            LidarParams::default(),
            RaceCarConfig::default(),
        );
        let at = |s: f64| {
            let s = s.rem_euclid(lap);
            let c = cells.iter().find(|c| c.0 >= s).unwrap_or(&cells[0]);
            Pose::new(c.1, c.2, 0.0)
        };
        let start = car.net_progress_m();
        let mut s = 0.0;
        while s < 2.0 * lap + 1.0 {
            s += jump_m;
            car.teleport(at(s)).unwrap();
        }
        let laps = car.laps();
        assert!(
            (laps - (s / lap)).abs() < 0.03 + 0.6 / lap,
            "jump {jump_m}: {laps} vs {}",
            s / lap
        );
        assert!(laps > 2.0 && start == 0.0);
        // Back over the line twice: net progress returns to about zero.
        while s > 0.5 {
            s -= jump_m;
            car.teleport(at(s)).unwrap();
        }
        assert!(
            car.laps().abs() < 0.05,
            "jump {jump_m}: back to {}",
            car.laps()
        );
    }
}

/// Steers between the walls, towards the farthest beam ahead.
fn driver(car: &RaceCar) -> f64 {
    let (mut best, mut best_a) = (0.0, 0.0);
    let (mut left, mut right) = (f64::INFINITY, f64::INFINITY);
    for (&r, &a) in car.ranges().iter().zip(car.lidar().angles()) {
        if a.abs() < 0.7 && r > best {
            best = r;
            best_a = a;
        }
        if (0.6..2.0).contains(&a) {
            left = left.min(r);
        }
        if (-2.0..-0.6).contains(&a) {
            right = right.min(r);
        }
    }
    // Desired wheel angle: towards the open direction, away from the
    // nearer wall. Positive = left = negative steering command.
    let want = 0.4 * best_a + 0.6 * (left - right) / (left + right);
    (-want / 0.21).clamp(-1.0, 1.0)
}

#[test]
fn a_simple_driver_completes_a_lap_and_the_episode_terminates() {
    let track = procedural::generate(0, &ProceduralParams::default()).unwrap();
    let cfg = RaceCarConfig {
        lidar_every_n_steps: 4,
        ..Default::default()
    };
    let mut car = car_on(
        track,
        LidarParams {
            noise_frac: 0.0,
            ..Default::default()
        },
        cfg,
    );
    let mut total = 0.0;
    let mut steps = 0;
    loop {
        let steer = driver(&car);
        let o = car.step(steer, 0.35).unwrap();
        total += o.reward.total();
        steps += 1;
        assert!(
            !o.collision,
            "collided after {steps} steps at laps {}",
            car.laps()
        );
        if o.terminated || o.truncated {
            assert!(o.terminated && !o.truncated);
            break;
        }
    }
    assert!(car.laps() >= 1.0 && car.laps() < 1.01);
    let lap_time = steps as f64 * 0.01;
    assert!(
        lap_time > car.track().lap_length_m() / 3.9,
        "impossibly fast lap: {lap_time} s"
    );
    assert!(
        total / steps as f64 > 0.5,
        "mean reward {}",
        total / steps as f64
    );
}

#[test]
fn collisions_end_episodes_or_stop_the_car() {
    let track = ring();
    // Drive straight along the bottom straight into the right wall.
    let mut car = car_on(
        track.clone(),
        LidarParams::default(),
        RaceCarConfig::default(),
    );
    let mut outcome = None;
    for _ in 0..1000 {
        let o = car.step(0.0, 1.0).unwrap();
        if o.terminated {
            outcome = Some(o);
            break;
        }
    }
    let o = outcome.expect("no collision");
    assert!(o.collision && o.reward.collision == -100.0);
    assert!(o.reward.total() < -90.0);
    // The front of the car (0.2065 m ahead of the centre) is at the wall (x = 3.9).
    assert!(
        (car.state().x_m + 0.2065 - 3.9).abs() < 0.06,
        "x {}",
        car.state().x_m
    );

    let cfg = RaceCarConfig {
        terminate_on_collision: false,
        ..Default::default()
    };
    let mut car = car_on(track, LidarParams::default(), cfg);
    let mut hit = false;
    for _ in 0..300 {
        let o = car.step(0.0, 1.0).unwrap();
        assert!(!o.terminated);
        hit |= o.collision;
    }
    assert!(hit && car.collided());
    assert!(car.state().x_m + 0.2065 < 3.9 + 1e-9);
    assert!(car.state().speed_mps < 0.1);
}

#[test]
fn time_limit_truncates_and_reward_terms_follow_the_paper() {
    let cfg = RaceCarConfig {
        time_limit_s: 1.0,
        ..Default::default()
    };
    let mut car = car_on(ring(), LidarParams::default(), cfg);
    let mut n = 0;
    loop {
        n += 1;
        let o = car.step(0.6, 0.0).unwrap();
        // Standing still with a large steering command.
        assert_eq!(o.reward.velocity, -1.0);
        assert!((o.reward.steering - (-0.6 / 15.0)).abs() < 1e-12);
        let want_obstacle = car.clearance_m() - 0.4;
        assert!((o.reward.obstacle - want_obstacle).abs() < 1e-12);
        if o.truncated {
            assert!(!o.terminated);
            break;
        }
    }
    assert_eq!(n, 100);
    // Small steering earns the bonus; speed earns v / 3.5.
    let mut car = car_on(ring(), LidarParams::default(), RaceCarConfig::default());
    let mut o = car.step(0.3, 1.0).unwrap();
    for _ in 0..20 {
        o = car.step(-0.3, 1.0).unwrap();
    }
    assert_eq!(o.reward.steering, 0.1);
    let (vx, vy) = car.state().body_velocity();
    assert!((o.reward.velocity - (vx * vx + vy * vy).sqrt() / 3.5).abs() < 1e-12);
    assert!(car.step(f64::NAN, 0.0).is_err());
}

#[test]
fn random_starts_are_on_track_and_face_forwards() {
    let track = procedural::generate(1, &ProceduralParams::default()).unwrap();
    let mut car = car_on(track, LidarParams::default(), RaceCarConfig::default());
    for seed in 0..10 {
        car.reset(Some(seed), StartMode::Random).unwrap();
        let p = car.pose();
        assert!(car.track().clearance_m(p.x_m, p.y_m) >= 0.5);
        // Rolling forwards increases progress.
        for _ in 0..50 {
            car.step(0.0, 0.5).unwrap();
        }
        assert!(
            car.net_progress_m() > 0.1,
            "seed {seed}: {}",
            car.net_progress_m()
        );
    }
}

fn tracks_dir() -> Option<PathBuf> {
    let d = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/tracks");
    d.is_dir().then_some(d)
}

#[test]
fn racecar_gym_maps_load_with_the_documented_geometry() {
    let Some(dir) = tracks_dir() else {
        eprintln!("skipped: ../shared/data/tracks not found");
        return;
    };
    // (name, drivable area m^2, shortest lap m, clearance at (0, 0) m),
    // from the tracks README.
    let table = [
        ("austria", 176.7, 87.4, 0.65),
        ("barcelona", 437.0, 226.3, 0.85),
        ("berlin", 269.9, 55.4, 2.03),
        ("circle_ccw", 94.0, 48.5, 0.59),
        ("circle_cw", 94.0, 48.5, 0.59),
        ("columbia", 274.1, 69.4, 1.69),
        ("gbr", 372.2, 192.8, 0.80),
        ("montreal", 237.5, 43.1, 1.27),
        ("plechaty", 134.3, 19.8, 1.68),
        ("torino", 133.6, 47.2, 0.95),
        ("treitlstrasse", 91.6, 55.0, 0.60),
        ("treitlstrasse_v2", 84.5, 55.0, 0.60),
    ];
    for (name, area, shortest, clearance) in table {
        let yaw = if name == "circle_ccw" {
            std::f64::consts::PI
        } else {
            0.0
        };
        let t = mapfile::load_map_yaml(&dir.join(format!("{name}.yaml")), Pose::new(0.0, 0.0, yaw))
            .unwrap();
        assert!(
            (t.drivable_area_m2() - area).abs() < 0.1,
            "{name}: area {}",
            t.drivable_area_m2()
        );
        let lap = t.lap_length_m();
        assert!(
            lap > shortest * 0.99 && lap < shortest * 1.1,
            "{name}: lap {lap} vs {shortest}"
        );
        assert!(
            (t.clearance_m(0.0, 0.0) - clearance).abs() < 0.06,
            "{name}: clearance {}",
            t.clearance_m(0.0, 0.0)
        );
    }
}

#[test]
fn missing_or_malformed_maps_are_typed_errors() {
    let r = mapfile::load_map_yaml(std::path::Path::new("/no/such/map.yaml"), Pose::default());
    assert!(matches!(r, Err(spikemap::Error::Io(_))));
    let dir = std::env::temp_dir().join(format!("spikemap-racecar-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let yaml = dir.join("m.yaml");
    std::fs::write(&yaml, "image: m.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n").unwrap();
    std::fs::write(dir.join("m.pgm"), b"P5 2 2 255\n\x00").unwrap();
    assert!(matches!(
        mapfile::load_map_yaml(&yaml, Pose::default()),
        Err(spikemap::Error::InvalidParameter { .. })
    ));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn interleaved_parallel_and_one_by_one_marches_agree_bit_for_bit() {
    let track = procedural::generate(5, &ProceduralParams::default()).unwrap();
    let lidar = Lidar::new(exact_lidar()).unwrap();
    let mut rng = Rng::new(9);
    let [x0, x1, y0, y1] = track.drivable_bounds_m();
    let (mut a, mut b, mut c) = (Vec::new(), Vec::new(), Vec::new());
    let mut n = 0;
    while n < 30 {
        let (x, y) = (rng.uniform_range(x0, x1), rng.uniform_range(y0, y1));
        if !track.is_drivable(x, y) {
            continue;
        }
        n += 1;
        let pose = Pose::new(x, y, rng.uniform_range(-3.0, 3.0));
        lidar.cast_exact(&track, pose, false, &mut a);
        lidar.cast_exact(&track, pose, true, &mut b);
        lidar.cast_exact_one_by_one(&track, pose, &mut c);
        assert_eq!(a, c);
        assert_eq!(b, c);
    }
}

#[test]
fn a_restored_episode_goes_on_as_the_original() {
    let noisy = RaceCarConfig {
        pose_noise_std: 0.05,
        velocity_noise_std: 0.05,
        ..RaceCarConfig::default()
    };
    let lidar = LidarParams::default(); // with its range noise
    let mut a = car_on(ring(), lidar.clone(), noisy.clone());
    for k in 0..37 {
        a.step(0.3 * ((k % 5) as f64 - 2.0), 0.5).unwrap();
    }
    let mut b = car_on(ring(), lidar, noisy);
    b.reset(Some(123), StartMode::Grid).unwrap();
    b.restore_episode(&a.episode()).unwrap();
    assert_eq!(b.episode(), a.episode());
    for k in 0..50 {
        let (s, m) = (0.2 * ((k % 3) as f64 - 1.0), 0.7);
        assert_eq!(a.step(s, m).unwrap(), b.step(s, m).unwrap());
        assert_eq!(a.observed_pose(), b.observed_pose());
        assert_eq!(a.ranges(), b.ranges());
    }
}

#[test]
fn an_unreachable_episode_state_is_refused_and_changes_nothing() {
    let mut car = car_on(ring(), exact_lidar(), RaceCarConfig::default());
    car.step(0.0, 0.5).unwrap();
    let before = car.episode();
    let mut bad = Vec::new();
    let mut e = before.clone();
    e.ranges_m.pop();
    bad.push(e);
    let mut e = before.clone();
    e.vehicle.x_m = f64::NAN;
    bad.push(e);
    let mut e = before.clone();
    e.vehicle.speed_mps = -1.0;
    bad.push(e);
    let mut e = before.clone();
    e.rng_state = [0; 4];
    bad.push(e);
    let mut e = before.clone();
    e.ranges_m[0] = 1e9;
    bad.push(e);
    // Beyond what the dynamics reach (a huge speed makes the reward infinite).
    for (field, value) in [(3, 1e300), (4, 1.0), (5, 1e300), (6, -2.0)] {
        let mut e = before.clone();
        let v = &mut e.vehicle;
        *[
            &mut v.speed_mps,
            &mut v.steering_rad,
            &mut v.yaw_rate_radps,
            &mut v.slip_rad,
        ][field - 3] = value;
        bad.push(e);
    }
    // A clock that wraps at the next step, a car or progress farther than
    // it can have gone, a progress off the track's field.
    let mut e = before.clone();
    e.steps = u64::MAX;
    bad.push(e);
    let mut e = before.clone();
    e.vehicle.x_m = 1e300;
    bad.push(e);
    let mut e = before.clone();
    e.vehicle.y_m = -1e6;
    bad.push(e);
    let mut e = before.clone();
    e.net_progress_m = 1e300;
    bad.push(e);
    let mut e = before.clone();
    e.last_progress_m = 1e6;
    bad.push(e);
    // Every state of a hard drive (full throttle, full lock, into the walls)
    // is one an episode reaches.
    let stay = RaceCarConfig {
        terminate_on_collision: false,
        ..RaceCarConfig::default()
    };
    let mut wild = car_on(ring(), exact_lidar(), stay.clone());
    let mut other = car_on(ring(), exact_lidar(), stay);
    for k in 0..400 {
        let steer = if (k / 50) % 2 == 0 { 1.0 } else { -1.0 };
        wild.step(steer, 1.0).unwrap();
        other.restore_episode(&wild.episode()).unwrap();
    }
    for e in bad {
        assert!(car.restore_episode(&e).is_err());
        assert_eq!(car.episode(), before);
    }
}

#[test]
fn a_map_much_finer_than_the_car_is_refused_when_the_car_is_made() {
    // The ring's mask at other cell sizes (start pose scaled with it).
    let scaled = |res: f64| {
        let base = ring();
        let (w, h) = (base.width(), base.height());
        let mask: Vec<bool> = base.wall_cells().iter().map(|&c| c == 0).collect();
        let s = res / 0.1;
        Track::from_mask(
            "ring",
            &mask,
            w,
            h,
            res,
            [0.0, 0.0],
            Pose::new(2.0 * s, 0.45 * s, 0.0),
        )
        .unwrap()
    };
    let car = |res: f64| {
        RaceCar::new(
            scaled(res),
            VehicleParams::default(),
            exact_lidar(),
            RaceCarConfig::default(),
            7,
        )
    };
    // (0.46 / (r / 2) + 1) (0.29 / (r / 2) + 1) footprint samples a step.
    assert!(car(0.001).is_ok());
    let (nx, ny) = Vehicle::new(VehicleParams::default())
        .unwrap()
        .footprint_intervals(0.0005 / 2.0);
    assert!((nx + 1) * (ny + 1) > MAX_FOOTPRINT_SAMPLES);
    match car(0.0005) {
        Err(spikemap::Error::InvalidParameter {
            name: "resolution",
            reason,
        }) => {
            assert!(
                reason.contains(&MAX_FOOTPRINT_SAMPLES.to_string()),
                "{reason}"
            )
        }
        other => panic!("expected a resolution error, got {:?}", other.map(|_| ())),
    }
}
