//! Phase-coded computation: resonator bundling, phase operators and a
//! delayed complex-weighted projection as a complex matrix-vector product.

use std::f64::consts::PI;

use spikemap::snn::{
    phase_to_delay, phase_to_position, Connectivity, Delays, NetworkBuilder, PeriodicSource,
    PhaseDiff, PhaseMult, PhaseSum, Resonator, ResonatorParams, Weights,
};

const DT: f64 = 0.1;
const PERIOD_MS: f64 = 100.0; // 1000 steps per cycle
const P: u64 = 1000;

fn resonator(v_th: f64) -> Resonator {
    Resonator::new(ResonatorParams {
        freq_hz: 1000.0 / PERIOD_MS,
        tau_ms: f64::INFINITY,
        v_th,
    })
}

fn phasor_sum(phases: &[f64]) -> (f64, f64) {
    phases.iter().fold((0.0, 0.0), |(a, b), p| {
        (a + (2.0 * PI * p).cos(), b + (2.0 * PI * p).sin())
    })
}

fn cycle_phase(re: f64, im: f64) -> f64 {
    im.atan2(re).rem_euclid(2.0 * PI) / (2.0 * PI)
}

#[test]
fn resonator_fires_at_the_phase_of_the_complex_sum_with_payload_its_modulus() {
    let phases = [0.10, 0.20, 0.25];
    let mut b = NetworkBuilder::new(DT).unwrap();
    // Active in cycle 0 only; a whole-cycle delay brings the kicks at the
    // same phases in cycle 1.
    let src = b
        .add_population(
            "in",
            3,
            PeriodicSource::new(PERIOD_MS, phases.to_vec()).active_between(0.0, PERIOD_MS),
        )
        .unwrap();
    let res = b.add_population("res", 1, resonator(0.5)).unwrap();
    b.connect(
        src,
        res,
        "re",
        Connectivity::Dense,
        Weights::Uniform(1.0),
        Delays::Uniform(P),
    )
    .unwrap();
    let rec = b.record_spikes(res).unwrap();
    let mut net = b.build().unwrap();
    assert!(net.ring_slots() as u64 > P, "the ring holds a full cycle");
    net.run(6 * P).unwrap();

    let (sr, si) = phasor_sum(&phases);
    let psi = cycle_phase(sr, si);
    assert!((psi - 0.184).abs() < 0.001, "phase of the sum {psi}");
    let spikes = net.spikes(rec);
    // No spike before the last kick of cycle 1; then one per cycle.
    assert!(
        spikes.steps.iter().all(|&s| s >= P + 250),
        "{:?}",
        spikes.steps
    );
    assert_eq!(spikes.len(), 4, "{:?}", spikes.steps);
    for (c, (&s, &payload)) in spikes.steps.iter().zip(&spikes.payloads).enumerate() {
        let want = (c as f64 + 2.0 + psi) * P as f64;
        assert!((s as f64 - want).abs() <= 1.0, "spike {s} vs {want}");
        assert!((payload - sr.hypot(si)).abs() < 1e-9, "payload {payload}");
    }
}

/// Runs two periodic inputs (phases `a`, `b`) through a two-channel
/// operator for `cycles` cycles and returns its spike steps.
fn run_binary_op<M: spikemap::snn::NeuronModel>(
    op: M,
    a: f64,
    b_phase: f64,
    cycles: u64,
) -> Vec<u64> {
    let mut b = NetworkBuilder::new(DT).unwrap();
    let sa = b
        .add_population("a", 1, PeriodicSource::new(PERIOD_MS, vec![a]))
        .unwrap();
    let sb = b
        .add_population("b", 1, PeriodicSource::new(PERIOD_MS, vec![b_phase]))
        .unwrap();
    let out = b.add_population("op", 1, op).unwrap();
    // Whole-cycle delays: the inputs arrive at their own phases.
    b.connect(
        sa,
        out,
        "a",
        Connectivity::OneToOne,
        Weights::Uniform(1.0),
        Delays::Uniform(P),
    )
    .unwrap();
    b.connect(
        sb,
        out,
        "b",
        Connectivity::OneToOne,
        Weights::Uniform(1.0),
        Delays::Uniform(P),
    )
    .unwrap();
    let rec = b.record_spikes(out).unwrap();
    let mut net = b.build().unwrap();
    net.run(cycles * P).unwrap();
    net.spikes(rec).steps.clone()
}

fn assert_settles_at(spikes: &[u64], want_phase: f64, from_cycle: u64, cycles: u64) {
    let want = phase_to_position(want_phase, P);
    let late: Vec<u64> = spikes
        .iter()
        .copied()
        .filter(|&s| s >= from_cycle * P)
        .collect();
    assert_eq!(
        late.len() as u64,
        cycles - from_cycle,
        "one spike per cycle: {spikes:?}"
    );
    for s in late {
        let pos = s % P;
        let err = (pos as i64 - want as i64).rem_euclid(P as i64);
        assert!(
            err.min(P as i64 - err) <= 1,
            "spike at position {pos}, want {want}"
        );
    }
}

#[test]
fn phase_sum_binds() {
    for (a, b, want) in [(0.30, 0.45, 0.75), (0.45, 0.70, 0.15)] {
        let spikes = run_binary_op(PhaseSum::new(PERIOD_MS), a, b, 8);
        // Inputs first arrive in cycle 1; the documented transient is at
        // most one cycle, so from cycle 3 on every spike is exact.
        assert_settles_at(&spikes, want, 3, 8);
        // The output is exact from its first spike (no spurious spikes).
        for s in &spikes {
            assert_eq!(s % P, phase_to_position(want, P), "{spikes:?}");
        }
    }
}

#[test]
fn phase_diff_unbinds() {
    for (a, b, want) in [(0.60, 0.15, 0.45), (0.15, 0.60, 0.55)] {
        let spikes = run_binary_op(PhaseDiff::new(PERIOD_MS), a, b, 8);
        assert_settles_at(&spikes, want, 3, 8);
        for s in &spikes {
            assert_eq!(
                s % P,
                phase_to_position(want, P),
                "no spurious spike: {spikes:?}"
            );
        }
    }
}

#[test]
fn phase_mult_scales_the_signed_phase() {
    let mut b = NetworkBuilder::new(DT).unwrap();
    let src = b
        .add_population("x", 1, PeriodicSource::new(PERIOD_MS, vec![0.9]))
        .unwrap();
    let op = b
        .add_population("mult", 1, PhaseMult::new(PERIOD_MS, 2.5))
        .unwrap();
    b.connect(
        src,
        op,
        "in",
        Connectivity::OneToOne,
        Weights::Uniform(1.0),
        Delays::Uniform(P),
    )
    .unwrap();
    let rec = b.record_spikes(op).unwrap();
    let mut net = b.build().unwrap();
    net.run(8 * P).unwrap();
    let spikes = &net.spikes(rec).steps;
    // signed(0.9) = -0.1; x 2.5 = -0.25 = 0.75 (not 0.9 x 2.5 = 0.25).
    assert_settles_at(spikes, 0.75, 3, 8);
    // Input first arrives at step 1900; the target 750 lies before it, so
    // the first output is in cycle 2.
    assert_eq!(spikes[0], 2 * P + 750);
}

#[test]
#[allow(clippy::needless_range_loop)]
fn delayed_complex_projection_computes_a_complex_matrix_vector_product() {
    let (k, m) = (12usize, 7usize);
    let mut rng = spikemap::rng::Rng::new(42);
    let x_phase: Vec<f64> = (0..k).map(|_| rng.uniform()).collect();
    let w_phase: Vec<f64> = (0..k * m).map(|_| rng.uniform()).collect();
    let w_mag: Vec<f64> = (0..k * m).map(|_| rng.uniform_range(0.2, 1.0)).collect();

    let mut b = NetworkBuilder::new(DT).unwrap();
    let src = b
        .add_population(
            "x",
            k,
            PeriodicSource::new(PERIOD_MS, x_phase.clone()).active_between(0.0, PERIOD_MS),
        )
        .unwrap();
    let res = b.add_population("y", m, resonator(0.0)).unwrap();
    let delays: Vec<u64> = w_phase.iter().map(|&p| phase_to_delay(p, P)).collect();
    b.connect(
        src,
        res,
        "re",
        Connectivity::Dense,
        Weights::PerSynapse(w_mag.clone()),
        Delays::from_steps(&delays).unwrap(),
    )
    .unwrap();
    let ids: Vec<u32> = (0..m as u32).collect();
    let re = b.record_state(res, "re", &ids, P).unwrap();
    let im = b.record_state(res, "im", &ids, P).unwrap();
    let rec = b.record_spikes(res).unwrap();
    let mut net = b.build().unwrap();
    net.run(4 * P).unwrap();

    // Arithmetic: y_j = sum_k W_jk x_k, W_jk = |W| e^{i 2 pi phi_jk}.
    let mut y_exact = vec![(0.0, 0.0); m];
    let mut y_quant = vec![(0.0, 0.0); m];
    for j in 0..m {
        for kk in 0..k {
            let s = kk * m + j; // row-major by source
            let ang = 2.0 * PI * (x_phase[kk] + w_phase[s]);
            y_exact[j].0 += w_mag[s] * ang.cos();
            y_exact[j].1 += w_mag[s] * ang.sin();
            let q = (phase_to_position(x_phase[kk], P) + delays[s]) as f64 / P as f64;
            y_quant[j].0 += w_mag[s] * (2.0 * PI * q).cos();
            y_quant[j].1 += w_mag[s] * (2.0 * PI * q).sin();
        }
    }
    // After the last arrival (< 2P), at a cycle boundary the state is
    // conj(y) (z(t) = e^{i omega t} conj(y)).
    let (tre, tim) = (net.state_trace(re), net.state_trace(im));
    let row = tre.steps.iter().position(|&s| s == 2 * P).unwrap();
    for j in 0..m {
        let zr = tre.values[row * m + j];
        let zi = tim.values[row * m + j];
        // Sampled after step 2P: z(t_{2P+1}), one step of rotation past the boundary.
        let w = 2.0 * PI / P as f64;
        let (br, bi) = (zr * w.cos() + zi * w.sin(), -zr * w.sin() + zi * w.cos());
        assert!(
            (br - y_quant[j].0).abs() < 1e-9 && (-bi - y_quant[j].1).abs() < 1e-9,
            "{j}"
        );
        let err = (y_quant[j].0 - y_exact[j].0).hypot(y_quant[j].1 - y_exact[j].1);
        assert!(err < k as f64 * PI / P as f64, "quantisation error {err}");
    }
    // The spikes carry the product: phase arg(y) within a step, payload |y|.
    let first = net.spikes(rec).first_in_window(m, 2 * P, 3 * P);
    for j in 0..m {
        let (s, payload) = first[j].expect("every readout fires");
        let want = cycle_phase(y_quant[j].0, y_quant[j].1) * P as f64;
        let d = ((s % P) as f64 - want).rem_euclid(P as f64);
        assert!(
            d.min(P as f64 - d) <= 1.0,
            "neuron {j}: spike {s}, phase {want}"
        );
        assert!((payload - y_quant[j].0.hypot(y_quant[j].1)).abs() < 1e-9);
    }
}

/// A dense delayed projection large enough for blocks split over two
/// threads (two delayed inputs, per-synapse weights on one, jitter and
/// drop-out on a source): the windowed run at one and two threads gives
/// the step-by-step run's spikes and resonator states bit for bit.
#[test]
fn windowed_blocks_give_the_step_by_step_result_at_one_and_two_threads() {
    use spikemap::rng::Rng;
    use spikemap::snn::Noise;
    let (n_src, n_res, p) = (256, 1500, 200u64);
    let build = |windowed: bool, threads: usize| {
        let mut rng = Rng::new(5);
        let mut b = NetworkBuilder::new(DT).unwrap();
        b.seed(3).windowed(windowed).threads(threads).unwrap();
        let period = p as f64 * DT;
        let phases = (0..n_src).map(|_| rng.uniform()).collect();
        let a = b
            .add_population("a", n_src, PeriodicSource::new(period, phases))
            .unwrap();
        let phases = (0..n_src).map(|_| rng.uniform()).collect();
        let c = b
            .add_population("c", n_src, PeriodicSource::new(period, phases))
            .unwrap();
        b.set_noise(
            c,
            Noise {
                jitter_ms: 0.35,
                drop_prob: 0.1,
                payload_bits: 0,
            },
        )
        .unwrap();
        let res = Resonator::new(ResonatorParams {
            freq_hz: 1000.0 / period,
            tau_ms: 50.0,
            v_th: 0.02,
        });
        let r = b.add_population("res", n_res, res).unwrap();
        let delays = |rng: &mut Rng| {
            let d = (0..n_src * n_res).map(|_| phase_to_delay(rng.uniform(), p) as u16);
            Delays::PerSynapse(d.collect())
        };
        let d = delays(&mut rng);
        b.connect(a, r, "re", Connectivity::Dense, Weights::Uniform(0.01), d)
            .unwrap();
        let w = (0..n_src * n_res)
            .map(|_| rng.uniform() * 0.02 - 0.01)
            .collect();
        let d = delays(&mut rng);
        b.connect(c, r, "im", Connectivity::Dense, Weights::PerSynapse(w), d)
            .unwrap();
        let rec = b.record_spikes(r).unwrap();
        let mut net = b.build().unwrap();
        for steps in [333, 1, 900] {
            net.run(steps).unwrap();
        }
        let state: Vec<u64> = ["re", "im"]
            .iter()
            .flat_map(|v| net.state(r, v).unwrap())
            .map(f64::to_bits)
            .collect();
        let s = net.spikes(rec);
        let spikes = (s.ids.clone(), s.steps.clone(), s.payloads.clone());
        (net.window_steps(), spikes, state, net.stats().events())
    };
    let plain = build(false, 1);
    assert_eq!(plain.0, 1);
    assert!(plain.1 .0.len() > 1000, "{} spikes", plain.1 .0.len());
    for threads in [1, 2] {
        let windowed = build(true, threads);
        assert!(windowed.0 > p, "windows of several cycles");
        assert_eq!(windowed.1, plain.1, "spikes at {threads} threads");
        assert_eq!(windowed.2, plain.2, "states at {threads} threads");
        assert_eq!(windowed.3, plain.3, "events at {threads} threads");
    }
}
