"""The spiking simulator from Python.

:class:`Network` (compiled, from :mod:`spikemap._core`) builds populations
and projections explicitly, runs on a fixed clock ``dt_ms`` and hands spikes
and sampled state back as numpy arrays. This module adds pure-Python helpers
for phase codes (complex weights as delay + magnitude, phase readout), rate
readout, spike statistics, the CUBA benchmark network and raster plots.

Populations: LIF with exponential current synapses (``add_lif``),
resonate-and-fire (``add_resonator``, with an output ``gate``), the phase
operators (``add_phase_sum`` / ``add_phase_diff`` / ``add_phase_mult``), the
one-shot fractional binder (``add_fractional_binder``: an axis phase latched
from one spike, raised to the power carried by a graded spike), the gated
quadrature demodulator (``add_demodulator``: spike times to graded
amplitudes), the rate-coded signed counter (``add_rate_readout``), relays
that pass a spike on in its arrival step (``add_relay``: delay chains), and sources (periodic,
Poisson, spike times, and ``add_spike_input``: neurons that fire when the
host calls ``inject``). Projections: dense, one-to-one, block-diagonal
(``connect_blocks``), sparse pairs and random; weights and delays are
scalars or arrays of exactly the projection's shape (else ``ShapeError``).
``set_noise(pop, jitter_ms, drop_prob, payload_bits)`` makes a population's
outgoing spikes unreliable (seeded per population).

Integration: ``mode="clock"`` updates every neuron every step; ``"event"``
touches a neuron only when an input reaches it or its predicted spike is
due (its state is propagated in closed form over the gap; spikes wait in a
timing wheel keyed by delivery step; every model but Poisson sources can);
``"auto"`` takes ``"event"`` when every model supports it, none is LIF
(LIF networks such as CUBA are driven at every step, where the clock is
faster) and no projection is dense. Both give the same spikes (to float
rounding where a state decays or rotates in closed form over long gaps).
In the clock mode ``delivery`` picks how delayed inputs reach a population:
``"ring"`` (an accumulation ring of ``max delay + 1`` slots), ``"sorted"``
(each source's synapses sorted by delay, spikes filed by due step into
buckets that are read once; for rings far larger than the caches) or
``"auto"`` (sorted for rings of at least 16 MiB where the network runs step
by step); bitwise the same results.
A feed-forward clock-mode network (no cycle, no delay-1 shortcut) runs in
windows (``windowed=True``, the default): population after population over
many steps, a target receiving a window's spikes block of neurons by block
while its ring stays in cache (rings of twice the longest delay + 1 slots);
bitwise the same results, several times faster for dense delayed
projections. ``windowed=False`` runs every network step by step.
``stats()`` returns the
engine's counters (spikes, dropped spikes, synaptic events and neuron
updates per population).

Order of operations within step ``n``: deliver what is due (per-event
targets event by event, linear targets as per-channel sums) -> update every
neuron over ``(t_n, t_{n+1}]`` with its exact step -> threshold -> reset
(spikes are labelled ``n``) -> record -> emit into the targets' delay rings
(a synapse of delay ``d >= 1`` delivers at the start of step ``n + d``;
``d = 1`` is Brian2's zero delay).

Example (a resonator bundling three phase-coded inputs fires at the phase
of their complex sum):

>>> import numpy as np
>>> from spikemap.snn import Network, first_spike_phases
>>> net = Network(dt_ms=0.1)
>>> src = net.add_periodic("in", [0.10, 0.20, 0.25], period_ms=100.0, stop_ms=100.0)
>>> res = net.add_resonator("res", 1, freq_hz=10.0)
>>> _ = net.connect_dense(src, res, "re", weights=1.0, delays=1000)
>>> rec = net.record_spikes(res)
>>> net.run(3000)
>>> z = first_spike_phases(net, rec, 1, start_step=2000, steps_per_cycle=1000)
>>> round(float(np.angle(z[0]) / (2 * np.pi)), 2), round(float(abs(z[0])), 3)
(0.18, 2.774)

Host input and counters (two spikes injected into an input neuron kick an
undamped resonator, which then fires once a cycle; the engine counts them):

>>> net = Network(dt_ms=0.1, mode="event")
>>> host = net.add_spike_input("host", 1)
>>> res = net.add_resonator("res", 1, freq_hz=100.0)
>>> _ = net.connect_dense(host, res, "re", weights=1.0, delays=1)
>>> net.inject(host, [0, 0], [10, 20])
>>> net.run(1000)
>>> [(p["name"], p["spikes"], p["events"]) for p in net.stats()["populations"]]
[('host', 2, 0), ('res', 9, 2)]
>>> net.mode
'event'
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional, Tuple

import numpy as np

from spikemap import _core
from spikemap._typed import integer, number
from spikemap._core import (
    DEFAULT_PARALLEL_MIN_NEURONS,
    MAX_DELAY_STEPS,
    MAX_RANDOM_SYNAPSES,
    MAX_RECORDED_SPIKES,
    MAX_RECORDED_STATE_VALUES,
    MAX_RING_BYTES,
    Network,
)

__all__ = [
    "Network",
    "MAX_DELAY_STEPS",
    "MAX_RANDOM_SYNAPSES",
    "MAX_RECORDED_SPIKES",
    "MAX_RECORDED_STATE_VALUES",
    "MAX_RING_BYTES",
    "DEFAULT_PARALLEL_MIN_NEURONS",
    "phase_to_position",
    "phase_to_delay",
    "complex_to_synapses",
    "first_spike_phases",
    "spike_counts",
    "isi_cv",
    "mean_rate_hz",
    "CubaNetwork",
    "cuba_network",
    "raster",
]


def phase_to_position(phase: Any, steps_per_cycle: int) -> np.ndarray:
    """Cycle position ``round(phase * P) mod P`` (steps) of phases in cycles,
    rounded as the engine rounds (halves away from zero; the Rust
    ``spikemap::snn::phase_to_position``).

    >>> phase_to_position([0.25, 0.9999, -0.1], 1000).tolist()
    [250, 0, 900]
    >>> phase_to_position(0.125, 4).tolist()  # a half step rounds up
    1
    """
    return _core.phase_to_position(phase, steps_per_cycle)


def phase_to_delay(phase: Any, steps_per_cycle: int) -> np.ndarray:
    """Synaptic delay in ``[1, P]`` steps that shifts a phase by ``phase``
    cycles (position 0 becomes a whole cycle ``P``; the Rust
    ``spikemap::snn::phase_to_delay``).

    >>> phase_to_delay([0.0, 0.3], 1000).tolist()
    [1000, 300]
    """
    return _core.phase_to_delay(phase, steps_per_cycle)


def complex_to_synapses(weights: Any, steps_per_cycle: int) -> Tuple[np.ndarray, np.ndarray]:
    """Splits complex weights into ``(magnitudes, delays)``: the delay
    carries ``arg(w) / 2 pi`` cycles, the magnitude ``|w|``.

    >>> m, d = complex_to_synapses(np.array([1j, -2.0]), 1000)
    >>> m.tolist(), d.tolist()
    ([1.0, 2.0], [250, 500])
    """
    w = np.asarray(weights, dtype=np.complex128)
    phase = np.angle(w) / (2.0 * np.pi)
    return np.abs(w), phase_to_delay(phase, steps_per_cycle)


def first_spike_phases(
    net: Network, rec: int, n: int, start_step: int, steps_per_cycle: int
) -> np.ndarray:
    """Phase readout over one cycle: the first spike of each of ``n``
    neurons in ``[start_step, start_step + P)`` as ``payload * e^{i 2 pi
    phase}``, 0 for a silent neuron (Orchard's ``spikes2complex``).

    The phase is the spike's cycle position ``step mod P`` over ``P``.
    """
    ids, steps, payloads = net.spikes(rec)
    out = np.zeros(n, dtype=np.complex128)
    seen = np.zeros(n, dtype=bool)
    sel = (steps >= start_step) & (steps < start_step + steps_per_cycle) & (ids < n)
    for i, s, p in zip(ids[sel], steps[sel], payloads[sel]):
        if not seen[i]:
            seen[i] = True
            out[i] = p * np.exp(2j * np.pi * (int(s) % steps_per_cycle) / steps_per_cycle)
    return out


def _spike_arrays(ids: Any, steps: Any) -> Tuple[np.ndarray, np.ndarray]:
    """``ids`` and ``steps`` as arrays, refused unless equally long and 1-D."""
    ids, steps = np.asarray(ids), np.asarray(steps)
    if ids.shape != steps.shape or ids.ndim != 1:
        raise _core.ShapeError(f"ids {ids.shape} and steps {steps.shape} must be equally long 1-D arrays")
    # Neuron ids and steps are counts: a cast would make 1.5 neuron 1.
    for name, a in (("ids", ids), ("steps", steps)):
        if len(a) and a.dtype.kind not in "iu":
            raise _core.InvalidInputError(f"{name} must hold integers, got dtype {a.dtype}")
    return ids, steps


def spike_counts(ids: np.ndarray, steps: np.ndarray, n: int, from_step: int, to_step: int) -> np.ndarray:
    """Spikes of each of ``n`` neurons in steps ``[from_step, to_step)``:
    the rate-coded readout.

    >>> spike_counts(np.array([0, 2, 2]), np.array([1, 5, 9]), 3, 0, 10).tolist()
    [1, 0, 2]

    Raises:
        spikemap.ShapeError: when ``ids`` and ``steps`` differ in length.
        spikemap.IndexOutOfRangeError: for an id outside ``0..n`` (its
            spikes would otherwise be dropped without a word).
    """
    ids, steps = _spike_arrays(ids, steps)
    if integer(n, "n") < 0:
        raise _core.InvalidParameterError(f"n must be >= 0, got {n}")
    if len(ids) and (ids.min() < 0 or ids.max() >= n):
        raise _core.IndexOutOfRangeError(f"neuron ids must lie in 0..{n}, got {ids.min()}..{ids.max()}")
    sel = (steps >= from_step) & (steps < to_step)
    return np.bincount(ids[sel].astype(np.int64), minlength=n)


def mean_rate_hz(ids: np.ndarray, n: int, duration_ms: float) -> float:
    """Mean firing rate (Hz) of ``n`` neurons over ``duration_ms``.

    >>> mean_rate_hz(np.array([0, 1, 1]), 2, 100.0)
    15.0

    Raises:
        spikemap.InvalidParameterError: for ``n < 1`` or a duration that is
            not finite and > 0.
    """
    if integer(n, "n") < 1:
        raise _core.InvalidParameterError(f"n must be >= 1, got {n}")
    if not number(duration_ms, "duration_ms") > 0:
        raise _core.InvalidParameterError(f"duration_ms must be finite and > 0, got {duration_ms}")
    return float(len(ids)) / n / (duration_ms * 1e-3)


def isi_cv(ids: np.ndarray, steps: np.ndarray, min_spikes: int = 3) -> float:
    """Mean over neurons (with at least ``min_spikes`` spikes) of the
    coefficient of variation of their inter-spike intervals.

    >>> isi_cv(np.array([0, 0, 0, 0]), np.array([0, 10, 20, 30]))
    0.0

    Raises:
        spikemap.ShapeError: when ``ids`` and ``steps`` differ in length.
        spikemap.InvalidParameterError: for ``min_spikes < 2`` (one spike
            has no interval).
    """
    ids, steps = _spike_arrays(ids, steps)
    if integer(min_spikes, "min_spikes") < 2:
        raise _core.InvalidParameterError(f"min_spikes must be >= 2 (one spike has no interval), got {min_spikes}")
    order = np.lexsort((steps, ids))
    ids, steps = ids[order], steps[order].astype(np.float64)
    cvs = []
    bounds = np.flatnonzero(np.diff(ids)) + 1
    for chunk in np.split(steps, bounds):
        if len(chunk) >= min_spikes:
            isi = np.diff(chunk)
            cvs.append(isi.std() / isi.mean())
    return float(np.mean(cvs)) if cvs else float("nan")


@dataclass
class CubaNetwork:
    """The CUBA benchmark network: the :class:`Network`, its LIF population
    id and spike recorder id."""

    net: Network
    pop: int
    rec: int
    n: int


def cuba_network(
    n: int = 4000,
    n_exc: int = 3200,
    p: float = 0.02,
    seed: int = 1,
    threads: int = 1,
    dt_ms: float = 0.1,
    w_e_mv: float = 60 * 0.27 / 10,
    w_i_mv: float = -20 * 4.5 / 10,
    parallel_min_neurons: Optional[int] = None,
    mode: str = "auto",
) -> CubaNetwork:
    """The Vogels-Abbott CUBA network as in Brian2's ``examples/CUBA.py``:
    ``n`` LIF neurons (tau_m 20 ms, E_l -49 mV, V_th -50 mV, V_r -60 mV,
    refractory 5 ms, tau_e 5 ms, tau_i 10 ms), the first ``n_exc``
    excitatory, connection probability ``p`` (self-connections allowed),
    zero synaptic delay (1 step here), initial V uniform in [V_r, V_th].
    ``threads`` and ``parallel_min_neurons`` set the thread team and the size from
    which a population is updated in parallel (``None``:
    :data:`DEFAULT_PARALLEL_MIN_NEURONS`; results do not depend on
    either); ``mode`` the integration mode (``"auto"`` runs LIF on the
    clock; ``"event"`` gives the same spikes).

    >>> c = cuba_network(n=400, n_exc=320, p=0.05, seed=3)
    >>> c.net.run_ms(100.0)
    >>> ids, steps, _ = c.net.spikes(c.rec)
    >>> len(ids) > 0
    True
    """
    net = Network(dt_ms=dt_ms, seed=seed, threads=threads, parallel_min_neurons=parallel_min_neurons,
                  mode=mode)
    pop = net.add_lif("cuba", n)
    net.connect_random(pop, pop, "exc", p, seed * 2 + 1, w_e_mv, 1, pre_start=0, pre_stop=n_exc)
    net.connect_random(pop, pop, "inh", p, seed * 2 + 2, w_i_mv, 1, pre_start=n_exc, pre_stop=n)
    rng = np.random.default_rng(seed)
    net.set_state(pop, "v", -60.0 + rng.random(n) * 10.0)
    rec = net.record_spikes(pop)
    return CubaNetwork(net=net, pop=pop, rec=rec, n=n)


def raster(
    ax: Any,
    ids: np.ndarray,
    steps: np.ndarray,
    dt_ms: float,
    offset: int = 0,
    cycle_ms: Optional[float] = None,
    t_max_ms: Optional[float] = None,
    label: Optional[str] = None,
    **scatter_kw: Any,
) -> None:
    """Draws a spike raster (time in ms vs neuron id + ``offset``) on a
    matplotlib axis, with dashed cycle boundaries every ``cycle_ms``."""
    kw = {"s": 6, "marker": "|"}
    kw.update(scatter_kw)
    ax.scatter(np.asarray(steps) * dt_ms, np.asarray(ids) + offset, label=label, **kw)
    if cycle_ms is not None:
        end = t_max_ms if t_max_ms is not None else (float(np.max(steps)) * dt_ms if len(steps) else cycle_ms)
        for k in range(int(end // cycle_ms) + 1):
            ax.axvline(k * cycle_ms, color="0.7", lw=0.6, ls="--", zorder=0)
    ax.set_xlabel("time (ms)")
    ax.set_ylabel("neuron")
