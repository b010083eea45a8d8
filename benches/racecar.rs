//! Race-car simulator throughput: one 1080-beam LiDAR scan, and one full env
//! step (dynamics, collision check, fresh scan with noise, reward), on one
//! core. Criterion reports elements (scans / steps) per second.
//!
//! `cargo bench --bench racecar`

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use spikemap::envs::racecar::*;
use spikemap::geometry::Pose;
use std::hint::black_box;
use std::path::Path;

fn tracks() -> Vec<Track> {
    let mut out = vec![procedural::generate(0, &ProceduralParams::default()).unwrap()];
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/tracks");
    for name in ["austria", "berlin", "treitlstrasse"] {
        let yaml = dir.join(format!("{name}.yaml"));
        if yaml.is_file() {
            out.push(mapfile::load_map_yaml(&yaml, Pose::default()).unwrap());
        }
    }
    out
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("racecar");
    g.throughput(Throughput::Elements(1));
    for track in tracks() {
        let name = track.name().to_string();
        let lidar = Lidar::new(LidarParams::default()).unwrap();
        let start = track.start();
        let mut out = Vec::new();
        g.bench_function(format!("scan_1080/{name}"), |b| {
            b.iter(|| {
                lidar.cast_exact(&track, black_box(start), false, &mut out);
                black_box(out[0])
            })
        });
        let mut car = RaceCar::new(
            track,
            VehicleParams::default(),
            LidarParams::default(),
            RaceCarConfig::default(),
            0,
        )
        .unwrap();
        g.bench_function(format!("step/{name}"), |b| {
            b.iter(|| {
                let o = car.step(black_box(0.05), black_box(0.3)).unwrap();
                if o.terminated || o.truncated {
                    car.reset(None, StartMode::Grid).unwrap();
                }
                black_box(o.reward.total())
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
