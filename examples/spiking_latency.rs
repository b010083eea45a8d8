//! Latency of the spiking VSA-OGM mapper on the event-driven engine for the
//! paper's two workloads: one scan update of a fresh map followed by
//! `grid()`, next to the exact mapper in the same run. Prints a Markdown
//! table with the spikes and synaptic events the engine counted.
//!
//! `cargo run --release --example spiking_latency [-- REPEATS [mars|race]]`

use spikemap::geometry::{GridSpec, Scan};
use spikemap::mapper::{Mapper, SpikingVsaOgm, SpikingVsaOgmConfig, VsaOgm, VsaOgmConfig};
use spikemap::scene::workloads;
use std::time::Instant;

/// Median seconds of `reset + update_scan + grid` and of the update alone.
fn time(m: &mut dyn Mapper, scan: &Scan, n: usize) -> (f64, f64) {
    let mut times = Vec::new();
    let mut updates = Vec::new();
    for _ in 0..n {
        m.reset();
        let t0 = Instant::now();
        m.update_scan(scan).expect("valid scan");
        updates.push(t0.elapsed().as_secs_f64());
        std::hint::black_box(m.grid());
        times.push(t0.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    updates.sort_by(f64::total_cmp);
    (times[times.len() / 2], updates[updates.len() / 2])
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let repeats: usize = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(20);
    let only = args.get(2).cloned();
    let (mars_spec, mars_scan) = workloads::mars_explorer();
    let cases: Vec<(&str, GridSpec, Scan, VsaOgmConfig, usize)> = vec![
        (
            "mars",
            mars_spec,
            mars_scan,
            VsaOgmConfig::default(),
            repeats,
        ),
        {
            let (race_spec, race_scan) = workloads::race_car();
            (
                "race",
                race_spec,
                race_scan,
                VsaOgmConfig::race_car(),
                repeats.div_ceil(4),
            )
        },
    ];
    println!("| workload | spiking ms (update + grid) | exact ms | ratio | spikes / update | events / update | events / s |");
    println!("|---|---|---|---|---|---|---|");
    for (name, spec, scan, cfg, n) in cases {
        if only.as_deref().is_some_and(|o| o != name) {
            continue;
        }
        let mut spk =
            SpikingVsaOgm::new(spec, SpikingVsaOgmConfig::from_exact(cfg)).expect("valid config");
        let mut exact = VsaOgm::new(spec, cfg).expect("valid config");
        let (t_spk, t_upd) = time(&mut spk, &scan, n);
        let (t_exact, _) = time(&mut exact, &scan, n);
        let s = spk.stats();
        let spikes = s.update_spikes + s.readout_spikes;
        let events = s.update_events + s.readout_events;
        println!(
            "| {name} ({} pts) | {:.2} ({:.2} update) | {:.3} | {:.0} | {spikes} | {events} | {:.3e} |",
            scan.points().1.len(),
            t_spk * 1e3,
            t_upd * 1e3,
            t_exact * 1e3,
            t_spk / t_exact,
            events as f64 / t_spk
        );
    }
}
