"""Exact spike times against Brian2 for single neurons driven by fixed
input spike trains (skipped when brian2 is not installed)."""

from __future__ import annotations

import numpy as np
import pytest

from spikemap.snn import Network

b2 = pytest.importorskip("brian2")

DT_MS = 0.1


def _inputs(seed: int, n_in: int, rate_hz: float, duration_ms: float):
    """Unique (index, step) input spikes on the dt grid, and weights."""
    rng = np.random.default_rng(seed)
    n_steps = int(duration_ms / DT_MS)
    per = rng.random((n_in, n_steps)) < rate_hz * DT_MS * 1e-3
    idx, steps = np.nonzero(per)
    return idx, steps


def _brian_lif(params, exc, inh, w_exc, w_inh, duration_ms):
    from brian2 import ms, mV, NeuronGroup, SpikeGeneratorGroup, Synapses, SpikeMonitor, Network as BNet

    b2.prefs.codegen.target = "numpy"
    dt = DT_MS * ms
    eqs = """
    dv/dt  = (ge + gi - (v - El)) / taum : volt (unless refractory)
    dge/dt = -ge / taue : volt
    dgi/dt = -gi / taui : volt
    """
    ns = dict(
        El=params["v_rest_mv"] * mV,
        taum=params["tau_m_ms"] * ms,
        taue=params["tau_e_ms"] * ms,
        taui=params["tau_i_ms"] * ms,
        Vt=params["v_th_mv"] * mV,
        Vr=params["v_reset_mv"] * mV,
    )
    g = NeuronGroup(
        1, eqs, threshold="v > Vt", reset="v = Vr", refractory=params["t_ref_ms"] * ms,
        method="exact", namespace=ns, dt=dt,
    )
    g.v = params["v_init_mv"] * mV
    objs = [g]
    for (idx, steps), weights, var in ((exc, w_exc, "ge"), (inh, w_inh, "gi")):
        if len(idx) == 0:
            continue
        n_in = len(weights)
        gen = SpikeGeneratorGroup(n_in, idx, steps * dt, dt=dt)
        syn = Synapses(gen, g, model="w : volt", on_pre=f"{var} += w", dt=dt)
        syn.connect(i=np.arange(n_in), j=0)
        syn.w = np.asarray(weights) * mV
        objs += [gen, syn]
    mon = SpikeMonitor(g)
    net = BNet(*objs, mon)
    net.run(duration_ms * ms)
    return np.round(np.asarray(mon.t / ms) / DT_MS).astype(np.int64)


def _ours(params, exc, inh, w_exc, w_inh, duration_ms):
    net = Network(dt_ms=DT_MS)
    lif = net.add_lif("lif", 1, **params)
    for (idx, steps), w, ch in ((exc, w_exc, "exc"), (inh, w_inh, "inh")):
        if len(idx) == 0:
            continue
        times = [sorted((steps[idx == i] * DT_MS).tolist()) for i in range(len(w))]
        src = net.add_spike_times(ch, times)
        net.connect_dense(src, lif, ch, weights=np.asarray(w, dtype=np.float64).reshape(-1, 1), delays=1)
    rec = net.record_spikes(lif)
    net.run(int(round(duration_ms / DT_MS)))
    return net.spikes(rec)[1].astype(np.int64)


CUBA = dict(
    tau_m_ms=20.0, v_rest_mv=-49.0, v_th_mv=-50.0, v_reset_mv=-60.0,
    t_ref_ms=5.0, tau_e_ms=5.0, tau_i_ms=10.0, v_init_mv=-55.0,
)


@pytest.mark.parametrize(
    "name,params,rate_hz,seed",
    [
        ("cuba_neuron_with_balanced_input", CUBA, 150.0, 1),
        ("input_driven_below_rest", dict(CUBA, v_rest_mv=-65.0, v_init_mv=-65.0), 400.0, 2),
        # (Brian2's exact solver returns NaN for tau_e == tau_m, so that
        # degenerate case is checked against the closed form in Rust only.)
        (
            "short_refractory_fast_synapses",
            dict(CUBA, t_ref_ms=2.0, tau_e_ms=2.0, tau_i_ms=8.0, v_rest_mv=-55.0, v_init_mv=-58.0),
            500.0,
            3,
        ),
    ],
)
def test_lif_spike_times_equal_brian2(name: str, params: dict, rate_hz: float, seed: int) -> None:
    duration = 1000.0
    exc = _inputs(seed, 20, rate_hz, duration)
    inh = _inputs(seed + 100, 5, rate_hz, duration)
    rng = np.random.default_rng(seed)
    w_exc = rng.uniform(0.5, 2.5, 20)
    w_inh = -rng.uniform(0.5, 2.0, 5)
    ours = _ours(params, exc, inh, w_exc, w_inh, duration)
    theirs = _brian_lif(params, exc, inh, w_exc, w_inh, duration)
    assert len(theirs) > 10, f"{name}: Brian2 fired {len(theirs)} times"
    np.testing.assert_array_equal(ours, theirs)


def test_resonator_spike_times_equal_brian2() -> None:
    """The resonator against Brian2 running the same exact propagator.

    Brian2's ``exact`` solver refuses rotations ("complex values ... not
    implemented") and its Euler integrator would drift, so the one-step
    rotation-and-decay is written as Brian2 abstract code; what is compared
    is everything around it: input timing through synapses, the order of
    update, threshold (upward phase zero crossing above an amplitude) and
    spike labelling.
    """
    from brian2 import ms, NeuronGroup, SpikeGeneratorGroup, Synapses, SpikeMonitor, Network as BNet

    b2.prefs.codegen.target = "numpy"
    duration, n_in, n_spk = 2000.0, 6, 150
    freq, tau, th = 10.0, 80.0, 0.3
    rng = np.random.default_rng(4)
    steps = np.sort(rng.choice(int(duration / DT_MS), n_spk, replace=False))
    idx = rng.integers(0, n_in, n_spk)
    w = rng.uniform(0.2, 1.0, n_in)

    dt = DT_MS * ms
    rho, ang = np.exp(-DT_MS / tau), 2 * np.pi * freq * DT_MS * 1e-3
    g = NeuronGroup(
        1, "x : 1\ny : 1\nyp : 1",
        threshold="yp < 0 and y >= 0 and x > 0 and sqrt(x**2 + y**2) > th",
        namespace=dict(th=th, cr=rho * np.cos(ang), ci=rho * np.sin(ang)), dt=dt,
    )
    g.run_regularly("x_new = cr*x - ci*y\ny = ci*x + cr*y\nx = x_new", when="groups", dt=dt)
    g.run_regularly("yp = y", when="end", dt=dt)  # Im z after the inputs, before the next update
    gen = SpikeGeneratorGroup(n_in, idx, steps * dt, dt=dt)
    syn = Synapses(gen, g, model="wt : 1", on_pre="x += wt", dt=dt)
    syn.connect(i=np.arange(n_in), j=0)
    syn.wt = w
    mon = SpikeMonitor(g)
    BNet(g, gen, syn, mon).run(duration * ms)
    theirs = np.round(np.asarray(mon.t / ms) / DT_MS).astype(np.int64)

    net = Network(dt_ms=DT_MS)
    src = net.add_spike_times("in", [sorted((steps[idx == i] * DT_MS).tolist()) for i in range(n_in)])
    res = net.add_resonator("r", 1, freq_hz=freq, tau_ms=tau, v_th=th)
    net.connect_dense(src, res, "re", weights=w.reshape(-1, 1), delays=1)
    rec = net.record_spikes(res)
    net.run(int(duration / DT_MS))
    ours = net.spikes(rec)[1].astype(np.int64)
    assert len(theirs) > 10
    np.testing.assert_array_equal(ours, theirs)
