"""Race-car env throughput: steps per second with a fresh 1080-beam scan
every step, on one core, without a mapper.

Rows:

* ``core``: ``RaceCarSim.run`` (the Rust loop: dynamics, collision check,
  1080-beam cast with noise, reward; resets included), constant commands
  (steering 0.05, motor 0.3, so the car drives and hits walls now and then);
* ``gym``: ``RaceCarEnv.step`` from Python with the same action, including
  building the observation dict (numpy arrays) and the info dict.

Both CPU time (``time.process_time``; the figure to read on a shared,
loaded machine) and wall time are shown.

Usage: ``.venv/bin/python benches/racecar_env.py [--steps N]``
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

from spikemap._core import RaceCarSim
from spikemap.envs.racecar import RaceCarEnv

TRACKS = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "tracks"


def timed(fn) -> tuple[float, float]:
    c0, w0 = time.process_time(), time.perf_counter()
    fn()
    return time.process_time() - c0, time.perf_counter() - w0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    args = ap.parse_args()
    n = args.steps
    tracks: list[tuple[str, str | None]] = [("procedural-0", None)]
    for name in ("austria", "berlin", "treitlstrasse"):
        if (TRACKS / f"{name}.yaml").is_file():
            tracks.append((name, str(TRACKS / f"{name}.yaml")))
    print(f"{n} steps per row; RAYON_NUM_THREADS={os.environ.get('RAYON_NUM_THREADS', 'unset')}")
    print(f"{'track':<15} {'path':<5} {'steps/s (CPU)':>14} {'steps/s (wall)':>15} {'episodes':>9}")
    for label, path in tracks:
        sim = RaceCarSim(path)
        ended = [0]

        def core() -> None:
            ended[0] = sim.run(n, 0.05, 0.3)

        cpu, wall = timed(core)
        print(f"{label:<15} {'core':<5} {n / cpu:>14,.0f} {n / wall:>15,.0f} {ended[0]:>9}")
        env = RaceCarEnv(path) if path else RaceCarEnv()
        env.reset(seed=0)
        action = np.array([0.05, 0.3], np.float32)
        episodes = [0]

        def gym_loop() -> None:
            for _ in range(n):
                _, _, term, trunc, _ = env.step(action)
                if term or trunc:
                    episodes[0] += 1
                    env.reset()

        cpu, wall = timed(gym_loop)
        print(f"{label:<15} {'gym':<5} {n / cpu:>14,.0f} {n / wall:>15,.0f} {episodes[0]:>9}")


if __name__ == "__main__":
    main()
