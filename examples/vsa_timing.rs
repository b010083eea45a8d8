//! Per-phase timings of exact VSA-OGM on the benchmark workloads, in process
//! CPU time as well as wall time: on a shared machine the wall time of a
//! criterion run includes waiting for the CPU, CPU time does not.
//!
//! `RAYON_NUM_THREADS=1 cargo run --release --example vsa_timing`
//!
//! (an argument, e.g. `mars`, keeps only the lines whose name contains it).
//! Each line is the fastest of a few batches (CPU time has 10 ms ticks, so
//! batches last at least ~100 ms).

use spikemap::mapper::{entropy_decode, Mapper, VsaOgm, VsaOgmConfig};
use spikemap::scene::workloads;
use std::time::Instant;

/// User + system CPU time of this process in ms (10 ms ticks on Linux;
/// `None` elsewhere).
fn cpu_ms() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let fields: Vec<&str> = stat.rsplit(')').next()?.split_whitespace().collect();
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    Some((utime + stime) * 10.0)
}

/// Batches per measurement; the figures printed are the per-iteration CPU
/// and wall times of the fastest batch (least disturbed by other load).
const BATCHES: usize = 5;

fn time<F: FnMut()>(name: &str, iterations: usize, mut f: F) {
    // An optional argument keeps only the lines whose name contains it.
    if let Some(filter) = std::env::args().nth(1) {
        if !name.contains(filter.as_str()) {
            return;
        }
    }
    let (mut best_cpu, mut best_wall) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..BATCHES {
        let (c0, t0) = (cpu_ms(), Instant::now());
        for _ in 0..iterations {
            f();
        }
        let wall = t0.elapsed().as_secs_f64() * 1e3 / iterations as f64;
        best_wall = best_wall.min(wall);
        if let (Some(a), Some(b)) = (c0, cpu_ms()) {
            best_cpu = best_cpu.min((b - a) / iterations as f64);
        }
    }
    if best_cpu.is_finite() {
        println!("{name:38} cpu {best_cpu:9.3} ms   wall {best_wall:9.3} ms");
    } else {
        println!("{name:38} wall {best_wall:9.3} ms");
    }
}

fn main() {
    let (mars_spec, mars_scan) = workloads::mars_explorer();
    let mut mars = VsaOgm::new(mars_spec, VsaOgmConfig::default()).expect("valid config");
    let (race_spec, race_scan) = workloads::race_car();
    let race_cfg = VsaOgmConfig::race_car();
    let mut race = VsaOgm::new(race_spec, race_cfg).expect("valid config");
    println!("threads: {}", rayon::current_num_threads());

    time("mars: update_scan", 400, || {
        mars.reset();
        mars.update_scan(&mars_scan).expect("valid scan");
    });
    time("mars: update_scan + heatmaps", 400, || {
        mars.reset();
        mars.update_scan(&mars_scan).expect("valid scan");
        mars.heatmaps();
    });
    time("mars: update_scan + grid", 400, || {
        mars.reset();
        mars.update_scan(&mars_scan).expect("valid scan");
        mars.grid();
    });
    mars.reset();
    mars.update_scan(&mars_scan).expect("valid scan");
    let fresh = mars.clone();
    time("mars: clone (for the next line)", 400, || {
        std::hint::black_box(fresh.clone());
    });
    time("mars: clone + heatmaps of 8 stale tiles", 400, || {
        std::hint::black_box(fresh.clone().heatmaps());
    });
    let h = mars.heatmaps();
    time("mars: entropy_decode", 400, || {
        entropy_decode(h.occupied.view(), h.empty.view(), 1, 1);
    });

    time("race car: update_scan", 10, || {
        race.reset();
        race.update_scan(&race_scan).expect("valid scan");
    });
    time("race car: update_scan + grid", 10, || {
        race.reset();
        race.update_scan(&race_scan).expect("valid scan");
        race.grid();
    });
    let (points, labels) = race_scan.points();
    time("race car: update (flattened points)", 1, || {
        race.reset();
        race.update(points.view(), labels.view())
            .expect("valid points");
    });
}
