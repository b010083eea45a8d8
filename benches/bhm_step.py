"""BHM step on the race-car workload (100 x 100 cells, 22 680 points):
``reset(); update_scan(...); grid()`` at the defaults (gamma 6 on 1 m hinges)
and at the paper's race-car ``length_scale=6``; median wall ms and CPU ms per
step (``time.process_time``, the steadier figure on a loaded machine). Then,
as a race-car training run maps them, scans recorded from the race-car env
(the procedural track and, with ``--tracks-dir``, austria), each
``update_scan`` + ``grid`` on one map that keeps being updated, at the
paper's ``length_scale=6``.

Usage: ``RAYON_NUM_THREADS=1 .venv/bin/python benches/bhm_step.py [--seconds S]
[--tracks-dir ../shared/data/tracks]``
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
    p.add_argument("--tracks-dir", default=None, help="race tracks folder (adds austria)")
    p.add_argument("--scans", type=int, default=200, help="env scans recorded per track")
    args = p.parse_args()
    print(f"RAYON_NUM_THREADS={os.environ.get('RAYON_NUM_THREADS', 'unset')}")
    print("| workload | median wall ms | CPU ms per step | steps | load |")
    print("|---|---|---|---|---|")
    w = spikemap.workload("race_car")
    scan = (w["ranges"], w["angles"], w["max_range"], w["interpolation"], w["pose"])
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


    from spikemap.envs.racecar import RACECAR_MAPPER_SETTINGS, RaceCarEnv

    tracks = ["procedural"] + (["austria"] if args.tracks_dir else [])
    for track in tracks:
        env = RaceCarEnv(track, tracks_dir=args.tracks_dir)
        env.reset(seed=0)
        env.action_space.seed(0)
        scans = []
        for _ in range(args.scans):
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            s = env.lidar_scan()
            scans.append((s.ranges, s.angles, s.max_range, env.lidar_interpolation, s.pose))
            if terminated or truncated:
                env.reset()
        bhm = spikemap.Bhm(env.world_bounds, env.map_resolution, **RACECAR_MAPPER_SETTINGS["bhm"])
        times = []
        c0 = time.process_time()
        for scan in scans:
            t0 = time.perf_counter()
            bhm.update_scan(*scan)
            bhm.grid()
            times.append(time.perf_counter() - t0)
        cpu = (time.process_time() - c0) / len(times)
        print(f"| BHM race-car env ({track}), paper settings | {1e3 * np.median(times):.2f} | "
              f"{1e3 * cpu:.2f} | {len(times)} | {os.getloadavg()[0]:.1f} |")


if __name__ == "__main__":
    main()
