"""BHM step on the race-car workload (100 x 100 cells, 22 680 points):
``reset(); update_scan(...); grid()`` at the defaults (gamma 6 on 1 m hinges)
and at the paper's race-car ``length_scale=6``; median wall ms and CPU ms per
step (``time.process_time``, the steadier figure on a loaded machine).

Usage: ``RAYON_NUM_THREADS=1 .venv/bin/python benches/bhm_step.py [--seconds S]``
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

import spikemap


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=6.0, help="time per row (at least 3 steps)")
    args = p.parse_args()
    w = spikemap.workload("race_car")
    scan = (w["ranges"], w["angles"], w["max_range"], w["interpolation"], w["pose"])
    print(f"RAYON_NUM_THREADS={os.environ.get('RAYON_NUM_THREADS', 'unset')}")
    for name, kw in [("defaults (gamma 6)", {}), ("length_scale 6", {"length_scale": 6.0})]:
        bhm = spikemap.Bhm(w["world_bounds"], w["resolution"], **kw)

        def step() -> None:
            bhm.reset()
            bhm.update_scan(*scan)
            bhm.grid()

        step()
        times = []
        c0, end = time.process_time(), time.time() + args.seconds
        while time.time() < end or len(times) < 3:
            t0 = time.perf_counter()
            step()
            times.append(time.perf_counter() - t0)
        cpu = (time.process_time() - c0) / len(times)
        print(f"| BHM {name} | {1e3 * np.median(times):.2f} | {1e3 * cpu:.2f} | {len(times)} | "
              f"{os.getloadavg()[0]:.1f} |")


if __name__ == "__main__":
    main()
