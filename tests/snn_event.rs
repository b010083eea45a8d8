//! The event-driven mode against the clock mode, and the clock mode's
//! delay-sorted delivery against its ring: random networks of every
//! event-driven model, with delays, graded spikes, jitter and drop-out,
//! give the same spikes in all of them.

use spikemap::rng::Rng;
use spikemap::snn::{
    Connectivity, CubaLif, Delays, Delivery, Demodulator, FractionalBinder, LifParams, Mode,
    Network, NetworkBuilder, Noise, PeriodicSource, PhaseDiff, PhaseMult, PhaseSum, PopId,
    Quadrature, RateReadout, Relay, Resonator, ResonatorParams, SpikeInput, SpikeRecId,
    SpikeTimesSource, Weights,
};

const P: u64 = 16;
const DT: f64 = 0.5;

struct Built {
    net: Network,
    recs: Vec<SpikeRecId>,
    /// Populations whose payloads carry a resonator's rounding.
    inexact: Vec<bool>,
    /// LIF populations.
    lif: Vec<bool>,
}

/// A random network; the same `seed` gives the same network in either mode.
fn random_network(seed: u64, mode: Mode) -> Built {
    random_network_delivered(seed, mode, Delivery::Auto)
}

/// [`random_network`] with the clock mode's delivery set.
fn random_network_delivered(seed: u64, mode: Mode, delivery: Delivery) -> Built {
    random_network_configured(seed, mode, |b| {
        b.delivery(delivery);
    })
}

/// [`random_network`] with further builder settings.
fn random_network_configured(
    seed: u64,
    mode: Mode,
    configure: impl FnOnce(&mut NetworkBuilder),
) -> Built {
    let mut rng = Rng::new(seed);
    let period = P as f64 * DT;
    let mut b = NetworkBuilder::new(DT).unwrap();
    b.seed(seed).mode(mode);
    configure(&mut b);
    let mut pops: Vec<(PopId, usize, &'static str)> = Vec::new();
    let mut inexact = Vec::new();
    let n_pops = 3 + rng.below(5) as usize;
    // Sources first, so every target has something upstream.
    let n = 1 + rng.below(6) as usize;
    let phases = (0..n).map(|_| rng.uniform()).collect();
    let payloads = (0..n).map(|_| 0.5 + rng.uniform()).collect();
    let src = PeriodicSource::new(period, phases)
        .with_payloads(payloads)
        .active_between(0.0, period * (1 + rng.below(6)) as f64);
    pops.push((b.add_population("periodic", n, src).unwrap(), n, "src"));
    inexact.push(false);
    let n = 1 + rng.below(4) as usize;
    let times = (0..n)
        .map(|_| {
            let mut t: Vec<u64> = (0..rng.below(6)).map(|_| rng.below(120)).collect();
            t.sort_unstable();
            t
        })
        .collect();
    pops.push((
        b.add_population("times", n, SpikeTimesSource::from_steps(times))
            .unwrap(),
        n,
        "src",
    ));
    inexact.push(false);
    let n = 1 + rng.below(4) as usize;
    pops.push((
        b.add_population("input", n, SpikeInput).unwrap(),
        n,
        "input",
    ));
    inexact.push(false);
    for k in 0..n_pops {
        let n = 1 + rng.below(7) as usize;
        let name = format!("p{k}");
        let (id, kind) = match rng.below(8) {
            0 => (
                b.add_population(&name, n, PhaseSum::new(period)).unwrap(),
                "ab",
            ),
            1 => (
                b.add_population(&name, n, PhaseDiff::new(period)).unwrap(),
                "ab",
            ),
            2 => (
                b.add_population(&name, n, PhaseMult::new(period, 0.5 + 2.0 * rng.uniform()))
                    .unwrap(),
                "in",
            ),
            3 => (
                b.add_population(&name, n, FractionalBinder::new(period))
                    .unwrap(),
                "binder",
            ),
            4 => {
                // Frequencies off the step grid: no crossing sits on a boundary.
                let freq_hz = 1000.0 / period * (0.7 + 0.6 * rng.uniform());
                let tau_ms = if rng.bernoulli(0.5) {
                    f64::INFINITY
                } else {
                    5.0 + 50.0 * rng.uniform()
                };
                let r = Resonator::new(ResonatorParams {
                    freq_hz,
                    tau_ms,
                    v_th: 0.05,
                });
                (b.add_population(&name, n, r).unwrap(), "reim")
            }
            5 => {
                let q = if rng.bernoulli(0.5) {
                    Quadrature::InPhase
                } else {
                    Quadrature::Quadrature
                };
                let id = b
                    .add_population(&name, n, Demodulator::new(period, 0.25, q))
                    .unwrap();
                let at: Vec<f64> = (0..n).map(|_| 20.0 + rng.below(150) as f64).collect();
                b.set_state(id, "fire_at", &at).unwrap();
                (id, "in")
            }
            6 => {
                // Quiet (rest below threshold) or driven (rest above it).
                let lif = CubaLif::new(LifParams {
                    tau_m_ms: 3.0 + 17.0 * rng.uniform(),
                    v_rest_mv: if rng.bernoulli(0.3) {
                        -49.5
                    } else {
                        -65.0 + 10.0 * rng.uniform()
                    },
                    v_th_mv: -50.0,
                    v_reset_mv: -60.0,
                    t_ref_ms: 2.0 * rng.uniform(),
                    tau_e_ms: 1.0 + 4.0 * rng.uniform(),
                    tau_i_ms: 2.0 + 8.0 * rng.uniform(),
                    v_init_mv: -60.0 + 12.0 * rng.uniform(),
                });
                (b.add_population(&name, n, lif).unwrap(), "lif")
            }
            _ => {
                let id = b.add_population(&name, n, RateReadout::new()).unwrap();
                let ws = rng.below(60) as f64;
                b.set_state(id, "gain", &vec![0.3 + rng.uniform(); n])
                    .unwrap();
                b.set_state(id, "win_start", &vec![ws; n]).unwrap();
                b.set_state(id, "win_end", &vec![ws + 20.0 + rng.below(80) as f64; n])
                    .unwrap();
                (id, "in")
            }
        };
        pops.push((id, n, kind));
        inexact.push(kind == "reim");
    }
    // Every non-source population gets one to three inputs from earlier ones.
    for t in 3..pops.len() {
        let (post, n_post, kind) = pops[t];
        let channels: &[&str] = match kind {
            "ab" => &["a", "b"],
            "reim" => &["re", "im"],
            "binder" => &["axis", "alpha"],
            "lif" => &["exc", "inh"],
            _ => &["in"],
        };
        // LIF weights are mV: large enough that inputs make it fire.
        let scale = if kind == "lif" { 12.0 } else { 1.0 };
        for _ in 0..1 + rng.below(3) {
            let (pre, n_pre, _) = pops[rng.below(t as u64) as usize];
            if inexact[pops.iter().position(|p| p.0 == pre).unwrap()] {
                inexact[t] = true;
            }
            let channel = channels[rng.below(channels.len() as u64) as usize];
            let (conn, n_syn) = match rng.below(4) {
                0 if n_pre == n_post => (Connectivity::OneToOne, n_pre),
                1 => {
                    let m = 1 + rng.below(8) as usize;
                    let pre_i = (0..m).map(|_| rng.below(n_pre as u64) as u32).collect();
                    let post_i = (0..m).map(|_| rng.below(n_post as u64) as u32).collect();
                    (
                        Connectivity::Pairs {
                            pre: pre_i,
                            post: post_i,
                        },
                        m,
                    )
                }
                2 if n_pre % 2 == 0 && n_post % 2 == 0 => (
                    Connectivity::BlockDiagonal { blocks: 2 },
                    n_pre / 2 * n_post / 2,
                ),
                _ => (Connectivity::Dense, n_pre * n_post),
            };
            let weights = if rng.bernoulli(0.5) {
                Weights::Uniform(scale * (0.2 + rng.uniform()))
            } else {
                Weights::PerSynapse(
                    (0..n_syn)
                        .map(|_| scale * (rng.uniform() * 2.0 - 0.5))
                        .collect(),
                )
            };
            let delays = if rng.bernoulli(0.2) {
                // Delay 1: accumulated targets sum at emission.
                Delays::Uniform(1)
            } else if rng.bernoulli(0.3) {
                Delays::Uniform(1 + rng.below(2 * P))
            } else {
                Delays::PerSynapse((0..n_syn).map(|_| 1 + rng.below(2 * P) as u16).collect())
            };
            b.connect(pre, post, channel, conn, weights, delays)
                .unwrap();
        }
    }
    for &(id, _, _) in &pops {
        if rng.bernoulli(0.3) {
            b.set_noise(
                id,
                Noise {
                    jitter_ms: DT * 2.5 * rng.uniform(),
                    drop_prob: 0.2 * rng.uniform(),
                    payload_bits: [0u8, 0, 4, 12][rng.below(4) as usize],
                },
            )
            .unwrap();
        }
    }
    let recs = pops.iter().map(|p| b.record_spikes(p.0).unwrap()).collect();
    let mut net = b.build().unwrap();
    let (input, n_in, _) = pops[2];
    let injected: Vec<(u32, u64, f64)> = (0..rng.below(12))
        .map(|_| {
            (
                rng.below(n_in as u64) as u32,
                rng.below(150),
                rng.uniform() * 3.0 - 1.0,
            )
        })
        .collect();
    net.inject(input, &injected).unwrap();
    let lif = pops.iter().map(|p| p.2 == "lif").collect();
    Built {
        net,
        recs,
        inexact,
        lif,
    }
}

#[test]
fn event_mode_gives_the_clock_modes_spikes_on_random_networks() {
    let (mut total_spikes, mut lif_spikes) = (0, 0);
    for seed in 0..300 {
        let mut clock = random_network(seed, Mode::Clock);
        let mut event = random_network(seed, Mode::Event);
        assert_eq!(clock.net.mode(), Mode::Clock);
        assert_eq!(event.net.mode(), Mode::Event);
        // Two runs: persistent state across calls.
        for steps in [97, 143] {
            clock.net.run(steps).unwrap();
            event.net.run(steps).unwrap();
        }
        for (k, (&rc, &re)) in clock.recs.iter().zip(&event.recs).enumerate() {
            let (a, b) = (clock.net.spikes(rc), event.net.spikes(re));
            assert_eq!(a.ids, b.ids, "seed {seed} population {k}: ids");
            assert_eq!(a.steps, b.steps, "seed {seed} population {k}: steps");
            for (x, y) in a.payloads.iter().zip(&b.payloads) {
                if clock.inexact[k] {
                    assert!(
                        (x - y).abs() <= 1e-9 * x.abs().max(1.0),
                        "seed {seed}: {x} {y}"
                    );
                } else {
                    assert_eq!(x, y, "seed {seed} population {k}: payloads");
                }
            }
            total_spikes += a.len();
            if clock.lif[k] {
                lif_spikes += a.len();
            }
        }
        let (sc, se) = (clock.net.stats(), event.net.stats());
        assert_eq!(sc.spikes(), se.spikes(), "seed {seed}");
        assert_eq!(sc.events(), se.events(), "seed {seed}");
        assert!(se.updates() <= sc.updates(), "seed {seed}");
    }
    // The networks are not silent, LIF populations included.
    assert!(total_spikes > 3000, "{total_spikes}");
    assert!(lif_spikes > 200, "{lif_spikes}");
}

/// Asserts that two runs of random network `seed` recorded the same
/// spikes, payloads bit for bit; returns how many.
fn assert_same_spikes(a: &Built, b: &Built, seed: u64) -> usize {
    let mut total = 0;
    for (k, (&ra, &rb)) in a.recs.iter().zip(&b.recs).enumerate() {
        let (x, y) = (a.net.spikes(ra), b.net.spikes(rb));
        assert_eq!(x.ids, y.ids, "seed {seed} population {k}: ids");
        assert_eq!(x.steps, y.steps, "seed {seed} population {k}: steps");
        let bits = |p: &[f64]| p.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(
            bits(&x.payloads),
            bits(&y.payloads),
            "seed {seed} population {k}"
        );
        total += x.len();
    }
    total
}

#[test]
fn delay_sorted_delivery_gives_the_rings_spikes_bit_for_bit() {
    let mut total_spikes = 0;
    for seed in 0..300 {
        let mut ring = random_network_delivered(seed, Mode::Clock, Delivery::Ring);
        let mut sorted = random_network_delivered(seed, Mode::Clock, Delivery::Sorted);
        for steps in [97, 143] {
            ring.net.run(steps).unwrap();
            sorted.net.run(steps).unwrap();
        }
        total_spikes += assert_same_spikes(&ring, &sorted, seed);
        let (sr, ss) = (ring.net.stats(), sorted.net.stats());
        assert_eq!(
            (sr.spikes(), sr.events(), sr.updates()),
            (ss.spikes(), ss.events(), ss.updates()),
            "seed {seed}"
        );
    }
    assert!(total_spikes > 3000, "{total_spikes}");
}

#[test]
fn windowed_runs_give_the_step_by_step_spikes_bit_for_bit() {
    let mut total_spikes = 0;
    for seed in 0..300 {
        // Without the delay-1 shortcut (it keeps a network step by step).
        let mut plain = random_network_configured(seed, Mode::Clock, |b| {
            b.windowed(false).direct_delivery(false);
        });
        let mut windowed = random_network_configured(seed, Mode::Clock, |b| {
            b.direct_delivery(false);
        });
        assert_eq!(plain.net.window_steps(), 1);
        // Every random network is feed-forward: sub-windows of d_max + 1
        // steps, rings of 2 d_max + 1 slots, windows of whole sub-windows.
        let (w, l) = (windowed.net.window_steps(), windowed.net.window_sub_steps());
        assert!(l > 1 && w % l == 0 && w > l, "seed {seed}");
        assert_eq!(windowed.net.ring_slots() as u64, 2 * l - 1, "seed {seed}");
        // Runs ending inside a window, and persistent state across calls.
        for steps in [97, 1, 5, 143] {
            plain.net.run(steps).unwrap();
            windowed.net.run(steps).unwrap();
        }
        total_spikes += assert_same_spikes(&plain, &windowed, seed);
        let (sp, sw) = (plain.net.stats(), windowed.net.stats());
        assert_eq!(
            (sp.spikes(), sp.events(), sp.updates(), sp.active_steps),
            (sw.spikes(), sw.events(), sw.updates(), sw.active_steps),
            "seed {seed}"
        );
        let dropped = |s: &spikemap::snn::NetworkStats| {
            s.populations.iter().map(|p| p.dropped).collect::<Vec<_>>()
        };
        assert_eq!(dropped(sp), dropped(sw), "seed {seed}");
    }
    assert!(total_spikes > 3000, "{total_spikes}");
}

#[test]
fn auto_delivery_sorts_only_rings_beyond_the_caches() {
    use spikemap::snn::SORTED_MIN_RING_BYTES;
    let build = |n: usize, delivery: Delivery| {
        let mut b = NetworkBuilder::new(0.1).unwrap();
        // Step by step: a windowed run takes the ring.
        b.delivery(delivery).windowed(false);
        let src = b.add_population("src", 4, SpikeInput).unwrap();
        let res = Resonator::new(ResonatorParams {
            freq_hz: 10.0,
            tau_ms: f64::INFINITY,
            v_th: 1.0,
        });
        let dst = b.add_population("res", n, res).unwrap();
        b.connect(
            src,
            dst,
            "re",
            Connectivity::Dense,
            Weights::Uniform(0.1),
            Delays::Uniform(1000),
        )
        .unwrap();
        b.build().unwrap().memory_bytes()
    };
    // Two channels x 1001 slots x 8 bytes per neuron.
    let big = SORTED_MIN_RING_BYTES / (2 * 1001 * 8) + 1;
    // Beyond the threshold the ring shrinks to the due row.
    assert!(build(big, Delivery::Auto) < build(big, Delivery::Ring) / 100);
    assert_eq!(build(big, Delivery::Auto), build(big, Delivery::Sorted));
    assert_eq!(build(64, Delivery::Auto), build(64, Delivery::Ring));
    assert!(Delivery::from_name("sorted").unwrap() == Delivery::Sorted);
    assert!(Delivery::from_name("fast").is_err());
}

/// LIF neurons with rests below, just below and above threshold, kicked
/// at rare steps: gaps longer than the step-repeating horizon, predictions
/// longer than one look-ahead (wake-ups), and neurons that settle.
fn lif_network(mode: Mode) -> (Network, Vec<SpikeRecId>) {
    let mut b = NetworkBuilder::new(0.1).unwrap();
    b.mode(mode);
    let input = b.add_population("in", 3, SpikeInput).unwrap();
    let mut recs = Vec::new();
    for v_rest_mv in [-70.0, -50.0 - 1e-9, -49.0] {
        let lif = CubaLif::new(LifParams {
            v_rest_mv,
            ..LifParams::cuba()
        });
        let lif = b
            .add_population(&format!("lif{v_rest_mv}"), 3, lif)
            .unwrap();
        b.connect(
            input,
            lif,
            "exc",
            Connectivity::OneToOne,
            Weights::Uniform(160.0),
            Delays::Uniform(3),
        )
        .unwrap();
        b.connect(
            input,
            lif,
            "inh",
            Connectivity::Pairs {
                pre: vec![0, 1],
                post: vec![2, 2],
            },
            Weights::Uniform(-60.0),
            Delays::Uniform(40),
        )
        .unwrap();
        recs.push(b.record_spikes(lif).unwrap());
    }
    let mut net = b.build().unwrap();
    let kicks = [
        (0, 5),
        (1, 100),
        (2, 2000),
        (0, 9000),
        (1, 9001),
        (2, 15_000),
        (0, 30_000),
    ];
    let kicks: Vec<(u32, u64, f64)> = kicks.iter().map(|&(i, n)| (i, n, 1.0)).collect();
    net.inject(input, &kicks).unwrap();
    (net, recs)
}

#[test]
fn lif_runs_event_driven_with_the_clock_modes_spikes() {
    let (mut clock, rc) = lif_network(Mode::Clock);
    let (mut event, re) = lif_network(Mode::Event);
    for steps in [7_000, 33_000] {
        clock.run(steps).unwrap();
        event.run(steps).unwrap();
    }
    let mut per_pop = Vec::new();
    for (&a, &b) in rc.iter().zip(&re) {
        let (a, b) = (clock.spikes(a), event.spikes(b));
        assert_eq!(a.ids, b.ids);
        assert_eq!(a.steps, b.steps);
        per_pop.push(a.len());
    }
    // Quiet neurons fire on kicks only; the driven ones fire on their own
    // (about every 53 ms); the near-threshold ones once per kick.
    assert!(per_pop[0] >= 5 && per_pop[0] <= 12, "{per_pop:?}");
    assert!(per_pop[2] > 3 * 50, "{per_pop:?}");
    let (sc, se) = (clock.stats(), event.stats());
    assert_eq!(sc.spikes(), se.spikes());
    // 12 neurons x 40,000 steps on the clock; as events about one touch
    // per spike (the driven neurons' spikes are predicted, the quiet and
    // settled neurons skipped).
    assert!(
        se.updates() * 100 < sc.updates(),
        "{} {}",
        se.updates(),
        sc.updates()
    );
    // The same state where it is read, to rounding of the closed form.
    for var in ["v", "i_e", "i_i"] {
        for pop in ["lif-70", "lif-49"] {
            let read = |net: &Network| {
                let id = net.population_id(pop).expect("population");
                net.state(id, var).unwrap()
            };
            let (a, b) = (read(&clock), read(&event));
            for (x, y) in a.iter().zip(&b) {
                assert!(
                    (x - y).abs() <= 1e-9 * x.abs().max(1.0),
                    "{pop}.{var}: {x} {y}"
                );
            }
        }
    }
}

#[test]
fn event_mode_skips_work_and_counts_it() {
    // One periodic source of 8 neurons into 8 resonators, 100 cycles.
    let period = P as f64 * DT;
    let build = |mode| {
        let mut b = NetworkBuilder::new(DT).unwrap();
        b.mode(mode);
        let src = b
            .add_population(
                "src",
                8,
                PeriodicSource::new(period, (0..8).map(|k| k as f64 / 8.0).collect())
                    .active_between(0.0, period),
            )
            .unwrap();
        let res = b
            .add_population(
                "res",
                8,
                Resonator::new(ResonatorParams {
                    freq_hz: 1000.0 / period,
                    tau_ms: f64::INFINITY,
                    v_th: 0.1,
                }),
            )
            .unwrap();
        // A kick of phase -0.2 rad: crossings fall inside steps, not on
        // their boundaries (where rounding decides the step).
        for (channel, w) in [("re", 0.2f64.cos()), ("im", -(0.2f64.sin()))] {
            b.connect(
                src,
                res,
                channel,
                Connectivity::OneToOne,
                Weights::Uniform(w),
                Delays::Uniform(1),
            )
            .unwrap();
        }
        let rec = b.record_spikes(res).unwrap();
        (b.build().unwrap(), rec)
    };
    let (mut clock, rc) = build(Mode::Clock);
    let (mut event, re) = build(Mode::Event);
    clock.run(100 * P).unwrap();
    event.run(100 * P).unwrap();
    assert_eq!(clock.spikes(rc).steps, event.spikes(re).steps);
    // Each resonator fires once a cycle from its kick on.
    let fired = event.spikes(re).len() as u64;
    assert!((8 * 99..=8 * 100).contains(&fired), "{fired}");
    let st = event.stats();
    assert_eq!(st.populations[0].spikes, 8);
    assert_eq!(st.populations[1].events, 16);
    assert_eq!(st.populations[1].spikes, fired);
    assert_eq!(clock.stats().updates(), 16 * 100 * P);
    // Event mode: 8 source spikes and the resonators' spikes (the kick,
    // 0.2 rad before the crossing, lands in the step of the first spike).
    assert_eq!(st.updates(), 8 + fired);
    // Eight firing positions a cycle of 16 steps (plus cycle 0's kicks).
    assert!(st.active_steps <= 100 * P / 2 + 8, "{}", st.active_steps);
}

#[test]
fn auto_mode_picks_event_only_when_every_model_can_and_nothing_is_dense() {
    let mut b = NetworkBuilder::new(0.1).unwrap();
    b.add_population("in", 2, SpikeInput).unwrap();
    assert_eq!(b.build().unwrap().mode(), Mode::Event);
    let mut b = NetworkBuilder::new(0.1).unwrap();
    b.add_population("lif", 2, CubaLif::new(LifParams::cuba()))
        .unwrap();
    assert_eq!(b.build().unwrap().mode(), Mode::Clock);
    // All event-driven, but all-to-all: the clock mode's dense ring.
    let mut b = NetworkBuilder::new(0.1).unwrap();
    let a = b.add_population("in", 2, SpikeInput).unwrap();
    let r = b.add_population("sum", 2, PhaseSum::new(10.0)).unwrap();
    b.connect(
        a,
        r,
        "a",
        Connectivity::Dense,
        Weights::Uniform(1.0),
        Delays::Uniform(1),
    )
    .unwrap();
    assert_eq!(b.build().unwrap().mode(), Mode::Clock);
    // LIF runs event-driven when asked, but Auto keeps it on the clock.
    let mut b = NetworkBuilder::new(0.1).unwrap();
    b.mode(Mode::Event);
    b.add_population("lif", 2, CubaLif::new(LifParams::cuba()))
        .unwrap();
    assert_eq!(b.build().unwrap().mode(), Mode::Event);
    let mut b = NetworkBuilder::new(0.1).unwrap();
    b.mode(Mode::Event);
    b.add_population("poisson", 2, spikemap::snn::PoissonSource::new(10.0))
        .unwrap();
    let err = b.build().err().expect("Poisson sources are clock-driven");
    assert!(err.to_string().contains("event-driven"), "{err}");
}

#[test]
fn state_reads_and_writes_agree_between_modes() {
    let period = P as f64 * DT;
    for mode in [Mode::Clock, Mode::Event] {
        let mut b = NetworkBuilder::new(DT).unwrap();
        b.mode(mode);
        let r = b
            .add_population(
                "res",
                3,
                Resonator::new(ResonatorParams {
                    freq_hz: 1000.0 / period * 1.01,
                    tau_ms: 40.0,
                    v_th: 0.0,
                }),
            )
            .unwrap();
        let mut net = b.build().unwrap();
        net.set_state(r, "re", &[1.0, 0.0, -2.0]).unwrap();
        net.set_state_range(r, "im", 1, &[1.0, 0.5]).unwrap();
        net.run(37).unwrap();
        let re = net.state(r, "re").unwrap();
        let im = net.state(r, "im").unwrap();
        // Exact solution: z(t) = z0 e^{(-1/tau + i omega) t}.
        let t = 37.0 * DT;
        let omega = 2.0 * std::f64::consts::PI * 1000.0 / period * 1.01 * 1e-3;
        let decay = (-t / 40.0).exp();
        for (k, (z_re, z_im)) in [(1.0, 0.0), (0.0, 1.0), (-2.0, 0.5)].iter().enumerate() {
            let (c, s) = ((omega * t).cos(), (omega * t).sin());
            let want = (decay * (z_re * c - z_im * s), decay * (z_re * s + z_im * c));
            assert!((re[k] - want.0).abs() < 1e-9, "{mode:?} {k}");
            assert!((im[k] - want.1).abs() < 1e-9, "{mode:?} {k}");
        }
        assert!(net.set_state_range(r, "im", 2, &[1.0, 1.0]).is_err());
        assert!(net.inject(r, &[(0, 3, 1.0)]).is_err(), "step 3 has run");
    }
}

#[test]
fn a_spike_of_a_source_without_synapses_wakes_no_step() {
    // Source 1 of the pair list has no synapse; with one delay for all
    // synapses its spike must not mark the slot it would reach (a step
    // with nothing to do), whichever delay storage the projection has.
    for delays in [Delays::Uniform(5), Delays::PerSynapse(vec![5])] {
        let mut b = NetworkBuilder::new(DT).unwrap();
        b.mode(Mode::Event);
        let input = b.add_population("input", 2, SpikeInput).unwrap();
        let relay = b.add_population("relay", 2, Relay::new()).unwrap();
        b.connect(
            input,
            relay,
            "in",
            Connectivity::Pairs {
                pre: vec![0],
                post: vec![0],
            },
            Weights::Uniform(1.0),
            delays,
        )
        .unwrap();
        let mut net = b.build().unwrap();
        net.inject(input, &[(1, 3, 1.0)]).unwrap();
        net.run(40).unwrap();
        // The injection's step only; source 0's spike would add step 8.
        assert_eq!(net.stats().active_steps, 1);
        net.inject(input, &[(0, 50, 1.0)]).unwrap();
        net.run(40).unwrap();
        assert_eq!(net.stats().active_steps, 3);
    }
}

#[test]
fn an_idle_event_mode_run_jumps_to_its_next_event() {
    // A spike at step 3, then nothing for 2^40 steps but one host spike
    // near the end: walked step by step this ran for half an hour.
    let mut b = NetworkBuilder::new(0.1).unwrap();
    b.mode(Mode::Event);
    let src = b
        .add_population("src", 1, SpikeTimesSource::from_steps(vec![vec![3]]))
        .unwrap();
    let input = b.add_population("in", 1, SpikeInput).unwrap();
    let relay = b.add_population("relay", 1, Relay).unwrap();
    for pre in [src, input] {
        b.connect(
            pre,
            relay,
            "in",
            Connectivity::OneToOne,
            Weights::Uniform(1.0),
            Delays::Uniform(7),
        )
        .unwrap();
    }
    let rec = b.record_spikes(relay).unwrap();
    let mut net = b.build().unwrap();
    let late = (1u64 << 40) - 100;
    net.inject(input, &[(0, late, 1.0)]).unwrap();
    let t0 = std::time::Instant::now();
    net.run(1 << 40).unwrap();
    assert!(t0.elapsed().as_secs_f64() < 5.0, "{:?}", t0.elapsed());
    assert_eq!(net.current_step(), 1 << 40);
    assert_eq!(net.spikes(rec).steps, vec![10, late + 7]);
    net.run(u64::MAX).unwrap(); // to the end of time, at once
    assert_eq!(net.current_step(), u64::MAX);
}
