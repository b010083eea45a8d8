//! Bayesian Hilbert Maps on the paper's two workloads: one update followed
//! by `grid()`, from a fresh map, diagonal covariance at the defaults.
//!
//! `cargo bench --bench bhm`

use criterion::measurement::WallTime;
use criterion::{criterion_group, criterion_main, BatchSize, BenchmarkGroup, Criterion};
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
    let fresh = Bhm::new(spec, config).expect("valid config");
    g.bench_function(name, |b| {
        b.iter_batched(
            || fresh.clone(),
            |mut bhm| {
                bhm.update(points.view(), labels.view())
                    .expect("valid input");
                black_box(bhm.grid())
            },
            BatchSize::SmallInput,
        )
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
}

criterion_group!(benches, bhm);
criterion_main!(benches);
