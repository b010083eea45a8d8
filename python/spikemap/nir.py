"""NIR interchange: spikemap networks to and from the Neuromorphic
Intermediate Representation (the ``nir`` package; ``pip install
'spikemap[nir]'``).

:func:`to_nir` writes a :class:`~spikemap.snn.Network` as a
``nir.NIRGraph``; :func:`from_nir` builds a network from a graph written by
spikemap or by another tool (snnTorch, Norse, Lava, ...). The mapping, with
the unit conventions, is the table in ``docs/NIR.md``. In short:

* NIR is continuous in time; its times are seconds by default
  (``time_unit_ms=1000``: what snnTorch, Norse and Lava write), its
  voltages are read as mV. A spike is a Dirac impulse of unit area, scaled
  by the ``Linear`` / ``Affine`` weight ``w`` on its way.
* A spikemap ``CubaLif`` with inputs on one channel is a ``CubaLIF``
  (``tau_syn`` that channel's time constant, ``r = 1``, ``w_in = tau_syn``,
  so that ``r w_in w / tau_syn = w``: the NIR weight is spikemap's weight in
  mV). With inputs on both channels it is the composition NIR defines
  CubaLIF by: two ``LI`` synaptic filters (``tau = r = tau_e``, resp.
  ``tau_i``, ``v_leak = 0``) feeding one ``LIF`` (``tau = tau_m``,
  ``r = 1``).
* A projection is a ``Linear`` node (weights ``(n_post, n_pre)``), followed
  by a ``Delay`` of ``(d - 1) dt`` when its synapses have ``d > 1`` steps
  (one ``Linear`` + ``Delay`` pair per distinct delay). A delay of one step
  is NIR's zero delay: a spike detected at the end of step ``n`` acts at the
  start of step ``n + 1``.
* Sources (spike inputs, spike times, periodic, Poisson) are ``Input`` nodes;
  :func:`from_nir` makes each ``Input`` a host-input population
  (``add_spike_input``) to ``inject`` into.
* Resonators, phase operators, demodulators, binders and rate readouts have
  no NIR primitive: :class:`NirConversionError`, naming the population and
  model.

The refractory period has no NIR parameter either: it is written to the
neuron node's ``metadata["t_ref_ms"]``, which spikemap reads back and other
tools ignore (so they simulate the neuron without it).

Example (a CUBA network out and back fires the same spikes; NIR carries no
state, so the initial voltages are set on both):

>>> import numpy as np
>>> from spikemap.snn import cuba_network
>>> from spikemap.nir import to_nir, from_nir
>>> c = cuba_network(n=200, n_exc=160, p=0.1, seed=3)
>>> graph = to_nir(c.net)
>>> sorted(graph.nodes)
['cuba', 'cuba.exc', 'cuba.inh', 'output', 'proj0', 'proj1']
>>> back = from_nir(graph, dt_ms=0.1)
>>> v0 = c.net.get_state(c.pop, "v")
>>> back.net.set_state(back.populations["cuba"], "v", v0)
>>> c.net.run_ms(100.0); back.net.run_ms(100.0)
>>> a, b = c.net.spikes(c.rec), back.net.spikes(back.outputs["output"])
>>> len(a[0]) > 0 and all(np.array_equal(x, y) for x, y in zip(a, b))
True
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from spikemap._core import InvalidInputError
from spikemap._extras import require
from spikemap.snn import Network

require("nir", "spikemap.nir")
import nir  # noqa: E402  (after the install hint)

__all__ = ["NirConversionError", "NirNetwork", "to_nir", "from_nir"]

#: spikemap models that become NIR ``Input`` nodes (their spikes are data).
SOURCES = ("SpikeInput", "SpikeTimesSource", "PeriodicSource", "PoissonSource")

#: Most distinct delays of one projection (one Linear + Delay pair each).
MAX_DELAY_GROUPS = 64

#: Most nodes on one path between two neurons (Delay, Linear, ...): a
#: bound far above what a projection needs, below Python's recursion limit.
MAX_PATH_NODES = 256

#: Paths walked per edge and node of a graph before :func:`from_nir`
#: refuses it (a graph spikemap writes walks each edge once).
PATHS_PER_EDGE = 64

#: Synaptic time constant, in steps of dt, that stands for NIR's
#: instantaneous input into a plain ``LIF`` (the weight is scaled so that the
#: step-end voltage is exact; see ``docs/NIR.md``).
INSTANT_TAU_STEPS = 1e-3


class NirConversionError(InvalidInputError):
    """A network or graph part that has no counterpart on the other side
    (a model NIR has no primitive for, a NIR node spikemap cannot run):
    the message names the population or node and its model."""


@dataclass
class NirNetwork:
    """A network built from a NIR graph: the :class:`Network` (not yet
    built), population ids by NIR node name (neuron and ``Input`` nodes),
    and a spike recorder id per ``Output`` node."""

    net: Network
    populations: Dict[str, int] = field(default_factory=dict)
    inputs: Dict[str, int] = field(default_factory=dict)
    outputs: Dict[str, int] = field(default_factory=dict)


def _full(n: int, value: float) -> np.ndarray:
    return np.full(n, float(value))


class _Nodes(dict):
    """The export's node table, refusing a name that is taken: a population
    named like a node the export adds (``proj0``, ``output``, ``cuba.exc``)
    would otherwise replace that node and leave a wrong graph."""

    def __setitem__(self, name: str, node: Any) -> None:
        if name in self:
            raise NirConversionError(
                f"node name `{name}` is used twice: a population is named like a node the export adds "
                "(`proj<k>`, `<population>.<channel>`, `<population>.output`, `output`); rename the population"
            )
        super().__setitem__(name, node)


# ------------------------------------------------------------------ export
def to_nir(net: Network, time_unit_ms: float = 1000.0, outputs: Optional[Sequence[str]] = None) -> "nir.NIRGraph":
    """The network as a ``nir.NIRGraph`` (builds it if needed: projections
    are read back from the built network).

    Times are written in units of ``time_unit_ms`` (1000: seconds).
    ``outputs`` names the populations that get an ``Output`` node (default:
    every LIF population that projects to no other population, or every
    LIF population when each projects to another, as in a recurrent E-I
    network).

    Raises:
        NirConversionError: a population of a model NIR has no primitive
            for, or with transmission noise; a projection with more than
            ``MAX_DELAY_GROUPS`` distinct delays; a population named like a
            node the export adds (``proj0``, ``cuba.exc``, ``output``).
    """
    if not time_unit_ms > 0:
        raise NirConversionError(f"time_unit_ms must be > 0, got {time_unit_ms}")
    net.build()
    dt_ms = net.dt_ms
    pops = [net.population_info(k) for k in range(net.population_count)]
    params = [net.population_params(k) for k in range(net.population_count)]
    projs = [net.projection(k) for k in range(net.projection_count)]
    for info, p in zip(pops, params):
        model = info["model"]
        if model != "CubaLif" and model not in SOURCES:
            raise NirConversionError(
                f"population `{info['name']}` ({model}) has no NIR primitive "
                "(NIR maps LIF neurons, spike sources, linear projections and delays)"
            )
        if any(p.get(k, 0.0) != 0.0 for k in ("noise_jitter_ms", "noise_drop_prob", "noise_payload_bits")):
            raise NirConversionError(
                f"population `{info['name']}` ({model}) has transmission noise, which NIR does not describe"
            )
    used: Dict[int, set] = {k: set() for k in range(len(pops))}
    for pr in projs:
        used[pr["post"]].add(pr["channel"])

    nodes: Dict[str, Any] = _Nodes()
    edges: List[Tuple[str, str]] = []
    target: Dict[Tuple[int, str], str] = {}  # (pop, channel) -> node name
    for k, (info, p) in enumerate(zip(pops, params)):
        name, n = info["name"], info["len"]
        if info["model"] in SOURCES:
            nodes[name] = nir.Input(input_type={"input": np.array([n])})
            continue
        meta = {"t_ref_ms": p["t_ref_ms"]} if p["t_ref_ms"] > 0 else {}
        tau_m = p["tau_m_ms"] / time_unit_ms
        taus = {"exc": p["tau_e_ms"] / time_unit_ms, "inh": p["tau_i_ms"] / time_unit_ms}
        common = dict(
            v_leak=_full(n, p["v_rest_mv"]),
            v_threshold=_full(n, p["v_th_mv"]),
            v_reset=_full(n, p["v_reset_mv"]),
        )
        if len(used[k]) < 2:
            channel = next(iter(used[k]), "exc")
            tau_s = taus[channel]
            nodes[name] = nir.CubaLIF(
                tau_syn=_full(n, tau_s),
                tau_mem=_full(n, tau_m),
                r=_full(n, 1.0),
                w_in=_full(n, tau_s),
                metadata=meta,
                **common,
            )
            target[(k, channel)] = name
        else:
            nodes[name] = nir.LIF(tau=_full(n, tau_m), r=_full(n, 1.0), metadata=meta, **common)
            for channel, tau_s in taus.items():
                syn = f"{name}.{channel}"
                nodes[syn] = nir.LI(tau=_full(n, tau_s), r=_full(n, tau_s), v_leak=_full(n, 0.0))
                edges.append((syn, name))
                target[(k, channel)] = syn

    for j, pr in enumerate(projs):
        pre, post = pops[pr["pre"]], pops[pr["post"]]
        delays = np.asarray(pr["delays"], dtype=np.int64)
        groups = np.unique(delays)
        if len(groups) > MAX_DELAY_GROUPS:
            raise NirConversionError(
                f"projection {j} (`{pre['name']}` -> `{post['name']}`) has {len(groups)} distinct delays; "
                f"NIR needs one Linear and Delay node per delay (at most {MAX_DELAY_GROUPS} here)"
            )
        for d in groups:
            sel = delays == d
            w = np.zeros((post["len"], pre["len"]))
            np.add.at(w, (pr["post_idx"][sel], pr["pre_idx"][sel]), pr["weights"][sel])
            lin = f"proj{j}" if len(groups) == 1 else f"proj{j}.d{int(d)}"
            nodes[lin] = nir.Linear(weight=w)
            edges.append((pre["name"], lin))
            last = lin
            if d > 1:
                nodes[f"{lin}.delay"] = nir.Delay(delay=_full(post["len"], (d - 1) * dt_ms / time_unit_ms))
                edges.append((lin, f"{lin}.delay"))
                last = f"{lin}.delay"
            edges.append((last, target[(pr["post"], pr["channel"])]))

    if outputs is None:
        lifs = [k for k, info in enumerate(pops) if info["model"] == "CubaLif"]
        ends = [k for k in lifs if all(pr["post"] == k for pr in projs if pr["pre"] == k)]
        outputs = [pops[k]["name"] for k in (ends or lifs)]
    names = {info["name"]: info for info in pops}
    for name in outputs:
        if name not in names:
            raise NirConversionError(f"`{name}` in outputs is not a population of the network")
        out = "output" if len(outputs) == 1 else f"{name}.output"
        nodes[out] = nir.Output(output_type={"output": np.array([names[name]["len"]])})
        edges.append((name, out))
    # NIR's type inference starts from Input nodes; a network without
    # sources (CUBA: recurrent, driven by its initial state) has none, and
    # it gives up on some loops through inputs too: the graph is the same
    # without it (every node carries its types).
    has_input = any(isinstance(v, nir.Input) for v in nodes.values())
    if has_input:
        try:
            return nir.NIRGraph(nodes=dict(nodes), edges=edges, metadata={}, type_check=True)
        except ValueError:
            pass
    return nir.NIRGraph(nodes=dict(nodes), edges=edges, metadata={}, type_check=False)


# ------------------------------------------------------------------ import
def _floats(node_name: str, field_name: str, values: Any) -> np.ndarray:
    """A node's field as finite float64 values (flattened)."""
    try:
        a = np.ravel(np.asarray(values, dtype=np.float64))
    except (TypeError, ValueError) as exc:
        raise NirConversionError(f"node `{node_name}`: `{field_name}` is not numeric ({exc})") from None
    bad = int(np.count_nonzero(~np.isfinite(a)))
    if bad:
        raise NirConversionError(f"node `{node_name}`: `{field_name}` has {bad} non-finite value(s) (NaN or inf)")
    return a


def _uniform(node_name: str, field_name: str, values: Any, positive: bool = False) -> float:
    a = _floats(node_name, field_name, values)
    if a.size == 0:
        raise NirConversionError(f"node `{node_name}`: `{field_name}` is empty (a node without neurons)")
    if not np.all(a == a[0]):
        raise NirConversionError(
            f"node `{node_name}`: `{field_name}` varies across neurons; a spikemap population shares "
            "its parameters (split the node into one per value)"
        )
    if positive and not a[0] > 0:
        raise NirConversionError(f"node `{node_name}`: `{field_name}` must be > 0, got {a[0]}")
    return float(a[0])


def _size(node: Any) -> int:
    if isinstance(node, nir.Input):
        return int(np.prod(node.input_type["input"]))
    if isinstance(node, nir.CubaLIF):
        return int(np.size(node.v_threshold))
    if isinstance(node, (nir.LIF, nir.LI)):
        return int(np.size(node.tau))
    raise AssertionError(type(node))


def _steps(name: str, delay: Any, scale: float, dt_ms: float, n: int) -> np.ndarray:
    """Delays (time units) as whole steps of dt, one per element."""
    x = _floats(name, "delay", delay) * scale / dt_ms
    if x.size not in (1, n):
        raise NirConversionError(f"Delay node `{name}`: {x.size} delays for {n} elements")
    x = np.broadcast_to(x, (n,))
    steps = np.rint(x)
    if np.any(np.abs(x - steps) > 1e-6 * np.maximum(1.0, steps)) or np.any(steps < 0):
        raise NirConversionError(f"Delay node `{name}`: delays are not whole non-negative numbers of steps of dt")
    return steps.astype(np.int64)


def from_nir(
    graph: "nir.NIRGraph",
    dt_ms: float,
    time_unit_ms: float = 1000.0,
    seed: int = 0,
    threads: int = 1,
    mode: str = "auto",
) -> NirNetwork:
    """Builds a :class:`Network` (stepped at ``dt_ms``) from a NIR graph
    whose times are in units of ``time_unit_ms`` (1000: seconds).

    Every ``Input`` node becomes a host-input population, every ``CubaLIF``
    or ``LIF`` node a ``CubaLif`` population (``LI`` nodes with
    ``v_leak = 0`` that feed only one LIF are its synaptic currents), every
    path ``source [-> Delay] -> Linear/Affine [-> Delay] -> neuron`` one
    projection, every ``Output`` node a spike recorder of the population
    that feeds it. Neurons start at rest (``v = v_leak``).

    Raises:
        NirConversionError: a node spikemap has no model for (nested
            graphs, convolutions, LI readouts, ...), an ``Affine`` with a
            nonzero bias, parameters that vary across one node's neurons,
            that are not finite numbers, or time constants that are not
            > 0, a node without neurons, delays that are not whole steps,
            a loop of non-neuron nodes (``Delay``, ``Linear``) or more than
            :data:`MAX_PATH_NODES` of them between two neurons, and
            non-neuron nodes that fork and merge into more than
            :data:`PATHS_PER_EDGE` times the graph's size of paths (each
            path is a projection).
    """
    if not time_unit_ms > 0:
        raise NirConversionError(f"time_unit_ms must be > 0, got {time_unit_ms}")
    T = float(time_unit_ms)
    nodes: Dict[str, Any] = dict(graph.nodes)
    succ: Dict[str, List[str]] = {k: [] for k in nodes}
    pred: Dict[str, List[str]] = {k: [] for k in nodes}
    for a, b in graph.edges:
        if a not in nodes or b not in nodes:
            raise NirConversionError(f"edge ({a!r}, {b!r}) names a node the graph does not have")
        succ[a].append(b)
        pred[b].append(a)

    # Synaptic filters: LI nodes with v_leak 0 whose only consumer is one LIF.
    feeders: Dict[str, List[str]] = {}
    for name, node in nodes.items():
        if isinstance(node, nir.LI):
            outs = succ[name]
            if len(outs) == 1 and isinstance(nodes[outs[0]], nir.LIF) and np.all(np.asarray(node.v_leak) == 0):
                feeders.setdefault(outs[0], []).append(name)
            else:
                raise NirConversionError(
                    f"node `{name}` (LI) is not a synaptic current of one LIF (v_leak 0, one LIF after it): "
                    "spikemap has no non-spiking leaky integrator"
                )

    net = Network(dt_ms=dt_ms, seed=seed, threads=threads, mode=mode)
    out = NirNetwork(net=net)
    # (pop id, channel, per-target gain: the voltage jump in mV per unit weight)
    entry: Dict[str, Tuple[int, str, np.ndarray]] = {}
    for name, node in nodes.items():
        if isinstance(node, nir.Input):
            pid = net.add_spike_input(name, _size(node))
            out.inputs[name] = out.populations[name] = pid
        elif isinstance(node, (nir.CubaLIF, nir.LIF)):
            n = _size(node)
            lif = isinstance(node, nir.LIF)
            tau_m = _uniform(name, "tau" if lif else "tau_mem", node.tau if lif else node.tau_mem, positive=True) * T
            v_leak = _uniform(name, "v_leak", node.v_leak)
            r = np.broadcast_to(_floats(name, "r", node.r), (n,))
            taus: List[float] = []
            gains: List[np.ndarray] = []
            if not lif:
                tau_raw = _uniform(name, "tau_syn", node.tau_syn, positive=True)
                w_in = np.broadcast_to(_floats(name, "w_in", node.w_in), (n,))
                taus, gains = [tau_raw * T], [r * w_in / tau_raw]
                chans = [name]
            else:
                chans = feeders.get(name, [])
                direct = [p for p in pred[name] if p not in chans]
                if chans and direct:
                    raise NirConversionError(
                        f"node `{name}` (LIF) has both synaptic-current (LI) and direct inputs; "
                        "a spikemap LIF has two input channels of one kind"
                    )
                if len(chans) > 2:
                    raise NirConversionError(f"node `{name}` (LIF) has {len(chans)} synaptic currents; spikemap's has two")
                for syn in chans:
                    li = nodes[syn]
                    tau_raw = _uniform(syn, "tau", li.tau, positive=True)
                    r_li = np.broadcast_to(_floats(syn, "r", li.r), (n,))
                    taus.append(tau_raw * T)
                    gains.append(r * r_li / tau_raw)
                if not chans:
                    # Instantaneous input: a current of time constant eps whose
                    # step-end effect is the jump r w / tau_m, leaked over the step.
                    eps = INSTANT_TAU_STEPS * dt_ms
                    taus = [eps]
                    gains = [r * T / tau_m * (tau_m - eps) / eps]
                    chans = [name]
            t_ref = _uniform(name, 'metadata["t_ref_ms"]', node.metadata.get("t_ref_ms", 0.0)) if node.metadata else 0.0
            tau_e = taus[0] if taus else tau_m
            tau_i = taus[1] if len(taus) > 1 else tau_e
            pid = net.add_lif(
                name,
                n,
                tau_m_ms=tau_m,
                v_rest_mv=v_leak,
                v_th_mv=_uniform(name, "v_threshold", node.v_threshold),
                v_reset_mv=_uniform(name, "v_reset", node.v_reset),
                t_ref_ms=t_ref,
                tau_e_ms=tau_e,
                tau_i_ms=tau_i,
                v_init_mv=v_leak,
            )
            out.populations[name] = pid
            for ch_node, channel, gain in zip(chans, ("exc", "inh"), gains):
                entry[ch_node] = (pid, channel, np.asarray(gain, dtype=np.float64))
        elif isinstance(node, (nir.Linear, nir.Affine, nir.Delay, nir.Output, nir.LI)):
            continue
        else:
            raise NirConversionError(
                f"node `{name}` ({type(node).__name__}) has no spikemap counterpart "
                "(spikemap reads Input, Output, Linear, Affine, Delay, CubaLIF, LIF and LI synaptic currents)"
            )

    # In node order: the projections' order fixes the delivery order.
    spiking = [k for k in nodes if isinstance(nodes[k], (nir.Input, nir.CubaLIF, nir.LIF))]

    def connect(src: str, w: np.ndarray, d_pre: np.ndarray, d_post: np.ndarray, dst: str) -> None:
        pid, channel, gain = entry[dst]
        j, i = np.nonzero(w)  # by target, then source: each source's row in target order
        if len(j) == 0:
            return
        weights = w[j, i] * gain[j]
        steps = 1 + d_pre[i] + d_post[j]
        net.connect_sparse(out.populations[src], pid, channel, i, j, weights, steps)

    # Every path from a neuron to a neuron is a projection, so a graph whose
    # non-neuron nodes fork and merge again has exponentially many; a walk
    # of `PATHS_PER_EDGE` times the graph's size refuses that in time.
    walked = [0]
    max_walked = PATHS_PER_EDGE * (len(graph.edges) + len(nodes))

    def walk(src: str, at: str, w: Optional[np.ndarray], d_pre: np.ndarray, d_post: np.ndarray,
             path: Tuple[str, ...]) -> None:
        node = nodes[at]
        walked[0] += 1
        if walked[0] > max_walked:
            raise NirConversionError(
                f"the graph's Delay/Linear nodes branch and merge into more than {max_walked} paths "
                f"between neurons (at node `{at}`); each path would be one projection"
            )
        if at in path[1:]:
            # Only neurons may close a loop; a cycle of Delay or Linear
            # nodes would carry spikes around forever without one.
            raise NirConversionError(f"path {' -> '.join(path)} -> {at} returns to `{at}` without passing a neuron")
        if len(path) > MAX_PATH_NODES:
            raise NirConversionError(
                f"path {path[0]} -> ... -> {at} passes more than {MAX_PATH_NODES} nodes between two neurons"
            )
        path = (*path, at)
        if at in entry:
            targets = len(entry[at][2])
            if w is None:  # an identity connection
                n = len(d_pre)
                if n != targets:
                    raise NirConversionError(f"path {' -> '.join(path)}: {n} sources into {targets} neurons")
                w = np.eye(n)
                d_post = np.zeros(n, dtype=np.int64)
            elif w.shape[0] != targets:
                raise NirConversionError(
                    f"path {' -> '.join(path)}: a weight of {w.shape[0]} rows into {targets} neurons")
            connect(src, w, d_pre, d_post, at)
        elif isinstance(node, nir.Output):
            return
        elif isinstance(node, nir.Delay):
            if w is None:
                d_pre = d_pre + _steps(at, node.delay, T, dt_ms, len(d_pre))
            else:
                d_post = d_post + _steps(at, node.delay, T, dt_ms, len(d_post))
            for nxt in succ[at]:
                walk(src, nxt, w, d_pre, d_post, path)
        elif isinstance(node, (nir.Linear, nir.Affine)):
            if w is not None:
                raise NirConversionError(f"path {' -> '.join(path)}: two linear maps in series are not one projection")
            if isinstance(node, nir.Affine) and np.any(np.asarray(node.bias) != 0):
                raise NirConversionError(
                    f"node `{at}` (Affine) has a nonzero bias: a constant input current, which spikemap's LIF lacks"
                )
            wm = np.asarray(node.weight, dtype=np.float64)
            if wm.ndim != 2 or wm.shape[1] != len(d_pre):
                raise NirConversionError(f"node `{at}`: weight shape {wm.shape} does not take {len(d_pre)} inputs")
            for nxt in succ[at]:
                walk(src, nxt, wm, d_pre, np.zeros(wm.shape[0], dtype=np.int64), path)
        else:
            raise NirConversionError(f"path {' -> '.join(path)}: node `{at}` ({type(node).__name__}) cannot carry spikes here")

    for src in spiking:
        n = _size(nodes[src])
        for nxt in succ[src]:
            walk(src, nxt, None, np.zeros(n, dtype=np.int64), np.zeros(0, dtype=np.int64), (src,))
    for name, node in nodes.items():
        if isinstance(node, nir.Output):
            feeding = [p for p in pred[name] if p in spiking]
            if len(feeding) != 1 or len(pred[name]) != 1:
                raise NirConversionError(f"Output `{name}` is not fed by exactly one spiking node")
            out.outputs[name] = net.record_spikes(out.populations[feeding[0]])
    return out
