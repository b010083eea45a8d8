//! Timings of the exact VSA-OGM query (tile heatmaps from memories) on the
//! two benchmark workloads, in process CPU time and wall time:
//!
//! `RAYON_NUM_THREADS=1 cargo run --release --example vsa_query_timing`
//!
//! After `update_scan` of the workload's scan, a line times
//! `invalidate_heatmaps` + `heatmaps` (the query of every touched tile and
//! class, and assembling the two world heatmaps). Figures are per
//! iteration of the fastest of a few batches.
//! An optional argument `mars` or `race` runs only that workload.

use spikemap::geometry::Scan;
use spikemap::mapper::{Mapper, VsaOgm, VsaOgmConfig};
use spikemap::scene::workloads;
use std::time::Instant;

/// User + system CPU time of this process in ms (10 ms ticks on Linux).
fn cpu_ms() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let fields: Vec<&str> = stat.rsplit(')').next()?.split_whitespace().collect();
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    Some((utime + stime) * 10.0)
}

fn time<F: FnMut()>(name: &str, iterations: usize, mut f: F) -> f64 {
    let (mut best_cpu, mut best_wall) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..7 {
        let (c0, t0) = (cpu_ms(), Instant::now());
        for _ in 0..iterations {
            f();
        }
        best_wall = best_wall.min(t0.elapsed().as_secs_f64() * 1e3 / iterations as f64);
        if let (Some(a), Some(b)) = (c0, cpu_ms()) {
            best_cpu = best_cpu.min((b - a) / iterations as f64);
        }
    }
    println!("{name:44} cpu {best_cpu:9.4} ms   wall {best_wall:9.4} ms");
    best_wall
}

fn report(name: &str, mapper: &mut VsaOgm, scan: &Scan, iterations: usize) {
    mapper.reset();
    mapper.update_scan(scan).expect("valid scan");
    time(
        &format!("{name}: query (all touched tiles)"),
        iterations,
        || {
            mapper.invalidate_heatmaps();
            std::hint::black_box(mapper.heatmaps());
        },
    );
}

fn main() {
    println!("threads: {}", rayon::current_num_threads());
    // An optional argument `mars` or `race` runs only that workload.
    let only = std::env::args().nth(1).unwrap_or_default();
    let (mars_spec, mars_scan) = workloads::mars_explorer();
    let mut mars = VsaOgm::new(mars_spec, VsaOgmConfig::default()).expect("valid config");
    if only != "race" {
        report("mars (8 tile-classes)", &mut mars, &mars_scan, 400);
    }
    if only == "mars" {
        return;
    }
    let (race_spec, race_scan) = workloads::race_car();
    let race_cfg = VsaOgmConfig::race_car();
    let mut race = VsaOgm::new(race_spec, race_cfg).expect("valid config");
    report("race car", &mut race, &race_scan, 20);
}
