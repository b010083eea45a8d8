//! Exact VSA-OGM on the paper's two workloads: one scan update followed by
//! `grid()` on a reset mapper (the per-step cost inside an RL loop).
//!
//! `cargo bench --bench vsa`

use criterion::{criterion_group, criterion_main, Criterion};
use spikemap::mapper::{Mapper, VsaOgm, VsaOgmConfig};
use spikemap::scene::workloads;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let (mars_spec, mars_scan) = workloads::mars_explorer();
    let mut mars = VsaOgm::new(mars_spec, VsaOgmConfig::default()).expect("valid config");
    let (race_spec, race_scan) = workloads::race_car();
    let race_cfg = VsaOgmConfig::race_car();
    let mut race = VsaOgm::new(race_spec, race_cfg).expect("valid config");
    let (race_pts, race_labels) = race_scan.points();

    let mut g = c.benchmark_group("vsa_ogm");
    g.bench_function("mars_explorer/update_scan+grid", |b| {
        b.iter(|| {
            mars.reset();
            mars.update_scan(black_box(&mars_scan)).expect("valid scan");
            black_box(mars.grid())
        })
    });
    g.sample_size(20);
    g.bench_function("race_car/update_scan+grid", |b| {
        b.iter(|| {
            race.reset();
            race.update_scan(black_box(&race_scan)).expect("valid scan");
            black_box(race.grid())
        })
    });
    g.bench_function("race_car/update_scan", |b| {
        b.iter(|| {
            race.reset();
            black_box(race.update_scan(black_box(&race_scan)).expect("valid scan"))
        })
    });
    g.sample_size(10);
    g.bench_function("race_car/update(flattened points)+grid", |b| {
        b.iter(|| {
            race.reset();
            race.update(race_pts.view(), race_labels.view())
                .expect("valid points");
            black_box(race.grid())
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
