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
    with pytest.raises(spikemap.InvalidParameterError, match="already named `l`"):
        net.add_lif("l", 2)
    with pytest.raises(spikemap.InvalidParameterError, match="name"):
        net.add_relay("", 2)
    with pytest.raises(spikemap.InvalidParameterError, match="expected synapses; at most"):
        big = net.add_lif("big", 100_000)
        net.connect_random(big, big, "exc", 0.5, 1, 1.0, 1)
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
    assert [net.population_info(k)["name"] for k in range(net.population_count)] == ["s", "l", "big"]
    with pytest.raises(spikemap.InvalidParameterError):
        net.add_lif("late", 1)
    with pytest.raises(spikemap.IndexOutOfRangeError):
        net.spikes(rec + 10)


def test_spike_array_helpers_refuse_what_they_would_get_wrong() -> None:
    ids, steps = np.array([0, 2, 2]), np.array([1, 5, 9])
    assert snn.spike_counts(ids, steps, 3, 0, 10).tolist() == [1, 0, 2]
    # A neuron outside 0..n would have its spikes dropped from the counts.
    with pytest.raises(spikemap.IndexOutOfRangeError):
        snn.spike_counts(ids, steps, 2, 0, 10)
    with pytest.raises(spikemap.IndexOutOfRangeError):
        snn.spike_counts(np.array([-1]), np.array([0]), 2, 0, 10)
    for f in (lambda: snn.spike_counts(ids, steps[:2], 3, 0, 10), lambda: snn.isi_cv(ids, steps[:2])):
        with pytest.raises(spikemap.ShapeError):
            f()
    assert snn.mean_rate_hz(ids, 3, 1000.0) == 1.0
    for n, ms in [(0, 10.0), (3, 0.0), (3, float("nan"))]:
        with pytest.raises(spikemap.InvalidParameterError):
            snn.mean_rate_hz(ids, n, ms)


def test_network_defaults_are_the_engines() -> None:
    """`None` takes the engine's default: the delay cap is the most the
    engine holds, so the longest delay builds and one step more is refused,
    whether the cap is left out or given as the constant."""
    assert snn.MAX_DELAY_STEPS == 65535
    assert snn.DEFAULT_PARALLEL_MIN_NEURONS >= 1
    for net in (Network(dt_ms=0.1), Network(dt_ms=0.1, max_delay_steps=snn.MAX_DELAY_STEPS)):
        s = net.add_periodic("s", [0.1], period_ms=100.0)
        r = net.add_resonator("r", 1, freq_hz=10.0)
        net.connect_dense(s, r, "re", weights=1.0, delays=snn.MAX_DELAY_STEPS)
        with pytest.raises(spikemap.InvalidParameterError):
            net.connect_dense(s, r, "re", weights=1.0, delays=snn.MAX_DELAY_STEPS + 1)
    with pytest.raises(spikemap.InvalidParameterError, match=str(snn.MAX_DELAY_STEPS)):
        Network(dt_ms=0.1, max_delay_steps=snn.MAX_DELAY_STEPS + 1)
    # The default size threshold gives the same spikes as an explicit one.
    counts = []
    for pmin in (None, snn.DEFAULT_PARALLEL_MIN_NEURONS, 1):
        c = snn.cuba_network(n=400, n_exc=320, p=0.05, seed=3, threads=2, parallel_min_neurons=pmin)
        c.net.run_ms(50.0)
        counts.append(c.net.spikes(c.rec)[0].tolist())
    assert counts[0] == counts[1] == counts[2] and len(counts[0]) > 0


def test_inject_drives_fractional_binders() -> None:
    P = 100
    net = Network(dt_ms=0.1)
    host = net.add_spike_input("host", 3)
    binder = net.add_fractional_binder("frac", 2, period_ms=P * 0.1)
    # Host neuron 0 sets both binders' axis phase; 1 and 2 carry the exponents.
    net.connect_sparse(host, binder, "axis", [0, 0], [0, 1], weights=1.0, delays=P)
    net.connect_sparse(host, binder, "alpha", [1, 2], [0, 1], weights=1.0, delays=P)
    rec = net.record_spikes(binder)
    net.inject(host, [0], [30])  # latched at step 130: position 30
    net.inject(host, [1, 2], [200, 200], payloads=[0.5, -1.5])
    net.run(4 * P)
    ids, steps, _ = net.spikes(rec)
    # Arrival at 300; targets round(0.5 * 30) = 15 and round(-1.5 * 30) mod P = 55.
    assert sorted(zip(ids.tolist(), steps.tolist())) == [(0, 315), (1, 355)]
    assert net.get_state(binder, "axis").tolist() == [30.0, 30.0]
    with pytest.raises(spikemap.InvalidInputError):
        net.inject(host, [0], [5])  # in the past
    with pytest.raises(spikemap.ShapeError):
        net.inject(host, [0, 1], [500])
    with pytest.raises(spikemap.IndexOutOfRangeError):
        net.inject(host, [7], [500])


def test_demodulator_pair_and_rate_readout_count_a_dot_product() -> None:
    P = 100
    net = Network(dt_ms=0.1)
    host = net.add_spike_input("host", 2)
    i = net.add_demodulator("i", 1, period_ms=P * 0.1)
    q = net.add_demodulator("q", 1, period_ms=P * 0.1, quadrature=True)
    out = net.add_rate_readout("out", 1)
    for d in (i, q):
        net.connect_dense(host, d, "in", weights=np.array([[2.0], [1.0]]), delays=P)
    # psi = pi / 2: the readout sees I cos psi + Q sin psi = Im of the sum.
    net.connect_dense(i, out, "in", weights=np.array([[0.0]]), delays=1)
    net.connect_dense(q, out, "in", weights=np.array([[1.0]]), delays=1)
    rec = net.record_spikes(out)
    # Arrivals at cycle positions 0 and 25: sum = 2 + 1 i.
    net.inject(host, [0, 1], [100, 125])
    for d in (i, q):
        net.set_state(d, "fire_at", [250.0], first=0)
    net.run(3 * P)
    assert net.get_state(i, "acc")[0] == 0.0  # fired and reset
    assert net.get_state(out, "u")[0] == pytest.approx(1.0, abs=1e-12)
    now = net.current_step
    for var, value in (("gain", 0.1), ("v", 0.0), ("anchor", now), ("win_start", now + 10), ("win_end", now + 60)):
        net.set_state(out, var, [value], first=0)
    net.run(P)
    ids, steps, payloads = net.spikes(rec)
    # Signed count over the 50-step window: round(50 * 0.1 * 1) = 5 ON spikes.
    assert payloads.tolist() == [1.0] * 5
    assert np.all((steps >= now + 10) & (steps < now + 60))


def test_connect_blocks_is_block_diagonal() -> None:
    P = 100
    net = Network(dt_ms=0.1)
    host = net.add_spike_input("host", 4)
    out = net.add_rate_readout("out", 2)
    with pytest.raises(spikemap.ShapeError):
        net.connect_blocks(host, out, "in", 3, weights=1.0, delays=P)
    with pytest.raises(spikemap.ShapeError):
        net.connect_blocks(host, out, "in", 2, weights=np.ones((1, 2)), delays=P)
    # Two blocks of 2 sources -> 1 target, local weights (1, 10).
    net.connect_blocks(host, out, "in", 2, weights=np.array([[1.0], [10.0]]), delays=P)
    net.inject(host, [0, 3], [0, 0])
    net.run(2 * P)
    np.testing.assert_allclose(net.get_state(out, "u"), [1.0, 10.0], atol=1e-12)
    assert net.synapse_count == 4


def phase_network(
    mode: str, noise: bool, delivery: str = "auto", windowed: bool = True
) -> tuple[Network, dict[str, int]]:
    P = 64
    rng = np.random.default_rng(2)
    net = Network(dt_ms=0.1, seed=9, mode=mode, delivery=delivery, windowed=windowed)
    a = net.add_periodic("a", rng.random(6), period_ms=P * 0.1)
    b = net.add_periodic("b", rng.random(6), period_ms=P * 0.1)
    bind = net.add_phase_sum("bind", 6, period_ms=P * 0.1)
    net.connect_one_to_one(a, bind, "a", weights=1.0, delays=P)
    net.connect_one_to_one(b, bind, "b", weights=1.0, delays=rng.integers(1, P, 6).astype(float))
    res = net.add_resonator("res", 2, freq_hz=1000.0 / (P * 0.1), v_th=0.5)
    net.connect_dense(bind, res, "re", weights=rng.normal(size=(6, 2)), delays=rng.integers(1, 2 * P, (6, 2)).astype(float))
    if noise:
        net.set_noise(bind, jitter_ms=0.3, drop_prob=0.2, payload_bits=8)
    recs = {name: net.record_spikes(pop) for name, pop in (("a", a), ("bind", bind), ("res", res))}
    net.run(12 * P)
    return net, recs


@pytest.mark.parametrize("noise", [False, True])
def test_clock_and_event_modes_give_the_same_spikes(noise: bool) -> None:
    clock, recs = phase_network("clock", noise)
    event, _ = phase_network("event", noise)
    assert (clock.mode, event.mode) == ("clock", "event")
    assert Network().mode == "auto"
    for name, rec in recs.items():
        (ci, cs, cp), (ei, es, ep) = clock.spikes(rec), event.spikes(rec)
        np.testing.assert_array_equal(ci, ei, err_msg=name)
        np.testing.assert_array_equal(cs, es, err_msg=name)
        # Resonator payloads |z|: stepped rotation vs closed-form gap agree to rounding.
        np.testing.assert_allclose(cp, ep, rtol=1e-12, err_msg=name)
    assert len(clock.spikes(recs["res"])[0]) > 0
    sc, se = clock.stats(), event.stats()
    counts = lambda s: [(p["name"], p["spikes"], p["dropped"], p["events"]) for p in s["populations"]]  # noqa: E731
    assert counts(sc) == counts(se)
    # The event mode touches fewer neurons than every neuron every step.
    assert sum(p["updates"] for p in se["populations"]) < sum(p["updates"] for p in sc["populations"])
    with pytest.raises(spikemap.InvalidParameterError):
        Network(mode="lazy")


@pytest.mark.parametrize("noise", [False, True])
def test_delay_sorted_delivery_gives_the_rings_results_bit_for_bit(noise: bool) -> None:
    ring, recs = phase_network("clock", noise, delivery="ring")
    fast, _ = phase_network("clock", noise, delivery="sorted")
    for name, rec in recs.items():
        for x, y in zip(ring.spikes(rec), fast.spikes(rec)):
            assert x.tobytes() == y.tobytes(), name
    res = 3  # the resonators: a, b, bind come first
    for var in ("re", "im"):
        assert ring.get_state(res, var).tobytes() == fast.get_state(res, var).tobytes()
    assert len(ring.spikes(recs["res"])[0]) > 0
    assert ring.stats()["populations"] == fast.stats()["populations"]
    # It took the other path: the delayed targets keep one ring row.
    assert fast.memory_bytes != ring.memory_bytes
    with pytest.raises(spikemap.InvalidParameterError, match="delivery"):
        Network(delivery="fast")


@pytest.mark.parametrize("noise", [False, True])
def test_windowed_runs_give_the_step_by_step_results_bit_for_bit(noise: bool) -> None:
    plain, recs = phase_network("clock", noise, windowed=False)
    windowed, _ = phase_network("clock", noise)
    # Feed-forward: run in windows of whole sub-windows of d_max + 1 steps.
    assert plain.window_steps == 1 and windowed.window_steps > 2 * 64
    for name, rec in recs.items():
        for x, y in zip(plain.spikes(rec), windowed.spikes(rec)):
            assert x.tobytes() == y.tobytes(), name
    for var in ("re", "im"):
        assert plain.get_state(3, var).tobytes() == windowed.get_state(3, var).tobytes()
    assert len(plain.spikes(recs["res"])[0]) > 0
    assert plain.stats()["populations"] == windowed.stats()["populations"]


def test_stats_count_spikes_events_and_drops() -> None:
    net, recs = phase_network("event", True)
    s = net.stats()
    assert [p["name"] for p in s["populations"]] == ["a", "b", "bind", "res"]
    by = {p["name"]: p for p in s["populations"]}
    assert by["a"]["spikes"] == len(net.spikes(recs["a"])[0]) == 6 * 12
    assert by["bind"]["spikes"] == len(net.spikes(recs["bind"])[0])
    assert by["bind"]["dropped"] > 0 and by["a"]["dropped"] == 0
    assert sum(p["events"] for p in s["populations"]) == net.synaptic_events > 0
    assert s["steps"] == 12 * 64
    net.reset_stats()
    assert all(p["spikes"] == p["events"] == 0 for p in net.stats()["populations"])


def test_shape_and_noise_errors() -> None:
    net = Network(dt_ms=0.1)
    src = net.add_periodic("s", [0.1, 0.2], period_ms=10.0)
    lif = net.add_lif("l", 3)
    for w, d in ((np.ones((3, 2)), 1), (np.ones(6), 1), (1.0, np.ones((2, 2)))):
        with pytest.raises(spikemap.ShapeError):
            net.connect_dense(src, lif, "exc", weights=w, delays=d)
    with pytest.raises(spikemap.ShapeError):
        net.connect_one_to_one(src, src, "exc", weights=np.ones(3), delays=1)
    with pytest.raises(spikemap.ShapeError):
        net.connect_sparse(src, lif, "exc", [0, 1], [0, 1], weights=np.ones(3), delays=1)
    with pytest.raises(spikemap.InvalidParameterError, match="jitter"):
        net.set_noise(src, jitter_ms=-0.1)
    with pytest.raises(spikemap.InvalidParameterError):
        net.set_noise(src, drop_prob=1.5)
    with pytest.raises(spikemap.InvalidParameterError):
        net.set_state(lif, "v", [1.0], first=0)  # `first` needs a built network
    # Nothing was stored: a dense projection of the right shape builds and runs.
    net.connect_dense(src, lif, "exc", weights=np.ones((2, 3)), delays=np.full((2, 3), 2.0))
    net.run(10)
    assert net.synapse_count == 6


def test_phase_conversions_round_halves_away_from_zero_as_the_engine():
    from spikemap.snn import phase_to_delay, phase_to_position

    # 0.125 cycles at 4 steps per cycle is exactly half a step.
    assert int(phase_to_position(0.125, 4)) == 1
    assert int(phase_to_delay(0.875, 4)) == 4  # 3.5 rounds up to 4 = a whole cycle
    rng = np.random.default_rng(0)
    for p in (4, 7, 256, 1000):
        phases = np.concatenate([rng.uniform(-3, 3, 500), np.arange(-2 * p, 2 * p) / (2 * p)])
        expected = np.floor(np.mod(phases, 1.0) * p + 0.5).astype(np.int64) % p
        np.testing.assert_array_equal(phase_to_position(phases, p), expected)
        np.testing.assert_array_equal(phase_to_delay(phases, p), np.where(expected == 0, p, expected))
    assert phase_to_position(np.zeros((2, 3)), 8).shape == (2, 3)
    with pytest.raises(spikemap.NonFiniteError):
        phase_to_position([0.1, float("nan")], 8)
    with pytest.raises(spikemap.InvalidParameterError):
        phase_to_position([0.1], 0)


@pytest.mark.parametrize("mode", ["clock", "event"])
def test_relay_chains_delay_spikes_exactly_and_keep_payloads(mode: str) -> None:
    net = Network(dt_ms=0.1, mode=mode)
    src = net.add_spike_input("in", 2)
    first = net.add_relay("hop1", 2)
    second = net.add_relay("hop2", 2)
    net.connect_one_to_one(src, first, "in", 1.0, 30)
    net.connect_one_to_one(first, second, "in", 1.0, 12)
    rec = net.record_spikes(second)
    net.inject(src, [0, 1, 0], [3, 5, 40], [0.0, -1.5, 2.25])
    net.run(100)
    ids, steps, payloads = net.spikes(rec)
    assert ids.tolist() == [0, 1, 0]
    assert steps.tolist() == [45, 47, 82]  # emitted at n, delivered at n + 30 + 12
    assert payloads.tolist() == [0.0, -1.5, 2.25]  # a zero payload is relayed too


def test_spiking_mapper_delay_limit_is_a_checked_knob() -> None:
    m = spikemap.SpikingVsaOgm((0, 16, 0, 16), dim=256, max_delay_steps=64)
    assert m.max_delay_steps == 64 and "max_delay_steps=64" in repr(m)
    for bad in (8, -1):  # 32 hops; negative
        with pytest.raises(spikemap.InvalidParameterError, match="max_delay_steps"):
            spikemap.SpikingVsaOgm((0, 16, 0, 16), dim=256, max_delay_steps=bad)


def test_spike_statistics_refuse_what_they_would_miscount():
    # A cast would make 1.5 neuron 1 and 0.2 neuron 0, n = 2.5 would scale
    # a rate, one spike (no interval) would make the CV NaN.
    with pytest.raises(spikemap.InvalidInputError, match="ids must hold integers"):
        snn.spike_counts(np.array([1.5, 0.2]), np.array([0, 0]), 3, 0, 10)
    with pytest.raises(spikemap.InvalidParameterError, match="n must be >= 0"):
        snn.spike_counts(np.array([], dtype=int), np.array([], dtype=int), -1, 0, 10)
    for n in (2.5, True):
        with pytest.raises(spikemap.WrongTypeError):
            snn.mean_rate_hz(np.array([0, 1]), n, 100.0)
    with pytest.raises(spikemap.InvalidParameterError, match="min_spikes must be >= 2"):
        snn.isi_cv(np.array([0, 0, 0, 1]), np.array([0, 10, 25, 5]), min_spikes=1)
    assert snn.isi_cv(np.array([0, 0, 0, 1]), np.array([0, 10, 25, 5]), min_spikes=2) == pytest.approx(0.2)
