//! Engine behaviour: validation, determinism across thread counts, noise,
//! connectivity kinds and event order.

use spikemap::snn::{
    Connectivity, CubaLif, Delays, Delivery, LifParams, Mode, Network, NetworkBuilder, Noise,
    PeriodicSource, PhaseSum, PoissonSource, Resonator, ResonatorParams, SpikeTimesSource, Weights,
    MAX_RING_BYTES,
};
use spikemap::Error;

fn small_cuba(threads: usize, noise: Noise) -> (Network, Vec<spikemap::snn::SpikeRecId>) {
    let mut b = NetworkBuilder::new(0.1).unwrap();
    b.seed(7).threads(threads).unwrap().parallel_min_neurons(64);
    let n = 600;
    let lif = b
        .add_population("lif", n, CubaLif::new(LifParams::cuba()))
        .unwrap();
    let drive = b
        .add_population("drive", 100, PoissonSource::new(40.0))
        .unwrap();
    let res = b
        .add_population(
            "res",
            256,
            Resonator::new(ResonatorParams {
                freq_hz: 10.0,
                tau_ms: 200.0,
                v_th: 0.5,
            }),
        )
        .unwrap();
    let ne = (n * 4 / 5) as u32;
    b.connect(
        lif,
        lif,
        "exc",
        Connectivity::bernoulli(0..ne, n as u32, 0.05, 1).unwrap(),
        Weights::Uniform(1.62),
        Delays::Uniform(1),
    )
    .unwrap();
    b.connect(
        lif,
        lif,
        "inh",
        Connectivity::bernoulli(ne..n as u32, n as u32, 0.05, 2).unwrap(),
        Weights::Uniform(-9.0),
        Delays::Uniform(2),
    )
    .unwrap();
    b.connect(
        drive,
        lif,
        "exc",
        Connectivity::bernoulli(0..100, n as u32, 0.1, 3).unwrap(),
        Weights::Uniform(2.0),
        Delays::Uniform(3),
    )
    .unwrap();
    // A dense delayed projection large enough to take the parallel path.
    let delays: Vec<u16> = (0..n * 256).map(|k| 1 + (k * 37 % 999) as u16).collect();
    let weights: Vec<f64> = (0..n * 256)
        .map(|k| ((k % 13) as f64 - 6.0) * 0.01)
        .collect();
    b.connect(
        lif,
        res,
        "re",
        Connectivity::Dense,
        Weights::PerSynapse(weights),
        Delays::PerSynapse(delays),
    )
    .unwrap();
    b.set_noise(lif, noise).unwrap();
    let v0: Vec<f64> = (0..n)
        .map(|i| -60.0 + 10.0 * ((i * 7919) % 1000) as f64 / 1000.0)
        .collect();
    b.set_state(lif, "v", &v0).unwrap();
    let recs = vec![
        b.record_spikes(lif).unwrap(),
        b.record_spikes(drive).unwrap(),
        b.record_spikes(res).unwrap(),
    ];
    (b.build().unwrap(), recs)
}

#[test]
fn bitwise_identical_at_one_and_two_threads() {
    for noise in [
        Noise::default(),
        Noise {
            jitter_ms: 0.3,
            drop_prob: 0.2,
            payload_bits: 0,
        },
    ] {
        let (mut a, ra) = small_cuba(1, noise);
        let (mut b, rb) = small_cuba(2, noise);
        a.run(3000).unwrap();
        b.run(3000).unwrap();
        assert!(a.spikes(ra[0]).len() > 100, "the network is active");
        for (x, y) in ra.iter().zip(&rb) {
            assert_eq!(a.spikes(*x), b.spikes(*y));
        }
        assert!(!a.spikes(ra[2]).is_empty(), "resonators fire");
        for var in ["v", "i_e", "i_i"] {
            let (sa, sb) = (
                a.state(spikemap::snn::PopId(0), var).unwrap(),
                b.state(spikemap::snn::PopId(0), var).unwrap(),
            );
            assert!(
                sa.iter().zip(sb).all(|(p, q)| p.to_bits() == q.to_bits()),
                "{var}"
            );
        }
        let (za, zb) = (
            a.state(spikemap::snn::PopId(2), "re").unwrap(),
            b.state(spikemap::snn::PopId(2), "re").unwrap(),
        );
        assert!(za.iter().zip(zb).all(|(p, q)| p.to_bits() == q.to_bits()));
        assert_eq!(a.synaptic_events(), b.synaptic_events());
    }
}

#[test]
fn noise_changes_only_what_targets_receive() {
    let (mut clean, rc) = small_cuba(1, Noise::default());
    let (mut noisy, rn) = small_cuba(
        1,
        Noise {
            drop_prob: 0.5,
            ..Noise::default()
        },
    );
    clean.run(2000).unwrap();
    noisy.run(2000).unwrap();
    // Same Poisson drive (its own stream), different network activity.
    assert_eq!(clean.spikes(rc[1]), noisy.spikes(rn[1]));
    assert_ne!(clean.spikes(rc[0]), noisy.spikes(rn[0]));
}

/// One source spiking at step 0, jittered/dropped into a LIF's i_e: the
/// arrival step distribution and the drop rate.
#[test]
fn jitter_is_uniform_in_range_and_dropout_has_the_given_rate() {
    let n = 4000usize;
    let mut b = NetworkBuilder::new(0.1).unwrap();
    b.seed(3);
    let src = b
        .add_population("src", n, SpikeTimesSource::from_steps(vec![vec![0]; n]))
        .unwrap();
    let lif = b
        .add_population(
            "lif",
            n,
            CubaLif::new(LifParams {
                v_rest_mv: -70.0,
                v_init_mv: -70.0,
                ..LifParams::cuba()
            }),
        )
        .unwrap();
    b.connect(
        src,
        lif,
        "exc",
        Connectivity::OneToOne,
        Weights::Uniform(1.0),
        Delays::Uniform(10),
    )
    .unwrap();
    b.set_noise(
        src,
        Noise {
            // round(u / dt) for u uniform in [-0.45, 0.45] ms: -4..=4, each 1/9.
            jitter_ms: 0.45,
            drop_prob: 0.25,
            payload_bits: 0,
        },
    )
    .unwrap();
    let ids: Vec<u32> = (0..n as u32).collect();
    let ie = b.record_state(lif, "i_e", &ids, 1).unwrap();
    let mut net = b.build().unwrap();
    net.run(20).unwrap();
    let tr = net.state_trace(ie);
    let mut hist = [0usize; 9];
    let mut dropped = 0;
    for i in 0..n {
        match (0..20).find(|&s| tr.values[s * n + i] != 0.0) {
            Some(s) => hist[s - 6] += 1,
            None => dropped += 1,
        }
    }
    let rate = dropped as f64 / n as f64;
    assert!((rate - 0.25).abs() < 0.03, "drop rate {rate}");
    let kept = (n - dropped) as f64;
    for h in hist {
        assert!((h as f64 / kept - 1.0 / 9.0).abs() < 0.03, "{hist:?}");
    }
}

#[test]
fn sparse_dense_and_one_to_one_deliver_the_same() {
    let run = |conn: Connectivity, w: Weights, d: Delays| {
        let mut b = NetworkBuilder::new(0.1).unwrap();
        // One mode for all three (Auto would pick the clock for the dense one).
        b.mode(spikemap::snn::Mode::Clock);
        let src = b
            .add_population(
                "src",
                3,
                SpikeTimesSource::from_steps(vec![vec![5, 40], vec![7], vec![9, 30]]),
            )
            .unwrap();
        let res = b
            .add_population(
                "res",
                3,
                Resonator::new(ResonatorParams {
                    freq_hz: 10.0,
                    tau_ms: f64::INFINITY,
                    v_th: 0.0,
                }),
            )
            .unwrap();
        b.connect(src, res, "re", conn, w, d).unwrap();
        let r = b.record_state(res, "re", &[0, 1, 2], 1).unwrap();
        let mut net = b.build().unwrap();
        net.run(100).unwrap();
        net.state_trace(r).values.clone()
    };
    let eye: Vec<f64> = (0..9)
        .map(|k| if k % 4 == 0 { 0.5 + k as f64 } else { 0.0 })
        .collect();
    let dense = run(
        Connectivity::Dense,
        Weights::PerSynapse(eye),
        Delays::Uniform(4),
    );
    let o2o = run(
        Connectivity::OneToOne,
        Weights::PerSynapse(vec![0.5, 4.5, 8.5]),
        Delays::Uniform(4),
    );
    // Pairs in scrambled order, with per-synapse arrays in that order.
    let pairs = run(
        Connectivity::Pairs {
            pre: vec![2, 0, 1],
            post: vec![2, 0, 1],
        },
        Weights::PerSynapse(vec![8.5, 0.5, 4.5]),
        Delays::PerSynapse(vec![4, 4, 4]),
    );
    assert_eq!(dense, o2o);
    assert_eq!(o2o, pairs);
    assert!(dense.iter().any(|&x| x != 0.0));
}

#[test]
fn per_event_delivery_keeps_order_within_a_step() {
    // Both inputs of a phase-sum neuron arrive in the same step: the first
    // (projection created first) is stored, the second starts the count-down.
    let mut b = NetworkBuilder::new(0.1).unwrap();
    let a = b
        .add_population("a", 1, PeriodicSource::new(100.0, vec![0.2]))
        .unwrap();
    let c = b
        .add_population("b", 1, PeriodicSource::new(100.0, vec![0.2]))
        .unwrap();
    let op = b.add_population("sum", 1, PhaseSum::new(100.0)).unwrap();
    b.connect(
        a,
        op,
        "a",
        Connectivity::OneToOne,
        Weights::Uniform(2.0),
        Delays::Uniform(1000),
    )
    .unwrap();
    b.connect(
        c,
        op,
        "b",
        Connectivity::OneToOne,
        Weights::Uniform(3.0),
        Delays::Uniform(1000),
    )
    .unwrap();
    let rec = b.record_spikes(op).unwrap();
    let mut net = b.build().unwrap();
    net.run(4000).unwrap();
    let s = net.spikes(rec);
    assert_eq!(s.steps, vec![1400, 2400, 3400]);
    assert!(
        s.payloads.iter().all(|&p| p == 6.0),
        "payloads multiply: {:?}",
        s.payloads
    );
}

#[test]
fn bad_parameters_give_typed_errors() {
    assert!(matches!(
        NetworkBuilder::new(0.0),
        Err(Error::InvalidParameter { name: "dt_ms", .. })
    ));
    assert!(matches!(
        NetworkBuilder::new(-0.1),
        Err(Error::InvalidParameter { name: "dt_ms", .. })
    ));
    let mut b = NetworkBuilder::new(0.1).unwrap();
    let bad = CubaLif::new(LifParams {
        tau_m_ms: -20.0,
        ..LifParams::cuba()
    });
    assert!(matches!(
        b.add_population("x", 3, bad),
        Err(Error::InvalidParameter {
            name: "tau_m_ms",
            ..
        })
    ));
    let bad = Resonator::new(ResonatorParams {
        freq_hz: 10.0,
        tau_ms: -5.0,
        v_th: 0.0,
    });
    assert!(matches!(
        b.add_population("x", 3, bad),
        Err(Error::InvalidParameter { name: "tau_ms", .. })
    ));
    // Names: none, or one already taken.
    let lif = || CubaLif::new(LifParams::cuba());
    let mut nb = NetworkBuilder::new(0.1).unwrap();
    assert!(matches!(
        nb.add_population("", 3, lif()),
        Err(Error::InvalidParameter { name: "name", .. })
    ));
    let first = nb.add_population("x", 3, lif()).unwrap();
    match nb.add_population("x", 2, lif()) {
        Err(e @ Error::InvalidParameter { name: "name", .. }) => {
            assert!(
                e.to_string()
                    .contains(&format!("population {} is already named `x`", first.0)),
                "{e}"
            )
        }
        other => panic!("a second `x`: {other:?}"),
    }
    assert!(nb.add_population("y", 2, lif()).is_ok());
    // A cycle that is not a whole number of steps.
    assert!(matches!(
        b.add_population("x", 1, PhaseSum::new(0.25)),
        Err(Error::InvalidParameter {
            name: "period_ms",
            ..
        })
    ));
    // Per-neuron parameters for another size.
    assert!(matches!(
        b.add_population("x", 2, PeriodicSource::new(100.0, vec![0.1])),
        Err(Error::Shape(_))
    ));

    let src = b
        .add_population("src", 2, PeriodicSource::new(100.0, vec![0.1, 0.2]))
        .unwrap();
    let lif = b
        .add_population("lif", 3, CubaLif::new(LifParams::cuba()))
        .unwrap();
    let w = Weights::Uniform(1.0);
    assert!(matches!(
        b.connect(
            src,
            spikemap::snn::PopId(9),
            "exc",
            Connectivity::Dense,
            w.clone(),
            Delays::Uniform(1)
        ),
        Err(Error::IndexOutOfRange(_))
    ));
    assert!(matches!(
        b.connect(
            src,
            lif,
            "nope",
            Connectivity::Dense,
            w.clone(),
            Delays::Uniform(1)
        ),
        Err(Error::InvalidParameter {
            name: "channel",
            ..
        })
    ));
    assert!(matches!(
        b.connect(
            lif,
            src,
            "exc",
            Connectivity::Dense,
            w.clone(),
            Delays::Uniform(1)
        ),
        Err(Error::InvalidParameter {
            name: "channel",
            ..
        })
    ));
    assert!(matches!(
        b.connect(
            src,
            lif,
            "exc",
            Connectivity::Dense,
            w.clone(),
            Delays::Uniform(0)
        ),
        Err(Error::InvalidParameter { name: "delays", .. })
    ));
    assert!(matches!(
        b.connect(
            src,
            lif,
            "exc",
            Connectivity::Dense,
            w.clone(),
            Delays::Uniform(70_000)
        ),
        Err(Error::InvalidParameter { name: "delays", .. })
    ));
    assert!(matches!(
        b.connect(
            src,
            lif,
            "exc",
            Connectivity::OneToOne,
            w.clone(),
            Delays::Uniform(1)
        ),
        Err(Error::Shape(_))
    ));
    assert!(matches!(
        b.connect(
            src,
            lif,
            "exc",
            Connectivity::Dense,
            Weights::PerSynapse(vec![1.0; 5]),
            Delays::Uniform(1)
        ),
        Err(Error::Shape(_))
    ));
    assert!(matches!(
        b.connect(
            src,
            lif,
            "exc",
            Connectivity::Dense,
            Weights::Uniform(f64::NAN),
            Delays::Uniform(1)
        ),
        Err(Error::NonFinite { .. })
    ));
    assert!(matches!(
        b.connect(
            src,
            lif,
            "exc",
            Connectivity::Pairs {
                pre: vec![0, 2],
                post: vec![0, 0]
            },
            w.clone(),
            Delays::Uniform(1)
        ),
        Err(Error::IndexOutOfRange(_))
    ));
    assert!(matches!(
        b.record_state(lif, "v", &[3], 1),
        Err(Error::IndexOutOfRange(_))
    ));
    assert!(matches!(
        b.record_state(lif, "w", &[0], 1),
        Err(Error::InvalidParameter { name: "var", .. })
    ));
    assert!(matches!(
        b.set_state(lif, "v", &[1.0]),
        Err(Error::Shape(_))
    ));
    assert!(matches!(
        b.set_noise(
            src,
            Noise {
                drop_prob: 1.5,
                ..Noise::default()
            }
        ),
        Err(Error::InvalidParameter { .. })
    ));
    // A ring capped below a delay in use, or a delay longer than the cap.
    b.connect(
        src,
        lif,
        "exc",
        Connectivity::Dense,
        w.clone(),
        Delays::Uniform(500),
    )
    .unwrap();
    assert!(matches!(
        b.max_delay_steps(100),
        Err(Error::InvalidParameter {
            name: "max_delay_steps",
            ..
        })
    ));
    b.max_delay_steps(600).unwrap();
    assert!(matches!(
        b.connect(
            src,
            lif,
            "exc",
            Connectivity::Dense,
            w.clone(),
            Delays::Uniform(601)
        ),
        Err(Error::InvalidParameter { name: "delays", .. })
    ));
    assert!(matches!(
        b.set_noise(
            src,
            Noise {
                // 20 ms = 200 steps of 0.1 ms: delay 500 plus 200 passes the 600-step cap.
                jitter_ms: 20.0,
                ..Noise::default()
            }
        ),
        Err(Error::InvalidParameter { .. })
    ));
    // Nothing stored was lost: the network still builds and runs.
    let mut net = b.build().unwrap();
    // Feed-forward, so run in windows: rings of twice the delay + 1 slots.
    assert_eq!(net.window_sub_steps(), 501);
    assert_eq!(net.ring_slots(), 2 * 500 + 1);
    net.run(10).unwrap();
    assert!(matches!(
        net.run_ms(-1.0),
        Err(Error::InvalidParameter { .. })
    ));
}

#[test]
fn poisson_sources_fire_at_their_rate_and_rates_are_settable() {
    let n = 2000;
    let mut b = NetworkBuilder::new(0.1).unwrap();
    b.seed(11);
    let p = b.add_population("p", n, PoissonSource::new(20.0)).unwrap();
    let mut rates = vec![20.0; n];
    rates[..n / 2].fill(80.0);
    b.set_state(p, "rate_hz", &rates).unwrap();
    let rec = b.record_spikes(p).unwrap();
    let mut net = b.build().unwrap();
    net.run(10_000).unwrap(); // 1 s
    let counts = net.spikes(rec).counts(n, 0, 10_000);
    let fast = counts[..n / 2].iter().sum::<u32>() as f64 / (n / 2) as f64;
    let slow = counts[n / 2..].iter().sum::<u32>() as f64 / (n / 2) as f64;
    // Poisson counts: sd of the mean is sqrt(rate / 1000).
    assert!((fast - 80.0).abs() < 1.5, "{fast}");
    assert!((slow - 20.0).abs() < 0.8, "{slow}");
    let bad = PoissonSource::new(20_000.0);
    assert!(matches!(
        NetworkBuilder::new(0.1)
            .unwrap()
            .add_population("x", 1, bad),
        Err(Error::InvalidParameter {
            name: "rate_hz",
            ..
        })
    ));
}

/// The delay-1 shortcut (inputs added straight into the state) against the
/// plain ring path: the same spikes, states equal up to rounding order.
#[test]
fn direct_delivery_matches_the_ring_path() {
    let run = |direct: bool| {
        let mut b = NetworkBuilder::new(0.1).unwrap();
        b.seed(9).direct_delivery(direct);
        let n = 500;
        let lif = b
            .add_population("lif", n, CubaLif::new(LifParams::cuba()))
            .unwrap();
        let res = b
            .add_population(
                "res",
                50,
                Resonator::new(ResonatorParams {
                    freq_hz: 10.0,
                    tau_ms: 100.0,
                    v_th: 0.2,
                }),
            )
            .unwrap();
        b.connect(
            lif,
            lif,
            "exc",
            Connectivity::bernoulli(0..400, n as u32, 0.05, 1).unwrap(),
            Weights::Uniform(1.62),
            Delays::Uniform(1),
        )
        .unwrap();
        b.connect(
            lif,
            lif,
            "inh",
            Connectivity::bernoulli(400..n as u32, n as u32, 0.05, 2).unwrap(),
            Weights::Uniform(-9.0),
            Delays::Uniform(1),
        )
        .unwrap();
        b.connect(
            lif,
            res,
            "re",
            Connectivity::bernoulli(0..n as u32, 50, 0.1, 3).unwrap(),
            Weights::Uniform(0.05),
            Delays::Uniform(1),
        )
        .unwrap();
        let v0: Vec<f64> = (0..n)
            .map(|i| -60.0 + 10.0 * ((i * 7919) % 1000) as f64 / 1000.0)
            .collect();
        b.set_state(lif, "v", &v0).unwrap();
        let r = [b.record_spikes(lif).unwrap(), b.record_spikes(res).unwrap()];
        let mut net = b.build().unwrap();
        net.run(2000).unwrap();
        let v = net.state(spikemap::snn::PopId(0), "v").unwrap().to_vec();
        (net.spikes(r[0]).clone(), net.spikes(r[1]).clone(), v)
    };
    let (a_lif, a_res, a_v) = run(true);
    let (b_lif, b_res, b_v) = run(false);
    assert!(a_lif.len() > 100);
    assert_eq!(a_lif.ids, b_lif.ids);
    assert_eq!(a_lif.steps, b_lif.steps);
    assert_eq!(a_res.steps, b_res.steps);
    for (x, y) in a_res.payloads.iter().zip(&b_res.payloads) {
        assert!((x - y).abs() < 1e-9);
    }
    for (x, y) in a_v.iter().zip(&b_v) {
        assert!((x - y).abs() < 1e-9, "{x} vs {y}");
    }
}

/// The `(pre, post)` lists of a random projection.
fn random_pairs(pre: std::ops::Range<u32>, n_post: u32, p: f64, seed: u64) -> (Vec<u32>, Vec<u32>) {
    match Connectivity::bernoulli(pre, n_post, p, seed).expect("valid p") {
        Connectivity::Pairs { pre, post } => (pre, post),
        other => panic!("random connectivity is a pair list, got {other:?}"),
    }
}

#[test]
fn random_connectivity_takes_each_pair_with_probability_p() {
    // Every target of every row equally likely, rows binomial.
    let (rows, n_post, p) = (20_000u32, 50u32, 0.1);
    let (pre, post) = random_pairs(0..rows, n_post, p, 11);
    let mut per_target = vec![0u32; n_post as usize];
    let mut degree = vec![0u32; rows as usize];
    for (k, (&i, &j)) in pre.iter().zip(&post).enumerate() {
        per_target[j as usize] += 1;
        degree[i as usize] += 1;
        // Rows in order, targets increasing within a row (no pair twice).
        if k > 0 && pre[k - 1] == i {
            assert!(post[k - 1] < j, "row {i}: targets out of order");
        } else if k > 0 {
            assert!(pre[k - 1] < i, "rows out of order");
        }
    }
    let sd = (p * (1.0 - p) / rows as f64).sqrt();
    for (j, &c) in per_target.iter().enumerate() {
        let f = c as f64 / rows as f64;
        assert!(
            (f - p).abs() < 5.0 * sd,
            "target {j}: frequency {f}, expected {p}"
        );
    }
    let mean = degree.iter().map(|&d| d as f64).sum::<f64>() / rows as f64;
    let var = degree
        .iter()
        .map(|&d| (d as f64 - mean).powi(2))
        .sum::<f64>()
        / rows as f64;
    let (m0, v0) = (n_post as f64 * p, n_post as f64 * p * (1.0 - p));
    assert!(
        (mean - m0).abs() < 5.0 * (v0 / rows as f64).sqrt(),
        "mean degree {mean}, expected {m0}"
    );
    assert!(
        (var / v0 - 1.0).abs() < 0.1,
        "degree variance {var}, expected {v0}"
    );
}

#[test]
fn random_connectivity_edge_probabilities_and_ranges() {
    assert_eq!(random_pairs(0..30, 40, 0.0, 1), (vec![], vec![]));
    let (pre, post) = random_pairs(3..6, 4, 1.0, 1);
    assert_eq!(pre, vec![3, 3, 3, 3, 4, 4, 4, 4, 5, 5, 5, 5]);
    assert_eq!(post, vec![0, 1, 2, 3, 0, 1, 2, 3, 0, 1, 2, 3]);
    // A row is the same whatever range it is drawn in (a stream per row).
    let whole = random_pairs(0..40, 300, 0.05, 9);
    let part = random_pairs(10..20, 300, 0.05, 9);
    let rows: Vec<(u32, u32)> = whole
        .0
        .iter()
        .zip(&whole.1)
        .filter(|(&i, _)| (10..20).contains(&i))
        .map(|(&i, &j)| (i, j))
        .collect();
    let drawn: Vec<(u32, u32)> = part.0.iter().zip(&part.1).map(|(&i, &j)| (i, j)).collect();
    assert_eq!(rows, drawn);
    assert!(!drawn.is_empty());
    // Another seed, another graph.
    assert_ne!(random_pairs(0..40, 300, 0.05, 10), whole);
    // Far more synapses than any machine holds: refused before any draw.
    let err = Connectivity::bernoulli(0..u32::MAX, u32::MAX, 0.5, 1).unwrap_err();
    assert!(
        matches!(err, spikemap::Error::InvalidParameter { name: "p", .. }),
        "{err}"
    );
    assert!(err.to_string().contains("at most 4294967296"), "{err}");
}

/// A LIF source of `n` neurons (no inputs) into `n` LIF neurons through one
/// projection of `delay` steps, in the clock mode with `delivery`.
fn long_delay_network(
    n: usize,
    delay: u16,
    mode: Mode,
    delivery: Delivery,
) -> spikemap::Result<Network> {
    let mut b = NetworkBuilder::new(0.1)?;
    b.mode(mode).delivery(delivery);
    let drive = LifParams {
        v_rest_mv: -40.0, // above threshold: fires on its own
        ..LifParams::cuba()
    };
    let src = b.add_population("src", n, CubaLif::new(drive))?;
    let dst = b.add_population("dst", n, CubaLif::new(LifParams::cuba()))?;
    b.connect(
        src,
        dst,
        "exc",
        Connectivity::OneToOne,
        Weights::Uniform(20.0),
        Delays::Uniform(delay.into()),
    )?;
    b.record_spikes(dst)?;
    b.build()
}

#[test]
fn a_population_without_inputs_keeps_no_delay_ring_and_rings_beyond_the_cap_are_refused() {
    // The source's ring (65,535 slots x 2 channels x 100,000 neurons, 97 GB)
    // was allocated although nothing ever fills it, and the failed
    // allocation aborted the process.
    let net = long_delay_network(100_000, u16::MAX, Mode::Clock, Delivery::Auto).unwrap();
    assert!(net.memory_bytes() < 1 << 30, "{} bytes", net.memory_bytes());
    // With its one slot an input-less population steps as before: the
    // clock run (the target on a ring of 31 slots) fires the event mode's
    // spikes, which keep no rings.
    let spikes = |mode| {
        let mut net = long_delay_network(4, 30, mode, Delivery::Ring).unwrap();
        net.run(2_000).unwrap();
        let s = net.spikes(spikemap::snn::SpikeRecId(0));
        (s.ids.clone(), s.steps.clone())
    };
    let clock = spikes(Mode::Clock);
    assert!(clock.0.len() > 10, "{} spikes", clock.0.len());
    assert_eq!(clock, spikes(Mode::Event));
    // A ring the cap refuses is an error before anything is allocated.
    let Err(err) = long_delay_network(100_000, u16::MAX, Mode::Clock, Delivery::Ring) else {
        panic!("a ring of 97 GB was accepted");
    };
    assert!(
        matches!(err, Error::InvalidParameter { name: "delays", .. }),
        "{err}"
    );
    assert!(
        err.to_string().contains(&MAX_RING_BYTES.to_string()),
        "{err}"
    );
}

#[test]
fn full_spike_recorders_count_what_they_drop_and_clearing_makes_room() {
    let mut b = NetworkBuilder::new(0.1).unwrap();
    b.seed(3).max_recorded_spikes(500);
    let p = b
        .add_population("p", 100, PoissonSource::new(500.0))
        .unwrap();
    let q = b
        .add_population("q", 100, PoissonSource::new(500.0))
        .unwrap();
    let (rp, rq) = (b.record_spikes(p).unwrap(), b.record_spikes(q).unwrap());
    let mut net = b.build().unwrap();
    // About 2 x 1,000 spikes: the run goes to its end and says so.
    let err = net.run(200).unwrap_err();
    assert!(
        matches!(
            err,
            Error::InvalidParameter {
                name: "max_recorded_spikes",
                ..
            }
        ),
        "{err}"
    );
    assert!(
        err.to_string().contains(&net.dropped_spikes().to_string()),
        "{err}"
    );
    assert_eq!(net.current_step(), 200);
    let (sp, sq) = (net.spikes(rp), net.spikes(rq));
    assert!(sp.len() + sq.len() <= 500);
    assert!(sp.len() + sq.len() > 400, "{} + {}", sp.len(), sq.len());
    // Every spike is either held or counted as dropped, none lost unseen.
    let fired = net.stats().spikes();
    assert_eq!((sp.len() + sq.len()) as u64 + net.dropped_spikes(), fired);
    assert!(net.dropped_spikes() > 1000);
    // A step's spikes are held whole or not at all, in step order.
    assert!(sp.steps.windows(2).all(|w| w[0] <= w[1]));
    net.clear_records();
    assert_eq!(net.dropped_spikes(), 0);
    net.run(10).unwrap();
    assert!(!net.spikes(rp).is_empty() && net.dropped_spikes() == 0);
}

#[test]
fn the_state_values_a_run_will_record_are_known_before_it() {
    let mut b = NetworkBuilder::new(0.1).unwrap();
    let p = b
        .add_population("p", 10, PoissonSource::new(100.0))
        .unwrap();
    b.record_state(p, "rate_hz", &[0, 3, 7, 9, 2], 3).unwrap();
    b.record_state(p, "rate_hz", &[1], 1).unwrap();
    let mut net = b.build().unwrap();
    for steps in [10, 7, 1, 0, 3, 29] {
        let predicted = net.state_values_after(steps);
        net.run(steps).unwrap();
        let held: usize = (0..2)
            .map(|r| net.state_trace(spikemap::snn::StateRecId(r)).values.len())
            .sum();
        assert_eq!(held as u128, predicted, "after {steps} more steps");
    }
}

#[test]
fn a_huge_jitter_or_payload_width_is_refused_not_wrapped_round() {
    use spikemap::snn::{Relay, SpikeInput, MAX_SIGNIFICANT_BITS};
    let build = || {
        let mut b = NetworkBuilder::new(0.1).unwrap();
        let s = b.add_population("s", 1, SpikeInput).unwrap();
        let r = b.add_population("r", 1, Relay).unwrap();
        (b, s, r)
    };
    let jitter = Noise {
        jitter_ms: 1e300,
        ..Noise::default()
    };
    // After the projection: 5 + u64::MAX steps must not read as 4.
    let (mut b, s, r) = build();
    b.connect(
        s,
        r,
        "in",
        Connectivity::OneToOne,
        Weights::Uniform(1.0),
        Delays::Uniform(5),
    )
    .unwrap();
    let err = b.set_noise(s, jitter).unwrap_err();
    assert!(
        matches!(
            err,
            Error::InvalidParameter {
                name: "jitter_ms",
                ..
            }
        ),
        "{err}"
    );
    // A jitter within the ring, then a projection whose delay it pushes
    // past the ring.
    let (mut b, s, r) = build();
    let within = Noise {
        jitter_ms: 6000.0,
        ..Noise::default()
    };
    b.set_noise(s, within).unwrap();
    let err = b
        .connect(
            s,
            r,
            "in",
            Connectivity::OneToOne,
            Weights::Uniform(1.0),
            Delays::Uniform(5_600),
        )
        .unwrap_err();
    assert!(
        matches!(err, Error::InvalidParameter { name: "delays", .. }),
        "{err}"
    );
    // Payload widths an f64 can not carry.
    let (mut b, s, _) = build();
    for bits in [MAX_SIGNIFICANT_BITS + 1, 60, u8::MAX] {
        let noise = Noise {
            payload_bits: bits,
            ..Noise::default()
        };
        let err = b.set_noise(s, noise).unwrap_err();
        assert!(
            matches!(
                err,
                Error::InvalidParameter {
                    name: "payload_bits",
                    ..
                }
            ),
            "{err}"
        );
    }
    let widest = Noise {
        payload_bits: MAX_SIGNIFICANT_BITS,
        ..Noise::default()
    };
    b.set_noise(s, widest).unwrap();
}

#[test]
fn a_huge_dense_projection_is_refused_where_it_would_be_listed_or_sorted() {
    use spikemap::snn::{ProjId, SpikeInput, MAX_LISTED_SYNAPSES};
    // 3.6e9 synapses stored as one weight: the default delivery builds;
    // listing them (65 GB) or sorting them by delay (14 GB) aborted.
    let build = |delivery: Delivery| {
        let mut b = NetworkBuilder::new(0.1).unwrap();
        b.delivery(delivery);
        let a = b.add_population("a", 60_000, SpikeInput).unwrap();
        let c = b
            .add_population("c", 60_000, CubaLif::new(LifParams::cuba()))
            .unwrap();
        b.connect(
            a,
            c,
            "exc",
            Connectivity::Dense,
            Weights::Uniform(1.0),
            Delays::Uniform(2),
        )
        .unwrap();
        b.build()
    };
    let Err(err) = build(Delivery::Sorted) else {
        panic!("sorted delivery of 3.6e9 synapses built")
    };
    assert!(
        matches!(
            err,
            Error::InvalidParameter {
                name: "delivery",
                ..
            }
        ),
        "{err}"
    );
    let net = build(Delivery::Auto).unwrap();
    let err = net.projection(ProjId(0)).unwrap_err();
    assert!(
        err.to_string().contains(&MAX_LISTED_SYNAPSES.to_string()),
        "{err}"
    );
}
