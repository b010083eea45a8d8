"""NIR export and import (spikemap.nir): round trips give the same spikes,
graphs written with NIR's conventions (seconds, Dirac spikes) run with
NIR's dynamics, and what NIR cannot express is refused by name."""

import numpy as np
import pytest

nir = pytest.importorskip("nir")

import spikemap  # noqa: E402
from spikemap.nir import NirConversionError, from_nir, to_nir  # noqa: E402
from spikemap.snn import Network, cuba_network  # noqa: E402

DT_MS = 0.1


def through_file(graph, tmp_path, type_check=True):
    """Writes the graph as another tool would read it, and reads it back
    (NIR's type check needs an Input node: a network without sources is
    read without it)."""
    path = tmp_path / "graph.nir"
    nir.write(path, graph)
    return nir.read(path, type_check=type_check)


def test_cuba_round_trip_through_a_file_fires_the_same_spikes(tmp_path):
    c = cuba_network(n=400, n_exc=320, p=0.05, seed=3)
    graph = through_file(to_nir(c.net), tmp_path, type_check=False)
    # CUBA's two synaptic currents (tau_e 5 ms, tau_i 10 ms) are two LI
    # filters in front of one LIF, in seconds; the refractory period rides in
    # metadata.
    assert isinstance(graph.nodes["cuba"], nir.LIF)
    assert np.allclose(graph.nodes["cuba.exc"].tau, 0.005)
    assert np.allclose(graph.nodes["cuba.inh"].tau, 0.010)
    assert np.allclose(graph.nodes["cuba"].tau, 0.020)
    assert float(graph.nodes["cuba"].metadata["t_ref_ms"]) == 5.0
    back = from_nir(graph, dt_ms=DT_MS)
    pop = back.populations["cuba"]
    assert back.net.population_params(pop) == c.net.population_params(c.pop) | {"v_init_mv": -49.0}
    back.net.set_state(pop, "v", c.net.get_state(c.pop, "v"))
    c.net.run_ms(200.0)
    back.net.run_ms(200.0)
    ids, steps, _ = c.net.spikes(c.rec)
    ids2, steps2, _ = back.net.spikes(back.outputs["output"])
    assert len(ids) > 200
    np.testing.assert_array_equal(ids, ids2)
    np.testing.assert_array_equal(steps, steps2)


def feedforward(delays):
    net = Network(dt_ms=DT_MS)
    src = net.add_spike_input("src", 3)
    lif = net.add_lif("lif", 2, v_rest_mv=-65.0, v_init_mv=-65.0, t_ref_ms=0.0)
    w = np.array([[30.0, 0.0], [25.0, 40.0], [0.0, 35.0]])
    net.connect_dense(src, lif, "exc", w, delays)
    return net, src, lif


def test_feedforward_with_delays_round_trips_through_linear_and_delay_nodes(tmp_path):
    delays = np.array([[1, 3], [3, 1], [7, 3]])
    net, src, lif = feedforward(delays)
    rec = net.record_spikes(lif)
    graph = through_file(to_nir(net), tmp_path)
    kinds = sorted(type(v).__name__ for v in graph.nodes.values())
    # One Linear per distinct delay, a Delay of (d - 1) dt after each d > 1.
    assert kinds == ["CubaLIF", "Delay", "Delay", "Input", "Linear", "Linear", "Linear", "Output"]
    assert np.allclose(graph.nodes["proj0.d7.delay"].delay, 6 * DT_MS / 1000)
    lif_node = graph.nodes["lif"]
    assert np.allclose(lif_node.w_in, lif_node.tau_syn)  # NIR weights are spikemap's mV
    back = from_nir(graph, dt_ms=DT_MS)
    times = np.arange(0, 400, 7)
    for n in (net, back.net):
        neurons = np.repeat([0, 1, 2], len(times))
        n.inject(back.inputs["src"] if n is back.net else src, neurons, np.tile(times, 3))
        n.run(500)
    a = net.spikes(rec)
    b = back.net.spikes(back.outputs["output"])
    assert len(a[0]) > 5
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)


def nir_cuba_lif_v(t_s, t0_s, jump, tau_syn, tau_mem, r, v_leak):
    """NIR's CubaLIF below threshold after one input: I jumps by `jump` at
    t0 (tau_syn dI/dt = -I + w_in S), tau_mem dv/dt = v_leak - v + r I."""
    s = np.maximum(t_s - t0_s, 0.0)
    return v_leak + r * jump * tau_syn / (tau_syn - tau_mem) * (np.exp(-s / tau_syn) - np.exp(-s / tau_mem))


def other_tool_graph(weight, threshold, delay_s=0.0):
    """Input -> Affine -> [Delay ->] CubaLIF -> Output in seconds, the way
    snnTorch or Norse write NIR (per-neuron arrays, zero bias)."""
    nodes = {
        "input": nir.Input(input_type={"input": np.array([1])}),
        "fc": nir.Affine(weight=np.array([[weight]]), bias=np.zeros(1)),
        "lif": nir.CubaLIF(
            tau_syn=np.array([0.005]),
            tau_mem=np.array([0.020]),
            r=np.array([2.0]),
            v_leak=np.array([0.1]),
            v_threshold=np.array([threshold]),
            v_reset=np.array([0.0]),
            w_in=np.array([0.5]),
        ),
        "output": nir.Output(output_type={"output": np.array([1])}),
    }
    edges = [("input", "fc"), ("lif", "output")]
    if delay_s:
        nodes["delay"] = nir.Delay(delay=np.array([delay_s]))
        edges += [("fc", "delay"), ("delay", "lif")]
    else:
        edges += [("fc", "lif")]
    return nir.NIRGraph(nodes=nodes, edges=edges)


@pytest.mark.parametrize("delay_s", [0.0, 0.0015])
def test_another_tools_cuba_lif_graph_runs_with_nirs_dynamics(tmp_path, delay_s):
    weight = 0.004  # I jumps by w_in w / tau_syn = 0.4; v peaks near 0.1 + 0.13
    graph = through_file(other_tool_graph(weight, threshold=10.0, delay_s=delay_s), tmp_path)
    m = from_nir(graph, dt_ms=DT_MS)
    pop = m.populations["lif"]
    rec = m.net.record_state(pop, "v", [0])
    m.net.inject(m.inputs["input"], [0], [9])  # emitted in step 9, felt from t = 1 ms on
    m.net.run(1000)
    steps, v = m.net.state_trace(rec)
    t_end = (steps + 1) * DT_MS * 1e-3  # a sample is the state after its step
    want = nir_cuba_lif_v(t_end, 1e-3 + delay_s, 0.5 * weight / 0.005, 0.005, 0.020, 2.0, 0.1)
    np.testing.assert_allclose(v[:, 0], want, rtol=1e-9, atol=1e-12)
    assert want.max() > 0.2  # the input did arrive


def test_another_tools_cuba_lif_fires_when_nir_says_it_crosses(tmp_path):
    weight, threshold = 0.004, 0.2
    graph = through_file(other_tool_graph(weight, threshold), tmp_path)
    m = from_nir(graph, dt_ms=DT_MS)
    m.net.inject(m.inputs["input"], [0], [9])
    m.net.run(300)
    _, steps, _ = m.net.spikes(m.outputs["output"])
    t = np.arange(0, 0.03, 1e-7)
    v = nir_cuba_lif_v(t, 1e-3, 0.5 * weight / 0.005, 0.005, 0.020, 2.0, 0.1)
    crossing = t[np.argmax(v > threshold)]
    # Spike labelled n: the threshold was crossed in (n dt, (n + 1) dt].
    assert steps.tolist() == [int(np.ceil(crossing / (DT_MS * 1e-3))) - 1]


def test_a_plain_lif_fed_by_spikes_jumps_by_r_w_over_tau(tmp_path):
    """snnTorch's Leaky / Norse's LIF export: Linear straight into LIF."""
    tau, r, w = 0.010, 1.5, 0.002  # v jumps by r w / tau = 0.3
    graph = nir.NIRGraph(
        nodes={
            "input": nir.Input(input_type={"input": np.array([1])}),
            "fc": nir.Linear(weight=np.array([[w]])),
            "lif": nir.LIF(tau=np.array([tau]), r=np.array([r]), v_leak=np.array([0.0]),
                           v_threshold=np.array([1.0]), v_reset=np.array([0.0])),
            "output": nir.Output(output_type={"output": np.array([1])}),
        },
        edges=[("input", "fc"), ("fc", "lif"), ("lif", "output")],
    )
    m = from_nir(through_file(graph, tmp_path), dt_ms=DT_MS)
    rec = m.net.record_state(m.populations["lif"], "v", [0])
    m.net.inject(m.inputs["input"], [0], [4])
    m.net.run(300)
    steps, v = m.net.state_trace(rec)
    s = (steps + 1) * DT_MS * 1e-3 - 0.5e-3
    want = np.where(s > 0, r * w / tau * np.exp(-np.maximum(s, 0) / tau), 0.0)
    np.testing.assert_allclose(v[:, 0], want, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize(
    "add, model",
    [
        (lambda n: n.add_resonator("memory", 4, freq_hz=10.0), "Resonator"),
        (lambda n: n.add_phase_sum("bind", 4, period_ms=100.0), "PhaseSum"),
        (lambda n: n.add_phase_mult("power", 4, period_ms=100.0, alpha=0.5), "PhaseMult"),
        (lambda n: n.add_demodulator("demod", 4, period_ms=100.0), "Demodulator"),
        (lambda n: n.add_fractional_binder("binder", 4, period_ms=100.0), "FractionalBinder"),
        (lambda n: n.add_rate_readout("readout", 4), "RateReadout"),
    ],
)
def test_models_without_a_nir_primitive_are_refused_by_population_and_model(add, model):
    net = Network(dt_ms=DT_MS)
    net.add_spike_input("src", 4)
    add(net)
    with pytest.raises(NirConversionError) as err:
        to_nir(net)
    assert isinstance(err.value, spikemap.InvalidInputError) and isinstance(err.value, ValueError)
    name = net.population_info(1)["name"]
    assert f"`{name}` ({model})" in str(err.value)


@pytest.mark.parametrize("name", ["proj0", "output"])
def test_a_population_named_like_an_export_node_is_refused(name):
    # Without the check the population's node and the projection's (or
    # the output's) would share a key and one would silently replace the other.
    net = Network(dt_ms=DT_MS)
    src = net.add_spike_input(name, 3)
    lif = net.add_lif("lif", 2)
    net.connect_dense(src, lif, "exc", 1.0, 1)
    with pytest.raises(NirConversionError, match=f"`{name}` is used twice"):
        to_nir(net)


def test_noisy_populations_are_refused():
    net, src, _ = feedforward(1)
    net.set_noise(src, jitter_ms=0.2)
    with pytest.raises(NirConversionError, match="`src` .*noise"):
        to_nir(net)


def test_graphs_spikemap_cannot_run_are_refused_by_node():
    bias = other_tool_graph(0.004, 1.0)
    bias.nodes["fc"].bias = np.array([0.5])
    with pytest.raises(NirConversionError, match="`fc` \\(Affine\\) has a nonzero bias"):
        from_nir(bias, dt_ms=DT_MS)
    varied = other_tool_graph(0.004, 1.0)
    varied.nodes["lif"].tau_mem = np.array([0.02, 0.03])
    with pytest.raises(NirConversionError, match="`lif`: `tau_mem` varies"):
        from_nir(varied, dt_ms=DT_MS)
    conv = nir.NIRGraph(
        nodes={
            "input": nir.Input(input_type={"input": np.array([1, 4])}),
            "conv": nir.Conv1d(input_shape=4, weight=np.ones((1, 1, 2)), stride=1, padding=0,
                               dilation=1, groups=1, bias=np.zeros(1)),
        },
        edges=[("input", "conv")],
        type_check=False,
    )
    with pytest.raises(NirConversionError, match="`conv` \\(Conv1d\\) has no spikemap counterpart"):
        from_nir(conv, dt_ms=DT_MS)
    late = other_tool_graph(0.004, 1.0, delay_s=0.00015)  # 1.5 steps
    with pytest.raises(NirConversionError, match="`delay`: delays are not whole"):
        from_nir(late, dt_ms=DT_MS)


def _lif(n: int, **fields):
    kw = dict(tau=np.full(n, 0.02), r=np.ones(n), v_leak=np.zeros(n), v_threshold=np.ones(n),
              v_reset=np.zeros(n))
    kw.update(fields)
    return nir.LIF(**kw)


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("tau", np.full(3, np.nan), "`tau` has 3 non-finite"),
        ("tau", np.zeros(3), "`tau` must be > 0"),
        ("r", np.full(3, np.inf), "`r` has 3 non-finite"),
        ("v_threshold", np.array([1.0, np.nan, 1.0]), "`v_threshold` has 1 non-finite"),
        ("metadata", {"t_ref_ms": "soon"}, "`metadata\\[\"t_ref_ms\"\\]` is not numeric"),
        ("metadata", {"t_ref_ms": float("nan")}, "`metadata\\[\"t_ref_ms\"\\]` has 1 non-finite"),
    ],
)
def test_non_finite_zero_or_non_numeric_neuron_fields_are_refused_by_node_and_field(field, value, message):
    graph = nir.NIRGraph(nodes={"in": nir.Input(np.array([3])), "l": _lif(3, **{field: value})},
                         edges=[("in", "l")])
    with pytest.raises(NirConversionError, match=f"node `l`: {message}"):
        from_nir(graph, dt_ms=DT_MS)


def test_a_neuron_node_without_neurons_is_refused():
    graph = nir.NIRGraph(nodes={"in": nir.Input(np.array([0])), "l": _lif(0)}, edges=[("in", "l")])
    with pytest.raises(NirConversionError, match="`tau` is empty"):
        from_nir(graph, dt_ms=DT_MS)


def test_non_finite_delays_are_refused_by_node():
    graph = nir.NIRGraph(
        nodes={"in": nir.Input(np.array([3])), "d": nir.Delay(np.full(3, np.nan)), "l": _lif(3)},
        edges=[("in", "d"), ("d", "l")],
    )
    with pytest.raises(NirConversionError, match="node `d`: `delay` has 3 non-finite"):
        from_nir(graph, dt_ms=DT_MS)


def test_a_cycle_of_delay_nodes_is_refused_not_followed_forever():
    graph = nir.NIRGraph(
        nodes={"in": nir.Input(np.array([3])), "d1": nir.Delay(np.full(3, 1e-3)),
               "d2": nir.Delay(np.full(3, 1e-3)), "l": _lif(3)},
        edges=[("in", "d1"), ("d1", "d2"), ("d2", "d1"), ("d2", "l")],
    )
    with pytest.raises(NirConversionError, match="in -> d1 -> d2 -> d1 returns to `d1` without passing a neuron"):
        from_nir(graph, dt_ms=DT_MS)


def test_delay_nodes_that_fork_and_merge_are_refused_before_their_paths_explode():
    # 2^(layers + 1) paths from `in` to `l`, one projection each: walked in
    # full, 30 layers would take days.
    layers = 30
    nodes, edges, prev = {"in": nir.Input(np.array([2]))}, [], ["in"]
    for i in range(layers):
        layer = [f"a{i}", f"b{i}"]
        for name in layer:
            nodes[name] = nir.Delay(np.zeros(2))
            edges += [(p, name) for p in prev]
        prev = layer
    nodes["l"] = _lif(2)
    edges += [(p, "l") for p in prev]
    with pytest.raises(NirConversionError, match="branch and merge into more than"):
        from_nir(nir.NIRGraph(nodes=nodes, edges=edges), dt_ms=DT_MS)


def _cuba_lif(n: int):
    return nir.CubaLIF(tau_syn=np.full(n, 0.005), tau_mem=np.full(n, 0.02), r=np.ones(n),
                       w_in=np.full(n, 0.005), v_leak=np.full(n, -49.0), v_threshold=np.full(n, -50.0),
                       v_reset=np.full(n, -60.0))


@pytest.mark.parametrize("rows", [2, 5])
def test_a_linear_whose_rows_are_not_its_targets_neurons_is_refused(rows):
    graph = nir.NIRGraph(
        nodes={"in": nir.Input(input_type={"input": np.array([2])}), "lin": nir.Linear(weight=np.ones((rows, 2))),
               "l": _cuba_lif(3)},
        edges=[("in", "lin"), ("lin", "l")], metadata={}, type_check=False)
    with pytest.raises(NirConversionError, match=f"a weight of {rows} rows into 3 neurons"):
        from_nir(graph, dt_ms=DT_MS)


def test_a_delay_node_of_another_length_is_refused_by_node():
    graph = nir.NIRGraph(
        nodes={"in": nir.Input(input_type={"input": np.array([2])}), "d": nir.Delay(np.full(3, 5e-4)),
               "l": _lif(2)},
        edges=[("in", "d"), ("d", "l")], type_check=False)
    with pytest.raises(NirConversionError, match="`d`: 3 delays for 2 elements"):
        from_nir(graph, dt_ms=DT_MS)


@pytest.mark.parametrize("self_loop", [False, True])
def test_recurrent_networks_with_an_input_export_and_fire_the_same_spikes(tmp_path, self_loop):
    # An input into an E <-> E pair (no population projects to nowhere, so
    # both are outputs), or into a LIF exciting itself: NIR's type
    # inference gives up on these loops; the export does not.
    net = Network(dt_ms=DT_MS)
    src = net.add_spike_input("src", 1)
    rest = dict(v_rest_mv=-65.0, v_init_mv=-65.0, t_ref_ms=0.0)  # NIR starts at rest
    a = net.add_lif("a", 1, **rest)
    net.connect_one_to_one(src, a, "exc", 60.0, 1)
    if self_loop:
        net.connect_one_to_one(a, a, "exc", 30.0, 2)
        recs = {"output": net.record_spikes(a)}
    else:
        b = net.add_lif("b", 1, **rest)
        net.connect_one_to_one(a, b, "exc", 60.0, 1)
        net.connect_one_to_one(b, a, "exc", 60.0, 3)
        recs = {"a.output": net.record_spikes(a), "b.output": net.record_spikes(b)}
    graph = through_file(to_nir(net), tmp_path, type_check=False)
    assert sorted(n for n, v in graph.nodes.items() if isinstance(v, nir.Output)) == sorted(recs)
    back = from_nir(graph, dt_ms=DT_MS)
    times = np.arange(0, 300, 40)
    for n, s in ((net, src), (back.net, back.inputs["src"])):
        n.inject(s, np.zeros(len(times), dtype=np.int64), times)
        n.run(400)
    fired = 0
    for name, rec in recs.items():
        a_ids, a_steps, _ = net.spikes(rec)
        b_ids, b_steps, _ = back.net.spikes(back.outputs[name])
        np.testing.assert_array_equal(a_steps, b_steps)
        fired += len(a_steps)
    assert fired > len(times)
