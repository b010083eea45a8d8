"""Runnable examples, one function per example, listed in :data:`EXAMPLES`.

``python -m spikemap.examples --out out/examples`` runs them all (this is
``make examples``); ``--list`` names them, positional names pick some. Add
an example by decorating a function ``f(out_dir: Path) -> dict`` with
:func:`example`; it returns a small summary (files written, counts) that
the command prints and the tests check.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Callable, Dict, List, Optional

import numpy as np

ExampleFn = Callable[[Path], Dict[str, object]]
EXAMPLES: Dict[str, ExampleFn] = {}


def example(name: str) -> Callable[[ExampleFn], ExampleFn]:
    """Registers ``fn`` as example ``name``."""

    def register(fn: ExampleFn) -> ExampleFn:
        if name in EXAMPLES:
            raise ValueError(f"example {name!r} is already registered")
        EXAMPLES[name] = fn
        return fn

    return register


# Parameters of the phase raster example (the test reads them too).
PHASE_RASTER = dict(dt_ms=0.1, period_ms=100.0, cycles=6, dim=8, seed=3, bundle_phases=(0.10, 0.20, 0.25))


@example("phase_raster")
def phase_raster(out_dir: Path) -> Dict[str, object]:
    """Spike raster of phase-coded VSA operations.

    Top: two random phasor vectors A and B (``dim`` periodic sources each)
    and their binding A (*) B computed by phase-sum neurons (one spike per
    cycle at phase a + b). Bottom: three inputs at phases 0.10, 0.20, 0.25
    (one cycle only) bundled by an undamped resonator, which then fires
    every cycle at the phase of their complex sum (0.184) with payload
    |sum|. Cycle boundaries are dashed. Writes ``phase_raster.png``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from spikemap.snn import Network, phase_to_position, raster

    p = PHASE_RASTER
    P = int(round(p["period_ms"] / p["dt_ms"]))
    dim, cycles = int(p["dim"]), int(p["cycles"])
    rng = np.random.default_rng(int(p["seed"]))
    a_ph, b_ph = rng.random(dim), rng.random(dim)

    net = Network(dt_ms=p["dt_ms"])
    a = net.add_periodic("A", a_ph, period_ms=p["period_ms"])
    b = net.add_periodic("B", b_ph, period_ms=p["period_ms"])
    bind = net.add_phase_sum("A*B", dim, period_ms=p["period_ms"])
    # A whole-cycle delay: each input arrives at its own phase.
    net.connect_one_to_one(a, bind, "a", weights=1.0, delays=P)
    net.connect_one_to_one(b, bind, "b", weights=1.0, delays=P)
    items = net.add_periodic("items", list(p["bundle_phases"]), period_ms=p["period_ms"], stop_ms=p["period_ms"])
    bundle = net.add_resonator("bundle", 1, freq_hz=1000.0 / p["period_ms"], v_th=0.5)
    net.connect_dense(items, bundle, "re", weights=1.0, delays=P)
    recs = {name: net.record_spikes(pop) for name, pop in
            [("A", a), ("B", b), ("A*B", bind), ("items", items), ("bundle", bundle)]}
    net.run(cycles * P)
    spikes = {name: net.spikes(r) for name, r in recs.items()}

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(10, 7), sharex=True,
                                      gridspec_kw=dict(height_ratios=[3, 1]))
    t_max = cycles * p["period_ms"]
    offset = 0
    for name, label, color in (("A", "A: phasor vector (periodic sources)", "tab:blue"),
                               ("B", "B: phasor vector (periodic sources)", "tab:orange"),
                               ("A*B", "A (*) B: binding (phase-sum neurons)", "tab:green")):
        ids, steps, _ = spikes[name]
        raster(top, ids, steps, p["dt_ms"], offset=offset, cycle_ms=p["period_ms"], t_max_ms=t_max,
               label=label, color=color, s=40)
        offset += dim
    top.set_yticks([dim * (g + 0.5) - 0.5 for g in range(3)], ["A", "B", "A (*) B"])
    top.set_ylabel(f"vector ({dim} components each)")
    top.set_title("binding: phase-sum neurons fire at phase(A) + phase(B)")
    top.set_ylim(-1, 3 * dim + 3)  # room for the legend
    top.legend(loc="upper right", fontsize=8, ncol=3)
    ids, steps, _ = spikes["items"]
    raster(bottom, ids, steps, p["dt_ms"], cycle_ms=p["period_ms"], t_max_ms=t_max, label="inputs (one cycle)",
           color="tab:purple", s=60)
    ids, steps, payloads = spikes["bundle"]
    raster(bottom, ids, steps, p["dt_ms"], offset=3, label="bundle (undamped resonator)", color="tab:red", s=90)
    bottom.set_yticks([0, 1, 2, 3], ["input 0.10", "input 0.20", "input 0.25", "bundle"])
    bottom.set_ylabel("")
    bottom.set_title("bundling: a resonator fires at the phase of the complex sum (0.184)")
    bottom.set_ylim(-0.5, 5.0)
    bottom.legend(loc="upper right", fontsize=8, ncol=2)
    bottom.set_xlim(0, t_max)
    fig.tight_layout()
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "phase_raster.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)

    want_bind = (phase_to_position(a_ph, P) + phase_to_position(b_ph, P)) % P
    ids, steps, _ = spikes["A*B"]
    return {
        "png": str(path),
        "counts": {name: int(len(s[0])) for name, s in spikes.items()},
        "bind_exact": bool(np.all(steps % P == want_bind[ids])),
        "bundle_phase": [float((s % P) / P) for s in spikes["bundle"][1]],
        "bundle_payload": [float(x) for x in payloads],
    }


def main(argv: Optional[List[str]] = None) -> int:
    from spikemap.runfiles import output_dir
    ap = argparse.ArgumentParser(prog="python -m spikemap.examples", description="Run spikemap's examples.")
    ap.add_argument("names", nargs="*", help="examples to run (default: all)")
    ap.add_argument("--out", type=output_dir, default=Path("out/examples"), help="output folder")
    ap.add_argument("--list", action="store_true", help="list the examples and exit")
    args = ap.parse_args(argv)
    if args.list:
        for name, fn in EXAMPLES.items():
            print(f"{name}: {(fn.__doc__ or '').strip().splitlines()[0]}")
        return 0
    unknown = [n for n in args.names if n not in EXAMPLES]
    if unknown:
        ap.error(f"unknown example(s) {unknown}; known: {sorted(EXAMPLES)}")
    for name in args.names or list(EXAMPLES):
        summary = EXAMPLES[name](args.out)
        print(f"{name}: {json.dumps(summary)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
