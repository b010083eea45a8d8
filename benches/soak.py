"""Soak: MarsExplorer steps with each mapper wrapped, resident memory sampled.

A leak in a mapper, the wrapper or the bindings shows as RSS growing with
the step count. RSS is read from /proc/self/statm after a warm-up (the first
10% of the steps: allocator pools, caches and the first episodes settle) and
then at 20 evenly spaced points; the table gives the warm RSS, the last one,
the largest, and the growth max/warm - 1 (the goal is below 5%).

    nice -n 19 .venv/bin/python benches/soak.py --steps 1000000
    .venv/bin/python benches/soak.py --steps 20000 --mappers vsa   # quick look
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from spikemap.envs.mars import MarsExplorerEnv
from spikemap.wrappers import OccupancyGridObservation


def rss_mib() -> float:
    """Resident set size of this process (MiB), Linux only."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def soak(mapper: str, steps: int, seed: int = 0) -> dict[str, float]:
    env = OccupancyGridObservation(MarsExplorerEnv(level=1), mapper)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    rng = np.random.default_rng(seed)
    warm_at = max(1, steps // 10)
    marks = set(np.linspace(warm_at, steps, 21, dtype=int).tolist())
    samples: list[float] = []
    start = time.perf_counter()
    episodes = 0
    for t in range(1, steps + 1):
        _, _, terminated, truncated, _ = env.step(int(rng.integers(env.action_space.n)))
        if terminated or truncated:
            env.reset()
            episodes += 1
        if t in marks:
            samples.append(rss_mib())
            # A line per sample on stderr, so a run of hours shows where it is.
            print(f"{mapper}: step {t}, RSS {samples[-1]:.1f} MiB, "
                  f"{time.perf_counter() - start:.0f} s", file=sys.stderr, flush=True)
    elapsed = time.perf_counter() - start
    warm = samples[0]
    return {
        "steps": steps,
        "episodes": episodes,
        "steps_per_s": steps / elapsed,
        "rss_warm_mib": warm,
        "rss_end_mib": samples[-1],
        "rss_max_mib": max(samples),
        "growth_pct": 100.0 * (max(samples) / warm - 1.0),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=1_000_000)
    ap.add_argument("--mappers", nargs="+", default=["vsa", "bhm", "spiking"])
    args = ap.parse_args()
    print("| mapper | steps | episodes | steps/s | RSS warm (MiB) | RSS end | RSS max | growth |")
    print("|---|---|---|---|---|---|---|---|")
    for name in args.mappers:
        r = soak(name, args.steps)
        print(
            f"| {name} | {r['steps']} | {r['episodes']} | {r['steps_per_s']:.0f} | "
            f"{r['rss_warm_mib']:.1f} | {r['rss_end_mib']:.1f} | {r['rss_max_mib']:.1f} | "
            f"{r['growth_pct']:+.2f}% |",
            flush=True,
        )


if __name__ == "__main__":
    main()
