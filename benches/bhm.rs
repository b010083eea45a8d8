//! Bayesian Hilbert Maps on the paper's two workloads: one update followed
//! by `grid()` on a map that keeps being updated. Diagonal covariance at the
//! defaults, full covariance on the small world, and the 6 m length-scale
//! reading.
//!
//! `cargo bench --bench bhm`

use criterion::measurement::WallTime;
use criterion::{criterion_group, criterion_main, BenchmarkGroup, Criterion};
use spikemap::geometry::{GridSpec, Scan};
use spikemap::mapper::{Bhm, BhmConfig, Mapper};
use spikemap::scene::workloads;
use std::hint::black_box;

fn bench_workload(
    g: &mut BenchmarkGroup<WallTime>,
    name: &str,
    (spec, scan): (GridSpec, Scan),
    config: BhmConfig,
) {
    let (points, labels) = scan.points();
    // One map updated again and again, as in an RL episode (the cost of an
    // update does not depend on what the map already holds).
    let mut bhm = Bhm::new(spec, config).expect("valid config");
    g.bench_function(name, |b| {
        b.iter(|| {
            bhm.update(points.view(), labels.view())
                .expect("valid input");
            black_box(bhm.grid())
        })
    });
}

fn bhm(c: &mut Criterion) {
    let d = BhmConfig::default();
    let mut g = c.benchmark_group("bhm_diag");
    bench_workload(&mut g, "mars_explorer", workloads::mars_explorer(), d);
    bench_workload(&mut g, "race_car", workloads::race_car(), d);
    g.finish();
    // Full covariance on the MarsExplorer world (1600 hinges).
    let full = BhmConfig {
        full_covariance: true,
        ..d
    };
    let mut g = c.benchmark_group("bhm_full");
    g.sample_size(10);
    bench_workload(&mut g, "mars_explorer", workloads::mars_explorer(), full);
    g.finish();
    // The race-car reading "length scale 6 m" (gamma = 1/72): ~6000
    // features per point instead of ~16.
    let mut g = c.benchmark_group("bhm_diag_length_scale_6m");
    g.sample_size(10);
    let ls6 = BhmConfig::from_length_scale(6.0);
    bench_workload(&mut g, "race_car", workloads::race_car(), ls6);
    g.finish();
}

criterion_group!(benches, bhm);
criterion_main!(benches);
