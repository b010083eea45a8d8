//! Spiking VSA-OGM on the event-driven engine: the spikes follow the
//! binding rules, the counts are the engine's, fidelity against the exact
//! mapper and its dependence on the phase resolution, noise, determinism,
//! validation, persistence.

use ndarray::{Array1, Array2};
use spikemap::geometry::{GridSpec, Scan};
use spikemap::mapper::{Mapper, SpikingVsaOgm, SpikingVsaOgmConfig, VsaOgm, VsaOgmConfig};
use spikemap::metrics::{pearson, roc_auc};
use spikemap::rng::Rng;
use spikemap::scene::{workloads, Scene};
use spikemap::snn::{phase_to_position, Mode};
use spikemap_neurons::fractional_target;

fn small_spec() -> GridSpec {
    GridSpec::new([0.0, 8.0, 0.0, 8.0], 1.0).unwrap()
}

fn vsa(dim: usize, seed: u64) -> VsaOgmConfig {
    VsaOgmConfig {
        dim,
        length_scale_m: 2.0,
        tiles: 2,
        entropy_radius_cells: [1, 1],
        seed,
    }
}

fn small_config(dim: usize, p: u64) -> SpikingVsaOgmConfig {
    SpikingVsaOgmConfig {
        steps_per_cycle: p,
        readout_cycles: 3,
        points_per_cycle: 2,
        record_spikes: true,
        ..SpikingVsaOgmConfig::from_exact(vsa(dim, 7))
    }
}

fn random_points(n: usize, seed: u64, side: f64) -> (Array2<f64>, Array1<u8>) {
    let mut rng = Rng::new(seed);
    let pts = Array2::from_shape_fn((n, 2), |_| rng.uniform_range(0.0, side));
    let labels = Array1::from_shape_fn(n, |i| (i % 3 != 0) as u8);
    (pts, labels)
}

fn flat(h: &Array2<f64>) -> Vec<f64> {
    h.iter().copied().collect()
}

/// One point: the binders fire at `round(alpha signed(a_k))`, the binding
/// at the sum of the two positions, and the engine's counters say how many
/// spikes and events that took.
#[test]
fn one_point_spikes_follow_the_binding_rules() {
    let spec = small_spec();
    let cfg = small_config(64, 32);
    let mut m = SpikingVsaOgm::new(spec, cfg).unwrap();
    assert_eq!(m.network().mode(), Mode::Event);
    let pts = Array2::from_shape_vec((1, 2), vec![5.3, 2.6]).unwrap();
    m.update(pts.view(), Array1::from(vec![1u8]).view())
        .unwrap();
    let p = cfg.steps_per_cycle;
    let k = m.axes().x.len();
    let (tile, xl, yl) = m.layout().locate(5.3, 2.6).unwrap();
    let l = cfg.vsa.length_scale_m;
    let spikes = m.last_spikes().to_vec();
    let get = |name: &str| spikes.iter().find(|s| s.name == name).unwrap().clone();
    let (fx, fy, bind) = (get("frac_x"), get("frac_y"), get("bind"));
    assert_eq!((fx.ids.len(), fy.ids.len(), bind.ids.len()), (k, k, k));
    // Group = tile (class occupied), slot 0: neuron g S K + k, S = 4.
    let base = (tile * 2 * cfg.points_per_cycle * k) as u32;
    let mut tx = vec![0u64; k];
    for (&i, &s) in fx.ids.iter().zip(&fx.steps) {
        let kk = (i - base) as usize;
        let a = phase_to_position(m.axes().x[kk] / (2.0 * std::f64::consts::PI), p);
        assert_eq!(s % p, fractional_target(xl / l, a, p), "bin {kk}");
        tx[kk] = s % p;
    }
    let mut ty = vec![0u64; k];
    for (&i, &s) in fy.ids.iter().zip(&fy.steps) {
        let kk = (i - base) as usize;
        let b = phase_to_position(m.axes().y[kk] / (2.0 * std::f64::consts::PI), p);
        assert_eq!(s % p, fractional_target(yl / l, b, p), "bin {kk}");
        ty[kk] = s % p;
    }
    for (&i, &s) in bind.ids.iter().zip(&bind.steps) {
        let kk = (i - base) as usize;
        assert_eq!(s % p, (tx[kk] + ty[kk]) % p, "bin {kk}");
    }
    let st = m.stats();
    // 2 input spikes, 2K binder spikes, K binding spikes.
    assert_eq!(st.update_spikes, 2 + 3 * k as u64);
    // Inputs to 2K binders, 2K binder -> binding, 2K binding -> memory (re, im).
    assert_eq!(st.update_events, 6 * k as u64);
    // The readout: one memory spike per bin and cycle to its demodulator
    // pair, which fires its sums once to the C cells of its tile.
    let _ = m.heatmaps();
    let st = m.stats();
    let cells = (m.layout().q_x() * m.layout().q_y()) as u64;
    let (w, k) = (cfg.readout_cycles, k as u64);
    assert_eq!(get_after(&m, "memory") as u64, w * k);
    let demod = (get_after(&m, "demod_i") + get_after(&m, "demod_q")) as u64;
    // A component that sums to exactly zero stays silent.
    assert!(demod <= 2 * k && demod >= 2 * k - 2, "{demod}");
    assert_eq!(st.readout_events, 2 * w * k + demod * cells);
    let readout = get_after(&m, "readout") as u64;
    assert_eq!(st.readout_spikes, w * k + demod + readout);
}

fn get_after(m: &SpikingVsaOgm, name: &str) -> usize {
    m.last_spikes()
        .iter()
        .find(|s| s.name == name)
        .map_or(0, |s| s.ids.len())
}

/// Heatmaps follow the exact mapper closely, and fewer steps per cycle
/// (coarser phases) cost fidelity: a shortcut that ignored the spikes
/// would not depend on P.
#[test]
fn fidelity_tracks_the_exact_mapper_and_falls_with_the_phase_resolution() {
    let spec = GridSpec::new([0.0, 16.0, 0.0, 16.0], 1.0).unwrap();
    let (pts, labels) = random_points(60, 5, 16.0);
    let exact_cfg = vsa(512, 1);
    let mut exact = VsaOgm::new(spec, exact_cfg).unwrap();
    exact.update(pts.view(), labels.view()).unwrap();
    let he = exact.heatmaps();
    let mut rs = Vec::new();
    for p in [8u64, 16, 64, 256] {
        let mut spk = SpikingVsaOgm::new(
            spec,
            SpikingVsaOgmConfig {
                steps_per_cycle: p,
                ..SpikingVsaOgmConfig::from_exact(exact_cfg)
            },
        )
        .unwrap();
        assert_eq!(exact.axes(), spk.axes());
        spk.update(pts.view(), labels.view()).unwrap();
        let hs = spk.heatmaps();
        let r_occ = pearson(&flat(&he.occupied), &flat(&hs.occupied)).unwrap();
        let r_emp = pearson(&flat(&he.empty), &flat(&hs.empty)).unwrap();
        rs.push((p, r_occ.min(r_emp)));
        if p == 256 {
            let max_err = he
                .occupied
                .iter()
                .zip(&hs.occupied)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(r_occ > 0.995 && r_emp > 0.995, "{rs:?}");
            assert!(max_err < 0.03, "max error {max_err}");
        }
    }
    for w in rs.windows(2) {
        assert!(w[0].1 < w[1].1, "r must rise with P: {rs:?}");
    }
}

/// Noise lowers fidelity, is reproducible from the seed, and more readout
/// cycles (fresh noise each) average it away.
#[test]
fn noise_is_seeded_costs_fidelity_and_averages_over_readout_cycles() {
    let spec = GridSpec::new([0.0, 16.0, 0.0, 16.0], 1.0).unwrap();
    let (pts, labels) = random_points(40, 9, 16.0);
    let base = SpikingVsaOgmConfig::from_exact(vsa(256, 2));
    let run = |cfg: SpikingVsaOgmConfig| {
        let mut m = SpikingVsaOgm::new(spec, cfg).unwrap();
        m.update(pts.view(), labels.view()).unwrap();
        m.heatmaps().occupied
    };
    let clean = run(base);
    let noisy = SpikingVsaOgmConfig {
        jitter_ms: 1.0,
        drop_prob: 0.2,
        readout_cycles: 1,
        ..base
    };
    let (n1, n2) = (run(noisy), run(noisy));
    assert_eq!(n1, n2);
    assert_ne!(n1, clean);
    let r1 = pearson(&flat(&clean), &flat(&n1)).unwrap();
    assert!(r1 < 0.9999 && r1 > 0.5, "pearson {r1}");
    let n8 = run(SpikingVsaOgmConfig {
        readout_cycles: 8,
        ..noisy
    });
    let r8 = pearson(&flat(&clean), &flat(&n8)).unwrap();
    assert!(r8 > r1, "W = 8: {r8}, W = 1: {r1}");
}

#[test]
fn a_saved_noisy_map_goes_on_drawing_the_same_noise() {
    // A loaded mapper, or one whose recording is switched on, rebuilds its
    // network: with fresh noise streams its next update would differ.
    let spec = GridSpec::new([0.0, 16.0, 0.0, 16.0], 1.0).unwrap();
    let (pts, labels) = random_points(60, 4, 16.0);
    let (first, then) = (30, 60);
    let noisy = SpikingVsaOgmConfig {
        jitter_ms: 0.3,
        drop_prob: 0.2,
        readout_cycles: 2,
        ..SpikingVsaOgmConfig::from_exact(vsa(64, 1))
    };
    let mut a = SpikingVsaOgm::new(spec, noisy).unwrap();
    a.update(
        pts.slice(ndarray::s![..first, ..]),
        labels.slice(ndarray::s![..first]),
    )
    .unwrap();
    let _ = a.grid();
    let mut bytes = Vec::new();
    a.save(&mut bytes).unwrap();
    let mut b = SpikingVsaOgm::load(&mut bytes.as_slice()).unwrap();
    let mut c = SpikingVsaOgm::load(&mut bytes.as_slice()).unwrap();
    c.set_record_spikes(true).unwrap();
    for m in [&mut a, &mut b, &mut c] {
        m.update(
            pts.slice(ndarray::s![first..then, ..]),
            labels.slice(ndarray::s![first..then]),
        )
        .unwrap();
    }
    let grid = a.grid();
    assert_eq!(grid, b.grid());
    assert_eq!(grid, c.grid());
    // The recording setting comes back too.
    let mut bytes = Vec::new();
    c.save(&mut bytes).unwrap();
    assert!(
        SpikingVsaOgm::load(&mut bytes.as_slice())
            .unwrap()
            .config()
            .record_spikes
    );
}

/// Payload and weight bits change nothing at 0 and cost fidelity when few.
#[test]
fn hardware_precision_knobs() {
    let spec = GridSpec::new([0.0, 16.0, 0.0, 16.0], 1.0).unwrap();
    let (pts, labels) = random_points(30, 3, 16.0);
    let base = SpikingVsaOgmConfig::from_exact(vsa(256, 4));
    let run = |cfg: SpikingVsaOgmConfig| {
        let mut m = SpikingVsaOgm::new(spec, cfg).unwrap();
        m.update(pts.view(), labels.view()).unwrap();
        m.heatmaps().occupied
    };
    let full = run(base);
    let r_of = |h: &Array2<f64>| pearson(&flat(&full), &flat(h)).unwrap();
    let coarse_payload = run(SpikingVsaOgmConfig {
        payload_bits: 3,
        ..base
    });
    let coarse_weights = run(SpikingVsaOgmConfig {
        weight_bits: 2,
        ..base
    });
    let fine = run(SpikingVsaOgmConfig {
        payload_bits: 24,
        weight_bits: 24,
        ..base
    });
    assert!(r_of(&fine) > 0.9999, "{}", r_of(&fine));
    assert!(r_of(&coarse_payload) < r_of(&fine));
    assert!(r_of(&coarse_weights) < r_of(&fine));
}

/// Delays capped at a chip's maximum: relay chains carry the one-cycle
/// delays, the maps stay bitwise the same (noise included: it is drawn
/// where the spikes leave their source), and every relay hop passes on
/// each spike its source sent.
#[test]
fn capped_delays_run_through_relays_and_change_no_map() {
    let spec = GridSpec::new([0.0, 16.0, 0.0, 16.0], 1.0).unwrap();
    let (pts, labels) = random_points(30, 3, 16.0);
    let base = SpikingVsaOgmConfig {
        steps_per_cycle: 64,
        jitter_ms: 0.2,
        drop_prob: 0.1,
        ..SpikingVsaOgmConfig::from_exact(vsa(256, 4))
    };
    let run = |cfg: SpikingVsaOgmConfig| {
        let mut m = SpikingVsaOgm::new(spec, cfg).unwrap();
        m.update(pts.view(), labels.view()).unwrap();
        let h = m.heatmaps();
        (m, h)
    };
    let (plain, h_plain) = run(base);
    // 64 steps from hops of at most 16: three relays in every chain.
    let capped_cfg = SpikingVsaOgmConfig {
        max_delay_steps: 16,
        ..base
    };
    assert_eq!(capped_cfg.delay_hops(), 4);
    let (capped, h_capped) = run(capped_cfg);
    assert_eq!(h_plain, h_capped);
    let (net_p, net_c) = (plain.network(), capped.network());
    assert!(net_p.population_id("bind_relay1").is_none());
    assert!(net_c.population_id("bind_relay4").is_none());
    let stat = |net: &spikemap::snn::Network, name: &str| {
        net.stats().populations[net.population_id(name).expect(name).0]
    };
    for source in ["axis_x", "axis_y", "points", "frac_x", "frac_y", "bind"] {
        let sent = stat(net_c, source);
        for hop in 1..=3 {
            let relay = stat(net_c, &format!("{source}_relay{hop}"));
            assert_eq!(
                relay.spikes,
                sent.spikes - sent.dropped,
                "{source} hop {hop}"
            );
            assert_eq!(relay.dropped, 0);
        }
        assert_eq!(stat(net_p, source).spikes, sent.spikes, "{source}");
    }
    assert!(stat(net_c, "bind").dropped > 0, "the noise is on");
    assert!(net_c.stats().events() > net_p.stats().events());
    // Persisted with the map; a jitter a hop can not hold is refused.
    let mut bytes = Vec::new();
    capped.save(&mut bytes).unwrap();
    let back = SpikingVsaOgm::load(&mut bytes.as_slice()).unwrap();
    assert_eq!(back.config().max_delay_steps, 16);
    for bad in [
        SpikingVsaOgmConfig {
            max_delay_steps: 7, // 10 hops
            ..base
        },
        SpikingVsaOgmConfig {
            max_delay_steps: 16,
            jitter_ms: 1.6,
            ..base
        },
    ] {
        let Err(err) = SpikingVsaOgm::new(spec, bad) else {
            panic!("{bad:?} accepted")
        };
        assert!(
            matches!(err, spikemap::Error::InvalidParameter { .. }),
            "{err}"
        );
    }
}

/// Updates and readouts interleave on one persistent network: two batches
/// give the map of one batch of the same points.
#[test]
fn the_network_persists_across_updates() {
    let spec = GridSpec::new([0.0, 16.0, 0.0, 16.0], 1.0).unwrap();
    let (pts, labels) = random_points(30, 8, 16.0);
    let cfg = SpikingVsaOgmConfig::from_exact(vsa(256, 5));
    let mut once = SpikingVsaOgm::new(spec, cfg).unwrap();
    once.update(pts.view(), labels.view()).unwrap();
    let mut twice = SpikingVsaOgm::new(spec, cfg).unwrap();
    let (a, b) = (
        pts.slice(ndarray::s![..15, ..]),
        pts.slice(ndarray::s![15.., ..]),
    );
    let (la, lb) = (
        labels.slice(ndarray::s![..15]),
        labels.slice(ndarray::s![15..]),
    );
    twice.update(a, la).unwrap();
    let _ = twice.grid();
    twice.update(b, lb).unwrap();
    let (h1, h2) = (once.heatmaps(), twice.heatmaps());
    let r = pearson(&flat(&h1.occupied), &flat(&h2.occupied)).unwrap();
    assert!(r > 0.9999, "{r}");
}

#[test]
fn bad_parameters_and_input_are_typed_errors() {
    let spec = small_spec();
    let ok = small_config(32, 16);
    for bad in [
        SpikingVsaOgmConfig {
            steps_per_cycle: 2,
            ..ok
        },
        SpikingVsaOgmConfig {
            readout_cycles: 0,
            ..ok
        },
        SpikingVsaOgmConfig {
            points_per_cycle: 0,
            ..ok
        },
        SpikingVsaOgmConfig {
            jitter_ms: 0.8,
            ..ok
        },
        SpikingVsaOgmConfig {
            jitter_ms: -0.1,
            ..ok
        },
        // Whole steps saturate at u64::MAX; twice that must not overflow.
        SpikingVsaOgmConfig {
            jitter_ms: 1e300,
            ..ok
        },
        SpikingVsaOgmConfig {
            drop_prob: 1.5,
            ..ok
        },
        SpikingVsaOgmConfig {
            payload_bits: 60,
            ..ok
        },
        SpikingVsaOgmConfig {
            vsa: VsaOgmConfig { dim: 1, ..ok.vsa },
            ..ok
        },
        SpikingVsaOgmConfig {
            vsa: VsaOgmConfig { tiles: 0, ..ok.vsa },
            ..ok
        },
    ] {
        assert!(
            matches!(
                SpikingVsaOgm::new(spec, bad),
                Err(spikemap::Error::InvalidParameter { .. })
            ),
            "{bad:?}"
        );
    }
    let mut m = SpikingVsaOgm::new(spec, ok).unwrap();
    let (pts, labels) = random_points(3, 1, 8.0);
    m.update(pts.view(), labels.view()).unwrap();
    let before = m.heatmaps();
    let bad_labels = Array1::from(vec![1u8, 2, 0]);
    assert!(m.update(pts.view(), bad_labels.view()).is_err());
    assert_eq!(m.heatmaps(), before);
}

#[test]
fn save_load_round_trip_and_reset() {
    let spec = small_spec();
    let mut m = SpikingVsaOgm::new(spec, small_config(32, 16)).unwrap();
    let (pts, labels) = random_points(6, 2, 9.0);
    m.update(pts.view(), labels.view()).unwrap();
    let mut bytes = Vec::new();
    m.save(&mut bytes).unwrap();
    let mut back = SpikingVsaOgm::load(&mut bytes.as_slice()).unwrap();
    assert_eq!(back.heatmaps(), m.heatmaps());
    assert_eq!(back.dropped_points(), m.dropped_points());
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0xFF;
    assert!(SpikingVsaOgm::load(&mut bytes.as_slice()).is_err());
    m.reset();
    assert!(m.grid().iter().all(|&v| v == 0.5));
}

#[test]
fn a_loaded_memory_counts_whatever_its_filled_flag_says() {
    // A file with a memory but every flag 0 loaded as an empty map (and
    // saved so again), as the exact mapper's load does not.
    use spikemap::persist::{StateReader, StateWriter};
    let mut m = SpikingVsaOgm::new(small_spec(), small_config(32, 16)).unwrap();
    let (pts, labels) = random_points(6, 2, 9.0);
    m.update(pts.view(), labels.view()).unwrap();
    let mut bytes = Vec::new();
    m.save(&mut bytes).unwrap();
    let mut rd = StateReader::open(&mut bytes.as_slice(), "SpikingVsaOgm", 4).unwrap();
    let mut w = StateWriter::new();
    w.f64s(&rd.f64s().unwrap()).f64(rd.f64().unwrap());
    for _ in 0..13 {
        w.u64(rd.u64().unwrap());
    }
    w.f64s(&rd.f64s().unwrap());
    let flags = rd.bytes().unwrap();
    assert!(flags.contains(&1));
    w.bytes(&vec![0; flags.len()]).f64s(&rd.f64s().unwrap());
    w.u64(rd.u64().unwrap()).u64s(&rd.u64s().unwrap());
    let mut unflagged = Vec::new();
    w.finish("SpikingVsaOgm", 4, &mut unflagged).unwrap();
    let mut back = SpikingVsaOgm::load(&mut unflagged.as_slice()).unwrap();
    assert_eq!(back.heatmaps(), m.heatmaps());
}

/// Version-2 (before `max_delay_steps`) and version-3 files (before the
/// noise streams) still load; other versions are refused by name.
#[test]
fn version_two_state_files_still_load() {
    use spikemap::persist::{StateReader, StateWriter};
    let mut m = SpikingVsaOgm::new(small_spec(), small_config(32, 16)).unwrap();
    let (pts, labels) = random_points(6, 2, 9.0);
    m.update(pts.view(), labels.view()).unwrap();
    let mut v4 = Vec::new();
    m.save(&mut v4).unwrap();
    // Re-encode the same fields in the version-2 layout (12 integers) or the
    // version-3 one (13), both without version 4's recording flag and
    // noise streams.
    let write_as = |version: u32, n_ints: usize| {
        let mut rd = StateReader::open(&mut v4.as_slice(), "SpikingVsaOgm", 4).unwrap();
        let mut st = StateWriter::new();
        st.f64s(&rd.f64s().unwrap()).f64(rd.f64().unwrap());
        let ints: Vec<u64> = (0..13).map(|_| rd.u64().unwrap()).collect();
        assert_eq!(ints[12], 0, "max_delay_steps of the default config");
        for &v in &ints[..n_ints] {
            st.u64(v);
        }
        st.f64s(&rd.f64s().unwrap())
            .bytes(&rd.bytes().unwrap())
            .f64s(&rd.f64s().unwrap());
        let mut out = Vec::new();
        st.finish("SpikingVsaOgm", version, &mut out).unwrap();
        out
    };
    let mut back = SpikingVsaOgm::load(&mut write_as(2, 12).as_slice()).unwrap();
    assert_eq!(back.heatmaps(), m.heatmaps());
    assert_eq!(back.config().max_delay_steps, 0);
    let mut back = SpikingVsaOgm::load(&mut write_as(3, 13).as_slice()).unwrap();
    assert_eq!(back.heatmaps(), m.heatmaps());
    let Err(err) = SpikingVsaOgm::load(&mut write_as(1, 12).as_slice()) else {
        panic!("version 1 is refused")
    };
    assert!(err.to_string().contains("versions 2 to 4"), "{err}");
}

fn auc_on_observed(scores: &Array2<f64>, truth: &Array2<u8>, seen: &Array2<bool>) -> f64 {
    let (mut s, mut l) = (Vec::new(), Vec::new());
    for ((v, t), o) in scores.iter().zip(truth.iter()).zip(seen.iter()) {
        if *o {
            s.push(*v);
            l.push(*t == 1);
        }
    }
    roc_auc(&s, &l).unwrap()
}

/// The MarsExplorer workload (64 points, D = 4096, 4 x 4 tiles): Pearson r
/// of both heatmaps against the exact mapper >= 0.999 at 32 steps per cycle
/// and >= 0.998 at 16.
#[test]
fn mars_explorer_workload_fidelity_at_low_phase_resolution() {
    let (spec, scan) = workloads::mars_explorer();
    let cfg = VsaOgmConfig::default();
    let mut exact = VsaOgm::new(spec, cfg).unwrap();
    exact.update_scan(&scan).unwrap();
    let he = exact.heatmaps();
    for (p, goal) in [(32u64, 0.999), (16, 0.998)] {
        let mut spk = SpikingVsaOgm::new(
            spec,
            SpikingVsaOgmConfig {
                steps_per_cycle: p,
                ..SpikingVsaOgmConfig::from_exact(cfg)
            },
        )
        .unwrap();
        spk.update_scan(&scan).unwrap();
        let hs = spk.heatmaps();
        let r_occ = pearson(&flat(&he.occupied), &flat(&hs.occupied)).unwrap();
        let r_emp = pearson(&flat(&he.empty), &flat(&hs.empty)).unwrap();
        println!("P = {p}: pearson occ {r_occ:.6} emp {r_emp:.6}");
        assert!(r_occ >= goal && r_emp >= goal, "P = {p}: {r_occ} {r_emp}");
    }
}

/// The standard drive at MarsExplorer settings: Pearson r >= 0.99 against
/// the exact heatmaps and ROC AUC within 0.01 of the exact mapper.
#[test]
fn standard_drive_fidelity() {
    let scene = Scene::standard();
    let spec = GridSpec::new(scene.bounds, 1.0).unwrap();
    let mut rng = Rng::new(0);
    let scans: Vec<Scan> = Scene::standard_drive()
        .into_iter()
        .map(|p| scene.simulate_scan(p, 32, 8.0, 2, 0.0, &mut rng).unwrap())
        .collect();
    let cfg = VsaOgmConfig::default();
    let mut exact = VsaOgm::new(spec, cfg).unwrap();
    let mut spk = SpikingVsaOgm::new(spec, SpikingVsaOgmConfig::from_exact(cfg)).unwrap();
    for s in &scans {
        exact.update_scan(s).unwrap();
        spk.update_scan(s).unwrap();
    }
    let (he, hs) = (exact.heatmaps(), spk.heatmaps());
    let truth = scene.ground_truth(&spec);
    let seen = Scene::observed_cells(&spec, &scans);
    let (ae, asp) = (
        auc_on_observed(&exact.grid(), &truth, &seen),
        auc_on_observed(&spk.grid(), &truth, &seen),
    );
    let r_occ = pearson(&flat(&he.occupied), &flat(&hs.occupied)).unwrap();
    let r_emp = pearson(&flat(&he.empty), &flat(&hs.empty)).unwrap();
    println!("pearson occ {r_occ:.5} emp {r_emp:.5}; AUC exact {ae:.4} spiking {asp:.4}");
    assert!(r_occ >= 0.99 && r_emp >= 0.99);
    assert!((ae - asp).abs() <= 0.01);
}

/// Updates that present points at different steps of the ring do not leave
/// the network holding every burst's high-water capacity (the soak's RSS).
#[test]
fn retained_memory_stays_flat_across_updates() {
    let (spec, scan) = spikemap::scene::workloads::mars_explorer();
    let mut m = SpikingVsaOgm::new(spec, SpikingVsaOgmConfig::default()).unwrap();
    let mut bytes = Vec::new();
    for _ in 0..6 {
        m.reset();
        m.update_scan(&scan).unwrap();
        m.grid();
        bytes.push(m.network().memory_bytes());
    }
    let (first, max) = (bytes[1], *bytes[1..].iter().max().unwrap());
    assert!(max as f64 <= first as f64 * 1.01, "{bytes:?}");
}
