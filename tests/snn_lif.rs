//! LIF correctness: closed-form membrane trajectory and inter-spike interval
//! under constant drive, delays and synaptic input timing.

use spikemap::snn::{
    Connectivity, CubaLif, Delays, LifParams, NetworkBuilder, SpikeTimesSource, Weights,
};

fn driven() -> LifParams {
    // E_l above threshold: a constant drive of E_l - V_th = 1 mV.
    LifParams::cuba()
}

#[test]
fn constant_drive_matches_closed_form_trajectory_and_isi() {
    let p = driven();
    let dt = 0.1;
    let mut b = NetworkBuilder::new(dt).unwrap();
    let lif = b.add_population("lif", 1, CubaLif::new(p.clone())).unwrap();
    let rec = b.record_spikes(lif).unwrap();
    let v = b.record_state(lif, "v", &[0], 1).unwrap();
    let mut net = b.build().unwrap();
    net.run(3000).unwrap();
    let spikes = net.spikes(rec);
    assert!(spikes.len() >= 4, "{} spikes", spikes.len());

    // Inter-spike interval: refractory R steps (v held on R - 1 of them),
    // then the first whole step at which E_l + (V_r - E_l) e^{-t/tau} > V_th.
    let r = (p.t_ref_ms / dt + 1e-3).floor();
    let t_cross_ms = p.tau_m_ms * ((p.v_reset_mv - p.v_rest_mv) / (p.v_th_mv - p.v_rest_mv)).ln();
    let isi_continuous_ms = p.t_ref_ms + t_cross_ms;
    let isi_steps = (r - 1.0) as u64 + (t_cross_ms / dt).ceil() as u64;
    for w in spikes.steps.windows(2) {
        assert_eq!(w[1] - w[0], isi_steps);
        assert!(((w[1] - w[0]) as f64 * dt - isi_continuous_ms).abs() < dt);
    }
    // The first spike: from V_init = V_r with no refractory period.
    assert_eq!(spikes.steps[0], (t_cross_ms / dt).ceil() as u64 - 1);

    // Trajectory between the first two spikes against the closed form.
    let trace = net.state_trace(v);
    let k = spikes.steps[0] as usize;
    for (s, &val) in trace.steps.iter().zip(&trace.values) {
        let s = *s as usize;
        if s <= k {
            // v after step s is v(t_{s+1}) from V_r at t_0.
            let t = (s + 1) as f64 * dt;
            let want = p.v_rest_mv + (p.v_reset_mv - p.v_rest_mv) * (-t / p.tau_m_ms).exp();
            if s < k {
                assert!((val - want).abs() < 1e-9, "step {s}: {val} vs {want}");
            }
        } else if s < k + r as usize {
            assert_eq!(val, p.v_reset_mv, "held while refractory at step {s}");
        } else if s < spikes.steps[1] as usize {
            let m = (s - (k + r as usize) + 1) as f64;
            let want = p.v_rest_mv + (p.v_reset_mv - p.v_rest_mv) * (-m * dt / p.tau_m_ms).exp();
            assert!((val - want).abs() < 1e-9, "step {s}: {val} vs {want}");
        }
    }
}

#[test]
fn input_spike_with_delay_d_arrives_at_step_n_plus_d() {
    let p = LifParams {
        v_rest_mv: -70.0,
        v_init_mv: -70.0,
        ..LifParams::cuba()
    };
    for delay in [1u64, 3, 17] {
        let mut b = NetworkBuilder::new(0.1).unwrap();
        let src = b
            .add_population("src", 1, SpikeTimesSource::from_steps(vec![vec![10]]))
            .unwrap();
        let lif = b.add_population("lif", 1, CubaLif::new(p.clone())).unwrap();
        b.connect(
            src,
            lif,
            "exc",
            Connectivity::Dense,
            Weights::Uniform(2.0),
            Delays::Uniform(delay),
        )
        .unwrap();
        let ie = b.record_state(lif, "i_e", &[0], 1).unwrap();
        let mut net = b.build().unwrap();
        net.run(60).unwrap();
        let tr = net.state_trace(ie);
        let first = tr.values.iter().position(|&x| x != 0.0).unwrap() as u64;
        // Delivered at the start of step 10 + d, then decayed by that step.
        assert_eq!(first, 10 + delay);
        let a_e = (-0.1f64 / p.tau_e_ms).exp();
        assert!((tr.values[first as usize] - 2.0 * a_e).abs() < 1e-12);
    }
}

#[test]
fn inhibitory_channel_lowers_the_membrane() {
    let p = LifParams {
        v_rest_mv: -60.0,
        v_init_mv: -60.0,
        ..LifParams::cuba()
    };
    let mut b = NetworkBuilder::new(0.1).unwrap();
    let src = b
        .add_population("src", 1, SpikeTimesSource::from_steps(vec![vec![0]]))
        .unwrap();
    let lif = b.add_population("lif", 1, CubaLif::new(p.clone())).unwrap();
    b.connect(
        src,
        lif,
        "inh",
        Connectivity::OneToOne,
        Weights::Uniform(-9.0),
        Delays::Uniform(1),
    )
    .unwrap();
    let v = b.record_state(lif, "v", &[0], 1).unwrap();
    let mut net = b.build().unwrap();
    net.run(200).unwrap();
    let tr = net.state_trace(v);
    // Closed form of the alpha-like response: v - E_l = w tau_i/(tau_i - tau_m) (e^{-t/tau_i} - e^{-t/tau_m}).
    for (s, &val) in tr.steps.iter().zip(&tr.values) {
        if *s >= 1 {
            let t = *s as f64 * 0.1; // input at t_1, v sampled at t_{s+1}
            let want = -60.0
                + -9.0 * p.tau_i_ms / (p.tau_i_ms - p.tau_m_ms)
                    * ((-t / p.tau_i_ms).exp() - (-t / p.tau_m_ms).exp());
            assert!((val - want).abs() < 1e-9, "step {s}: {val} vs {want}");
        }
    }
    assert!(tr.values.iter().all(|&x| x <= -60.0));
}
