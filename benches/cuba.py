"""CUBA benchmark: spikemap against Brian2 (runtime, cpp_standalone on one
thread and with OpenMP on two), and a phase-coded workload. A benchmark,
not a test: it prints tables.

The Vogels-Abbott CUBA network exactly as Brian2's ``examples/CUBA.py``:
4000 LIF (3200 excitatory), p = 0.02, tau_m 20 ms, V_th -50 mV, V_r -60 mV,
E_l -49 mV, refractory 5 ms, tau_e 5 ms, tau_i 10 ms, w_e 1.62 mV,
w_i -9 mV, dt 0.1 ms, V(0) uniform in [V_r, V_th], 1 s of biological time.
Connectivity is random in both simulators (the same statistics, not the same
graph), so rates and CVs are compared as means over seeds.

Usage (from the repository root, after ``make ext``)::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benches/cuba.py            # everything
    .venv/bin/python benches/cuba.py --skip-standalone --stat-seeds 3  # quicker

The spikemap rows run the clock mode (what ``mode="auto"`` picks for
LIF), and once the event mode, which gives the same spikes.

Wall times are the best of several runs of the same network (the machine
is shared; the minimum is the least disturbed figure). Brian2's
cpp_standalone time is the run time its binary reports (reruns of the
built binary), its build time the rest of ``device.build``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import tempfile
import time
from typing import Callable, Dict, List, Optional, Tuple

import numpy as np

import spikemap.snn as snn

N, N_EXC, P_CONN = 4000, 3200, 0.02
DURATION_MS = 1000.0


def stats(ids: np.ndarray, steps: np.ndarray) -> Tuple[float, float]:
    return snn.mean_rate_hz(ids, N, DURATION_MS), snn.isi_cv(ids, steps)


# --------------------------------------------------------------------- ours
def ours(seed: int, threads: int, repeats: int, mode: str = "auto") -> Dict[str, float]:
    t0 = time.perf_counter()
    c = snn.cuba_network(seed=seed, threads=threads, mode=mode)
    c.net.build()
    build = time.perf_counter() - t0
    runs = []
    first_stats = None
    events = 0
    for r in range(repeats):
        if r > 0:  # a fresh network with the same seed: identical run
            c = snn.cuba_network(seed=seed, threads=threads, mode=mode)
            c.net.build()
        t1 = time.perf_counter()
        c.net.run_ms(DURATION_MS)
        runs.append(time.perf_counter() - t1)
        if first_stats is None:
            ids, steps, _ = c.net.spikes(c.rec)
            first_stats = stats(ids, steps)
            events = c.net.synaptic_events
    rate, cv = first_stats
    run = min(runs)
    return dict(build=build, run=run, rate=rate, cv=cv, events=events, eps=events / run)


# ------------------------------------------------------------------- Brian2
def brian_network(b2, seed: int):
    from brian2 import ms, mV, second, NeuronGroup, Synapses, SpikeMonitor, Network

    b2.seed(seed)
    taum, taue, taui = 20 * ms, 5 * ms, 10 * ms
    Vt, Vr, El = -50 * mV, -60 * mV, -49 * mV
    eqs = """
    dv/dt  = (ge+gi-(v-El))/taum : volt (unless refractory)
    dge/dt = -ge/taue : volt
    dgi/dt = -gi/taui : volt
    """
    ns = dict(taum=taum, taue=taue, taui=taui, Vt=Vt, Vr=Vr, El=El)
    P = NeuronGroup(N, eqs, threshold="v>Vt", reset="v = Vr", refractory=5 * ms, method="exact", namespace=ns)
    P.v = "Vr + rand() * (Vt - Vr)"
    P.ge = 0 * mV
    P.gi = 0 * mV
    we = (60 * 0.27 / 10) * mV
    wi = (-20 * 4.5 / 10) * mV
    Ce = Synapses(P, P, on_pre="ge += we", namespace=dict(we=we))
    Ci = Synapses(P, P, on_pre="gi += wi", namespace=dict(wi=wi))
    Ce.connect("i<3200", p=P_CONN)
    Ci.connect("i>=3200", p=P_CONN)
    s_mon = SpikeMonitor(P)
    net = Network(P, Ce, Ci, s_mon)
    return net, Ce, Ci, s_mon, second


def brian_events(Ce, Ci, i_spk: np.ndarray) -> int:
    deg = np.bincount(np.asarray(Ce.i[:]), minlength=N) + np.bincount(np.asarray(Ci.i[:]), minlength=N)
    return int(deg[i_spk].sum())


def brian_runtime(b2, seed: int, repeats: int) -> Dict[str, float]:
    from brian2 import ms

    b2.set_device("runtime")
    b2.prefs.codegen.target = "cython"
    runs, compile_s, out = [], 0.0, None
    for r in range(repeats):
        t0 = time.perf_counter()
        net, Ce, Ci, mon, second = brian_network(b2, seed)
        net.run(0 * ms)  # code generation and compilation happen here
        prep = time.perf_counter() - t0
        t1 = time.perf_counter()
        net.run(DURATION_MS * ms)
        runs.append(time.perf_counter() - t1)
        if r == 0:
            compile_s = prep
            i = np.asarray(mon.i[:])
            steps = np.round(np.asarray(mon.t / ms) / 0.1).astype(np.int64)
            rate, cv = stats(i, steps)
            out = dict(build=compile_s, rate=rate, cv=cv, events=brian_events(Ce, Ci, i))
    out["run"] = min(runs)
    out["eps"] = out["events"] / out["run"]
    return out


def brian_standalone(b2, seed: int, repeats: int, openmp_threads: int = 0) -> Dict[str, float]:
    """Brian2's cpp_standalone target; ``openmp_threads > 0`` builds it with
    OpenMP on that many threads (``prefs.devices.cpp_standalone.openmp_threads``)."""
    from brian2 import ms, device

    workdir = tempfile.mkdtemp(prefix="cuba_standalone_")
    b2.prefs.devices.cpp_standalone.openmp_threads = openmp_threads
    try:
        b2.set_device("cpp_standalone", directory=workdir, build_on_run=False)
        net, Ce, Ci, mon, second = brian_network(b2, seed)
        net.run(DURATION_MS * ms)
        t0 = time.perf_counter()
        device.build(directory=workdir, compile=True, run=True, debug=False)
        total = time.perf_counter() - t0
        run_times = [float(device._last_run_time)]
        for _ in range(repeats - 1):
            try:
                device.run(directory=workdir, with_output=False, run_args=None)
                run_times.append(float(device._last_run_time))
            except Exception:  # an older API: keep the single timing
                break
        i = np.asarray(mon.i[:])
        steps = np.round(np.asarray(mon.t / ms) / 0.1).astype(np.int64)
        rate, cv = stats(i, steps)
        events = brian_events(Ce, Ci, i)
        run = min(run_times)
        return dict(build=total - run_times[0], run=run, rate=rate, cv=cv, events=events, eps=events / run)
    finally:
        b2.prefs.devices.cpp_standalone.openmp_threads = 0
        device.reinit()
        device.activate()
        b2.set_device("runtime")
        shutil.rmtree(workdir, ignore_errors=True)


# -------------------------------------------------------------- phase work
def phase_workload(threads: int, n: int = 4096, steps_per_cycle: int = 1000, cycles: int = 10,
                   delivery: str = "auto", windowed: bool = True) -> Dict[str, float]:
    """4096 periodic sources -> dense delayed projection (per-synapse delays
    in [1, P], i.e. complex weights of unit magnitude) -> 4096 resonators.
    ``windowed`` (the default) runs this feed-forward network in windows,
    the resonators block by block; else step by step with ``delivery``: the
    engine's ``"ring"`` or ``"sorted"`` path (``"auto"`` picks sorted for
    this 64 MiB ring)."""
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    net = snn.Network(dt_ms=0.1, threads=threads, delivery=delivery, windowed=windowed)
    src = net.add_periodic("axis", rng.random(n), period_ms=100.0)
    res = net.add_resonator("memory", n, freq_hz=10.0)
    delays = snn.phase_to_delay(rng.random((n, n)), steps_per_cycle)
    net.connect_dense(src, res, "re", weights=1.0 / n, delays=delays)
    del delays
    rec = net.record_spikes(res)
    net.build()
    build = time.perf_counter() - t0
    t1 = time.perf_counter()
    c1 = time.process_time()
    net.run(steps_per_cycle * cycles)
    run = time.perf_counter() - t1
    cpu = time.process_time() - c1
    ids, _, _ = net.spikes(rec)
    return dict(
        # The resonators' final state, to check that the paths agree bit for bit.
        state=np.concatenate([net.get_state(res, "re"), net.get_state(res, "im")]),
        build=build,
        run=run,
        cpu=cpu,
        per_cycle=run / cycles,
        events=net.synaptic_events,
        eps=net.synaptic_events / run,
        spikes=len(ids),
        mem_mb=net.memory_bytes / 2**20,
    )


# -------------------------------------------------------------------- main
def fmt_row(name: str, r: Dict[str, float]) -> str:
    return (
        f"| {name} | {r['run']:.4f} | {r['build']:.2f} | {r['eps'] / 1e6:.1f} | "
        f"{r['rate']:.2f} | {r['cv']:.3f} |"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=3, help="timed runs of each Brian2 target")
    ap.add_argument("--ours-repeats", type=int, default=10, help="timed runs of spikemap (cheap)")
    ap.add_argument("--stat-seeds", type=int, default=5, help="seeds for the rate/CV comparison")
    ap.add_argument("--skip-brian", action="store_true")
    ap.add_argument("--skip-standalone", action="store_true")
    ap.add_argument("--skip-phase", action="store_true")
    args = ap.parse_args()

    print(f"# CUBA, {N} LIF, 1 s biological time, dt 0.1 ms; machine: {os.cpu_count()} cores")
    rows: List[Tuple[str, Dict[str, float]]] = []
    for threads in (1, 2):
        label = f"spikemap ({threads} thread{'s' if threads > 1 else ''})"
        rows.append((label, ours(args.seed, threads, args.ours_repeats)))
    # The same network event-driven (the clock mode is the one Auto picks).
    rows.append(("spikemap (1 thread, event mode)", ours(args.seed, 1, args.ours_repeats, "event")))
    b2 = None
    if not args.skip_brian:
        try:
            import brian2 as b2

            b2.prefs.logging.console_log_level = "WARNING"
        except ImportError:
            print("brian2 is not installed: Brian2 rows skipped")
    if b2 is not None:
        rows.append(("Brian2 2.9.0 runtime (cython)", brian_runtime(b2, args.seed, args.repeats)))
        if not args.skip_standalone:
            rows.append(("Brian2 2.9.0 cpp_standalone", brian_standalone(b2, args.seed, args.repeats)))
            rows.append(("Brian2 2.9.0 cpp_standalone, OpenMP 2 threads",
                         brian_standalone(b2, args.seed, args.repeats, openmp_threads=2)))

    print()
    print("| simulator | wall s per biological s | build/compile s | synaptic events per wall s (M) | rate Hz | CV ISI |")
    print("|---|---|---|---|---|---|")
    for name, r in rows:
        print(fmt_row(name, r))
    ref = {name: r for name, r in rows}
    for anchor, a in ref.items():
        if anchor.startswith("Brian2 2.9.0 cpp_standalone"):
            for name, r in rows:
                if name.startswith("spikemap"):
                    print(f"speed-up of {name} over {anchor[len('Brian2 2.9.0 '):]}: "
                          f"{a['run'] / r['run']:.2f}x")

    if args.stat_seeds > 0:
        print()
        print(f"# rate and CV over seeds 1..{args.stat_seeds} (mean +- sd)")
        ours_stats = [ours(s, 1, 1) for s in range(1, args.stat_seeds + 1)]
        table = [("spikemap", ours_stats)]
        if b2 is not None:
            table.append(("Brian2 runtime", [brian_runtime(b2, s, 1) for s in range(1, args.stat_seeds + 1)]))
        print("| simulator | rate Hz | CV ISI |")
        print("|---|---|---|")
        means = {}
        for name, rs in table:
            rates = [r["rate"] for r in rs]
            cvs = [r["cv"] for r in rs]
            means[name] = (statistics.mean(rates), statistics.mean(cvs))
            print(
                f"| {name} | {statistics.mean(rates):.2f} +- {statistics.stdev(rates) if len(rs) > 1 else 0:.2f} | "
                f"{statistics.mean(cvs):.3f} +- {statistics.stdev(cvs) if len(rs) > 1 else 0:.3f} |"
            )
        if "Brian2 runtime" in means:
            (ro, co), (rb, cb) = means["spikemap"], means["Brian2 runtime"]
            print(f"relative difference: rate {100 * (ro - rb) / rb:+.1f} %, CV {100 * (co - cb) / cb:+.1f} %")

    if not args.skip_phase:
        print()
        print("# phase-coded workload: 4096 periodic sources -> dense delayed projection -> 4096 resonators,")
        print("# 1000 steps per cycle, 10 cycles (16.7 M synapses, u16 delays)")
        print("| path | threads | build s | run s | CPU s | s per cycle | synaptic events per wall s (M) | memory MiB |")
        print("|---|---|---|---|---|---|---|---|")
        states = {}
        paths = [
            ("windowed", {}),
            ("step by step, ring", dict(delivery="ring", windowed=False)),
            ("step by step, sorted", dict(delivery="sorted", windowed=False)),
        ]
        for name, kw in paths:
            for threads in (1, 2):
                r = phase_workload(threads, **kw)
                states[(name, threads)] = r["state"]
                print(
                    f"| {name} | {threads} | {r['build']:.2f} | {r['run']:.2f} | {r['cpu']:.2f} | "
                    f"{r['per_cycle']:.3f} | {r['eps'] / 1e6:.0f} | {r['mem_mb']:.0f} |"
                )
        ref = states[(paths[1][0], 1)]
        same = all(v.tobytes() == ref.tobytes() for v in states.values())
        print(f"resonator states bitwise equal on every path: {same}")


if __name__ == "__main__":
    main()
