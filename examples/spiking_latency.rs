//! Latency of the spiking VSA-OGM mapper (closed-form path) on the paper's
//! two workloads: one scan update of a fresh map followed by `grid()`.
//! Prints a Markdown table with spikes and synaptic events per update.
//!
//! `cargo run --release --example spiking_latency [-- REPEATS]`

use spikemap::mapper::{Mapper, SpikingVsaOgm, SpikingVsaOgmConfig, VsaOgmConfig};
use spikemap::scene::workloads;
use std::time::Instant;

fn main() {
    let repeats: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(20);
    let (mars_spec, mars_scan) = workloads::mars_explorer();
    let (race_spec, race_scan) = workloads::race_car();
    let race_cfg = VsaOgmConfig::race_car();
    let cases = [
        (
            "MarsExplorer (64 pts, D 4096, 4x4 tiles)",
            mars_spec,
            mars_scan,
            VsaOgmConfig::default(),
            repeats,
        ),
        (
            "race car (22680 pts, D 10000, 8x8 tiles)",
            race_spec,
            race_scan,
            race_cfg,
            repeats.div_ceil(4),
        ),
    ];
    println!("| workload | median ms (update + grid) | spikes / update | synaptic events / update | events / s |");
    println!("|---|---|---|---|---|");
    for (name, spec, scan, cfg, n) in cases {
        let mut m =
            SpikingVsaOgm::new(spec, SpikingVsaOgmConfig::from_exact(cfg)).expect("valid config");
        let mut times = Vec::new();
        let mut updates = Vec::new();
        for _ in 0..n {
            m.reset();
            let t0 = Instant::now();
            m.update_scan(&scan).expect("valid scan");
            updates.push(t0.elapsed().as_secs_f64());
            std::hint::black_box(m.grid());
            times.push(t0.elapsed().as_secs_f64());
        }
        times.sort_by(f64::total_cmp);
        updates.sort_by(f64::total_cmp);
        let med = times[times.len() / 2];
        let med_update = updates[updates.len() / 2];
        let s = m.stats();
        let spikes = s.update_spikes + s.readout_spikes;
        let events = s.update_events + s.readout_events;
        println!(
            "| {name} | {:.2} ({:.2} update) | {spikes} | {events} | {:.3e} |",
            med * 1e3,
            med_update * 1e3,
            events as f64 / med
        );
    }
}
