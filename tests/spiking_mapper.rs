//! Spiking VSA-OGM: engine path against closed form (same spikes), fidelity
//! against the exact mapper, determinism, validation, persistence.

use ndarray::{Array1, Array2};
use spikemap::geometry::{GridSpec, Scan};
use spikemap::mapper::{
    Mapper, SpikingPath, SpikingVsaOgm, SpikingVsaOgmConfig, VsaOgm, VsaOgmConfig,
};
use spikemap::metrics::{pearson, roc_auc};
use spikemap::rng::Rng;
use spikemap::scene::Scene;

fn small_spec() -> GridSpec {
    GridSpec::new([0.0, 8.0, 0.0, 8.0], 1.0).unwrap()
}

fn small_config(dim: usize, p: u64) -> SpikingVsaOgmConfig {
    SpikingVsaOgmConfig {
        steps_per_cycle: p,
        readout_cycles: 3,
        points_per_cycle: 2,
        record_spikes: true,
        ..SpikingVsaOgmConfig::from_exact(VsaOgmConfig {
            dim,
            length_scale_m: 2.0,
            tiles: 2,
            entropy_radius_cells: [1, 1],
            seed: 7,
        })
    }
}

fn random_points(n: usize, seed: u64, side: f64) -> (Array2<f64>, Array1<u8>) {
    let mut rng = Rng::new(seed);
    let pts = Array2::from_shape_fn((n, 2), |_| rng.uniform_range(0.0, side));
    let labels = Array1::from_shape_fn(n, |i| (i % 3 != 0) as u8);
    (pts, labels)
}

fn sorted(spikes: &spikemap::mapper::PopulationSpikes) -> Vec<(u64, u32, u64)> {
    let mut v: Vec<(u64, u32, u64)> = spikes
        .steps
        .iter()
        .zip(&spikes.ids)
        .zip(&spikes.payloads)
        .map(|((&s, &i), &p)| (s, i, (p * 1e6).round() as u64))
        .collect();
    v.sort_unstable();
    v
}

/// The closed form gives the spikes of the plain event-by-event engine
/// networks: encoding (axis, binders, binding), memory and readout.
#[test]
fn closed_form_gives_the_engine_spikes() {
    let spec = small_spec();
    let (pts, labels) = random_points(7, 3, 8.0);
    let mut fast = SpikingVsaOgm::new(spec, small_config(64, 32)).unwrap();
    let mut plain = SpikingVsaOgm::new(
        spec,
        SpikingVsaOgmConfig {
            path: SpikingPath::Engine,
            ..small_config(64, 32)
        },
    )
    .unwrap();
    for m in [&mut fast, &mut plain] {
        m.update(pts.view(), labels.view()).unwrap();
    }
    // Encoding spikes, population by population.
    let (fs, ps) = (fast.last_spikes().to_vec(), plain.last_spikes().to_vec());
    assert_eq!(fs.len(), 5);
    for (a, b) in fs.iter().zip(&ps) {
        assert_eq!(a.name, b.name);
        if a.name.starts_with("axis") {
            // The engine's axis sources fire for the whole run; the closed
            // form lists the presentation cycles; compare those.
            let last = a.steps.iter().max().copied().unwrap();
            let bs: Vec<_> = sorted(b).into_iter().filter(|s| s.0 <= last).collect();
            assert_eq!(sorted(a), bs, "{}", a.name);
        } else {
            assert!(!a.ids.is_empty());
            assert_eq!(sorted(a), sorted(b), "{}", a.name);
        }
    }
    // Memory states (complex sums) agree to rounding.
    for tile in 0..4 {
        for occ in [true, false] {
            let (fr, fi) = fast.memory_state(occ, tile);
            let (pr, pi) = plain.memory_state(occ, tile);
            for k in 0..fr.len() {
                assert!((fr[k] - pr[k]).abs() < 1e-9 && (fi[k] - pi[k]).abs() < 1e-9);
            }
            // Memory spikes: same steps, payloads to rounding.
            let fm = fast.memory_spikes(occ, tile).unwrap();
            let pm = plain.memory_spikes(occ, tile).unwrap();
            for (a, b) in fm.iter().zip(&pm) {
                match (a, b) {
                    (None, None) => {}
                    (Some((sa, pa)), Some((sb, pb))) => {
                        assert_eq!(sa, sb);
                        assert!((pa - pb).abs() < 1e-9);
                    }
                    _ => panic!("one path fired and the other did not: {a:?} {b:?}"),
                }
            }
        }
    }
    // Readout spike counts: identical rate heatmaps.
    let (hf, hp) = (fast.heatmaps(), plain.heatmaps());
    assert_eq!(hf, hp);
    assert!(hf.occupied.iter().any(|v| *v != 0.0));
    let rf: Vec<_> = fast
        .last_spikes()
        .iter()
        .filter(|s| s.name.starts_with("readout/"))
        .map(sorted)
        .collect();
    let rp: Vec<_> = plain
        .last_spikes()
        .iter()
        .filter(|s| s.name.starts_with("readout/"))
        .map(sorted)
        .collect();
    assert_eq!(rf, rp);
    assert_eq!(fast.grid(), plain.grid());
}

/// A second update bundles onto the stored memory in both paths.
#[test]
fn memories_bundle_over_updates_in_both_paths() {
    let spec = small_spec();
    let (a, la) = random_points(4, 11, 8.0);
    let (b, lb) = random_points(5, 12, 8.0);
    let mut grids = Vec::new();
    for path in [SpikingPath::ClosedForm, SpikingPath::Engine] {
        let mut m = SpikingVsaOgm::new(
            spec,
            SpikingVsaOgmConfig {
                path,
                record_spikes: false,
                ..small_config(32, 16)
            },
        )
        .unwrap();
        m.update(a.view(), la.view()).unwrap();
        let _ = m.heatmaps();
        m.update(b.view(), lb.view()).unwrap();
        grids.push(m.heatmaps());
    }
    assert_eq!(grids[0], grids[1]);
}

fn flat(h: &Array2<f64>) -> Vec<f64> {
    h.iter().copied().collect()
}

/// Heatmaps follow the exact mapper closely at moderate D.
#[test]
fn rate_heatmaps_track_the_exact_mapper() {
    let spec = GridSpec::new([0.0, 16.0, 0.0, 16.0], 1.0).unwrap();
    let (pts, labels) = random_points(60, 5, 16.0);
    let exact_cfg = VsaOgmConfig {
        dim: 512,
        length_scale_m: 2.0,
        tiles: 2,
        entropy_radius_cells: [1, 1],
        seed: 1,
    };
    let mut exact = VsaOgm::new(spec, exact_cfg).unwrap();
    let mut spk = SpikingVsaOgm::new(spec, SpikingVsaOgmConfig::from_exact(exact_cfg)).unwrap();
    assert_eq!(exact.axes(), spk.axes());
    exact.update(pts.view(), labels.view()).unwrap();
    spk.update(pts.view(), labels.view()).unwrap();
    let (he, hs) = (exact.heatmaps(), spk.heatmaps());
    for (e, s) in [(&he.occupied, &hs.occupied), (&he.empty, &hs.empty)] {
        let r = pearson(&flat(e), &flat(s)).unwrap();
        let max_err = e
            .iter()
            .zip(s)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(r > 0.995, "pearson {r}");
        assert!(max_err < 0.03, "max error {max_err}");
    }
    // Coarse phases (P = 8) cost fidelity: the test can fail.
    let mut coarse = SpikingVsaOgm::new(
        spec,
        SpikingVsaOgmConfig {
            steps_per_cycle: 8,
            ..SpikingVsaOgmConfig::from_exact(exact_cfg)
        },
    )
    .unwrap();
    coarse.update(pts.view(), labels.view()).unwrap();
    let hc = coarse.heatmaps();
    let r_coarse = pearson(&flat(&he.occupied), &flat(&hc.occupied)).unwrap();
    let r_fine = pearson(&flat(&he.occupied), &flat(&hs.occupied)).unwrap();
    assert!(r_coarse < r_fine, "coarse {r_coarse} fine {r_fine}");
}

/// Noise lowers fidelity and is reproducible from the seed.
#[test]
fn noise_is_seeded_and_costs_fidelity() {
    let spec = GridSpec::new([0.0, 16.0, 0.0, 16.0], 1.0).unwrap();
    let (pts, labels) = random_points(40, 9, 16.0);
    let base = SpikingVsaOgmConfig::from_exact(VsaOgmConfig {
        dim: 256,
        length_scale_m: 2.0,
        tiles: 2,
        entropy_radius_cells: [1, 1],
        seed: 2,
    });
    let run = |cfg: SpikingVsaOgmConfig| {
        let mut m = SpikingVsaOgm::new(spec, cfg).unwrap();
        m.update(pts.view(), labels.view()).unwrap();
        m.heatmaps().occupied
    };
    let clean = run(base);
    let noisy_cfg = SpikingVsaOgmConfig {
        jitter_steps: 20,
        drop_prob: 0.3,
        ..base
    };
    let (n1, n2) = (run(noisy_cfg), run(noisy_cfg));
    assert_eq!(n1, n2);
    assert_ne!(n1, clean);
    let r = pearson(&flat(&clean), &flat(&n1)).unwrap();
    assert!(r < 0.999 && r > 0.5, "pearson {r}");
}

/// Same seed, same spikes, at 1 and 2 threads.
#[test]
fn results_do_not_depend_on_the_thread_count() {
    let spec = GridSpec::new([0.0, 16.0, 0.0, 16.0], 1.0).unwrap();
    let (pts, labels) = random_points(50, 4, 16.0);
    let cfg = SpikingVsaOgmConfig {
        jitter_steps: 2,
        drop_prob: 0.05,
        record_spikes: true,
        ..SpikingVsaOgmConfig::from_exact(VsaOgmConfig {
            dim: 1024,
            length_scale_m: 2.0,
            tiles: 2,
            entropy_radius_cells: [1, 1],
            seed: 3,
        })
    };
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut m = SpikingVsaOgm::new(spec, cfg).unwrap();
            m.update(pts.view(), labels.view()).unwrap();
            let g = m.grid();
            (g, m.last_spikes().to_vec())
        })
    };
    let (g1, s1) = run(1);
    let (g2, s2) = run(2);
    assert_eq!(g1, g2);
    assert_eq!(s1, s2);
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
            jitter_steps: 8,
            ..ok
        },
        SpikingVsaOgmConfig {
            drop_prob: 1.5,
            ..ok
        },
        SpikingVsaOgmConfig { dim: 1, ..ok },
        SpikingVsaOgmConfig { tiles: 0, ..ok },
    ] {
        assert!(matches!(
            SpikingVsaOgm::new(spec, bad),
            Err(spikemap::Error::InvalidParameter { .. })
        ));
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

/// Target: MarsExplorer settings (D = 4096, l = 3, 4 tiles, 40 x 40 cells),
/// default spiking knobs, scans of the standard drive: Pearson r >= 0.99
/// against the exact heatmaps and ROC AUC within 0.01 of the exact mapper.
#[test]
fn mars_explorer_target_fidelity() {
    let scene = Scene::standard();
    let spec = GridSpec::new(scene.bounds, 1.0).unwrap();
    let mut rng = Rng::new(0);
    let scans: Vec<Scan> = Scene::standard_drive()
        .into_iter()
        .map(|p| scene.simulate_scan(p, 90, 12.0, 8, 0.0, &mut rng).unwrap())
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
