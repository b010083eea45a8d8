"""MarsExplorer throughput: raw env, env + mapper, and PPO with/without a mapper.

Prints a Markdown table. Env rows drive a random walk over valid moves (so
episodes run to truncation, and the mapper sees long episodes) and reset on
episode end; they report env steps per second and, for wrapped envs, the mean
mapper latency (update + grid) per step.

    .venv/bin/python benches/mars_env.py                      # env rows
    .venv/bin/python benches/mars_env.py --ppo-steps 10000    # + PPO none vs vsa
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import numpy as np

import spikemap
from spikemap.envs.mars import MarsExplorerEnv
from spikemap.wrappers import OccupancyGridObservation

MOVES = [(1, 0), (-1, 0), (0, 1), (0, -1)]


def valid_random_walk(env, steps: int, seed: int = 0) -> tuple[float, float]:
    """Steps per second and mean OGM latency (s, or nan) over `steps` steps."""
    rng = np.random.default_rng(seed)
    base = env.unwrapped
    n = base.size
    env.reset(seed=seed)
    blocked = base.obstacles().tolist()
    latency, updates = 0.0, 0
    start = time.perf_counter()
    for _ in range(steps):
        ix, iy = base.agent_cell()
        ok = [
            a
            for a, (dx, dy) in enumerate(MOVES)
            if 0 <= ix + dx < n and 0 <= iy + dy < n and not blocked[ix + dx][iy + dy]
        ]
        action = ok[int(rng.integers(len(ok)))] if ok else 0
        _, _, terminated, truncated, info = env.step(action)
        if "ogm_latency_s" in info:
            latency += info["ogm_latency_s"]
            updates += 1
        if terminated or truncated:
            env.reset()
            blocked = base.obstacles().tolist()
    wall = time.perf_counter() - start
    return steps / wall, (latency / updates if updates else float("nan"))


def raw_step_rate(level: int, steps: int) -> float:
    """Steps per second of the bare env with random actions (no policy work)."""
    env = MarsExplorerEnv(level=level)
    actions = np.random.default_rng(0).integers(0, 4, size=steps)
    env.reset(seed=0)
    start = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(int(a))
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def ppo_run(mapper: str, steps: int, out: str) -> dict:
    from spikemap.rl import TrainConfig, train

    return train(TrainConfig(mapper=mapper, steps=steps, out=out, progress_bar=False, level=1))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=5000, help="env steps per wrapped row")
    p.add_argument("--raw-steps", type=int, default=100_000, help="env steps per raw row")
    p.add_argument("--ppo-steps", type=int, default=0, help="PPO steps per run (0: skip)")
    p.add_argument("--ppo-repeats", type=int, default=1, help="alternating PPO run pairs")
    p.add_argument("--mappers", default="vsa,bhm", help="comma-separated mapper names")
    args = p.parse_args()

    print(f"spikemap {spikemap.__version__}, {os.cpu_count()} CPUs, Python {sys.version.split()[0]}")
    print()
    print("| workload | level | steps/s | mean OGM latency (ms) |")
    print("|---|---|---|---|")
    for level in (1, 5, 10):
        print(f"| raw env step (Python, random actions) | {level} | "
              f"{raw_step_rate(level, args.raw_steps):,.0f} | - |")
    for level in (1, 5, 10):
        rate, _ = valid_random_walk(MarsExplorerEnv(level=level), args.steps)
        print(f"| env + valid random walk, no mapper | {level} | {rate:,.0f} | - |")
    for name in [m for m in args.mappers.split(",") if m]:
        for level in (1, 5, 10):
            try:
                env = OccupancyGridObservation(MarsExplorerEnv(level=level), name, record_latency=True)
            except Exception as exc:  # a mapper missing from this build
                print(f"| env + {name} | {level} | n/a ({exc}) | - |")
                continue
            rate, lat = valid_random_walk(env, args.steps)
            print(f"| env + {name} (paper settings) | {level} | {rate:,.0f} | {lat * 1e3:.3f} |")
    if args.ppo_steps:
        # Runs alternate (none, vsa, none, vsa, ...) so that changing load on
        # a shared machine hits both alike; CPU seconds are this process's.
        print()
        print("| PPO, level 1 | run | steps | wall s | CPU s | steps/s (wall) | mean OGM ms |")
        print("|---|---|---|---|---|---|---|")
        totals = {"none": [0.0, 0.0], "vsa": [0.0, 0.0]}
        with tempfile.TemporaryDirectory() as tmp:
            for rep in range(args.ppo_repeats):
                for mapper in ("none", "vsa"):
                    s = ppo_run(mapper, args.ppo_steps, os.path.join(tmp, f"{mapper}{rep}"))
                    totals[mapper][0] += s["train_seconds"]
                    totals[mapper][1] += s["train_cpu_seconds"]
                    lat = s["ogm_mean_latency_s"]
                    print(f"| --mapper {mapper} | {rep} | {s['timesteps']} | "
                          f"{s['train_seconds']:.1f} | {s['train_cpu_seconds']:.1f} | "
                          f"{s['timesteps'] / s['train_seconds']:.0f} | "
                          + (f"{lat * 1e3:.3f}" if lat else "-") + " |")
        print(f"\nratio vsa / none: wall {totals['vsa'][0] / totals['none'][0]:.2f}, "
              f"CPU {totals['vsa'][1] / totals['none'][1]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
