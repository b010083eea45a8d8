"""spikemap.snn from Python: building, running, readout, errors, threads."""

from __future__ import annotations

import doctest

import numpy as np
import pytest

import spikemap
import spikemap.snn as snn
from spikemap.snn import Network


def test_docstring_examples_run() -> None:
    failures, tried = doctest.testmod(snn, optionflags=doctest.ELLIPSIS)
    assert tried > 5
    assert failures == 0
    # The compiled class's own example (its __module__ is spikemap._core).
    runner = doctest.DocTestRunner()
    for test in doctest.DocTestFinder().find(Network, "Network", globs={}):
        runner.run(test)
    assert runner.summarize(verbose=False).attempted > 5
    assert runner.summarize(verbose=False).failed == 0


def test_lif_constant_drive_isi_matches_closed_form() -> None:
    net = Network(dt_ms=0.1)
    lif = net.add_lif("lif", 1)  # E_l = -49 mV above V_th = -50 mV
    rec = net.record_spikes(lif)
    vrec = net.record_state(lif, "v", [0], every_steps=1)
    net.run(3000)
    ids, steps, payloads = net.spikes(rec)
    assert ids.dtype == np.uint32 and steps.dtype == np.uint64
    t_cross = 20.0 * np.log((-60.0 + 49.0) / (-50.0 + 49.0))
    isi = np.diff(steps)
    assert np.all(isi == 49 + int(np.ceil(t_cross / 0.1)))
    assert np.all(payloads == 1.0)
    t, v = net.state_trace(vrec)
    assert v.shape == (3000, 1)
    k = int(steps[0])
    want = -49.0 + (-60.0 + 49.0) * np.exp(-(np.arange(k) + 1) * 0.1 / 20.0)
    np.testing.assert_allclose(v[:k, 0], want, atol=1e-9)


def test_phase_operators_and_complex_weights() -> None:
    P = 1000
    net = Network(dt_ms=0.1)
    a = net.add_periodic("a", [0.30, 0.45], period_ms=100.0)
    b = net.add_periodic("b", [0.45, 0.70], period_ms=100.0)
    bind = net.add_phase_sum("bind", 2, period_ms=100.0)
    net.connect_one_to_one(a, bind, "a", weights=1.0, delays=P)
    net.connect_one_to_one(b, bind, "b", weights=1.0, delays=P)
    # Complex weight e^{i 2 pi 0.1}: a delay of 100 steps shifts the bound
    # phase by 0.1 on its way into a resonator.
    mag, delay = snn.complex_to_synapses(np.exp(2j * np.pi * 0.1) * np.ones(2), P)
    res = net.add_resonator("res", 2, freq_hz=10.0)
    net.connect_one_to_one(bind, res, "re", weights=mag, delays=delay)
    rb = net.record_spikes(bind)
    rr = net.record_spikes(res)
    net.run(6 * P)
    ids, steps, _ = net.spikes(rb)
    late = steps >= 3 * P
    pos = {int(i): set((steps[late][ids[late] == i] % P).tolist()) for i in (0, 1)}
    assert pos == {0: {750}, 1: {150}}
    z = snn.first_spike_phases(net, rr, 2, start_step=5 * P, steps_per_cycle=P)
    ph = np.mod(np.angle(z) / (2 * np.pi), 1.0)
    np.testing.assert_allclose(ph, [0.85, 0.25], atol=1.5 / P)


def test_bitwise_identical_at_one_and_two_threads() -> None:
    out = []
    for threads in (1, 2):
        # parallel_min_neurons below the size: the update runs in chunks.
        c = snn.cuba_network(n=800, n_exc=640, p=0.05, seed=5, threads=threads, parallel_min_neurons=100)
        c.net.run_ms(200.0)
        ids, steps, _ = c.net.spikes(c.rec)
        out.append((ids, steps, c.net.get_state(c.pop, "v")))
    assert len(out[0][0]) > 100
    for x, y in zip(out[0], out[1]):
        assert np.array_equal(x, y)


def test_noise_is_seeded() -> None:
    def run(seed: int) -> np.ndarray:
        net = Network(dt_ms=0.1, seed=seed)
        src = net.add_poisson("p", 50, rate_hz=100.0)
        res = net.add_lif("lif", 50, v_rest_mv=-65.0, v_init_mv=-65.0)
        net.connect_one_to_one(src, res, "exc", weights=20.0, delays=5)
        net.set_noise(src, jitter_ms=0.2, drop_prob=0.3)
        rec = net.record_spikes(res)
        net.run(2000)
        return net.spikes(rec)[1]

    assert np.array_equal(run(1), run(1))
    assert not np.array_equal(run(1), run(2))


def test_bad_input_raises_typed_errors() -> None:
    with pytest.raises(spikemap.InvalidParameterError):
        Network(dt_ms=0.0)
    with pytest.raises(spikemap.InvalidParameterError):
        Network(dt_ms=-1.0)
    net = Network(dt_ms=0.1)
    with pytest.raises(spikemap.InvalidParameterError, match="tau_m_ms"):
        net.add_lif("x", 2, tau_m_ms=-1.0)
    with pytest.raises(ValueError):
        net.add_resonator("r", 2, freq_hz=10.0, tau_ms=-3.0)
    src = net.add_periodic("s", [0.1, 0.2], period_ms=100.0)
    lif = net.add_lif("l", 3)
    with pytest.raises(spikemap.IndexOutOfRangeError):
        net.connect_dense(src, 7, "exc", weights=1.0, delays=1)
    with pytest.raises(spikemap.InvalidParameterError, match="delay"):
        net.connect_dense(src, lif, "exc", weights=1.0, delays=0)
    with pytest.raises(spikemap.InvalidParameterError):
        net.connect_dense(src, lif, "exc", weights=1.0, delays=70000)
    with pytest.raises(spikemap.InvalidParameterError):
        net.connect_dense(src, lif, "exc", weights=1.0, delays=1.5)
    with pytest.raises(spikemap.ShapeError):
        net.connect_dense(src, lif, "exc", weights=np.ones(5), delays=1)
    with pytest.raises(spikemap.IndexOutOfRangeError):
        net.connect_sparse(src, lif, "exc", [0, 5], [0, 1], weights=1.0, delays=1)
    with pytest.raises(spikemap.InvalidParameterError, match="channel"):
        net.connect_dense(src, lif, "dendrite", weights=1.0, delays=1)
    with pytest.raises(spikemap.IndexOutOfRangeError):
        net.record_state(lif, "v", [5])
    with pytest.raises(spikemap.ShapeError):
        net.set_state(lif, "v", [1.0])
    # The failed calls stored nothing; the network builds and runs.
    capped = Network(dt_ms=0.1, max_delay_steps=100)
    s2 = capped.add_periodic("s", [0.1], period_ms=100.0)
    r2 = capped.add_resonator("r", 1, freq_hz=10.0)
    with pytest.raises(spikemap.InvalidParameterError, match="ring"):
        capped.connect_dense(s2, r2, "re", weights=1.0, delays=101)
    net.connect_dense(src, lif, "exc", weights=1.0, delays=1)
    rec = net.record_spikes(lif)
    net.run(100)
    assert net.current_step == 100
    with pytest.raises(spikemap.InvalidParameterError):
        net.add_lif("late", 1)
    with pytest.raises(spikemap.IndexOutOfRangeError):
        net.spikes(rec + 10)
