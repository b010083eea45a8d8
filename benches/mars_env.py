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


def ppo_seconds(mapper: str, steps: int, out: str) -> tuple[float, float]:
    from spikemap.rl import TrainConfig, train

    s = train(
        TrainConfig(mapper=mapper, steps=steps, out=out, progress_bar=False, level=1)
    )
    return s["train_seconds"], s["timesteps"] / s["train_seconds"]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=5000, help="env steps per wrapped row")
    p.add_argument("--raw-steps", type=int, default=100_000, help="env steps per raw row")
    p.add_argument("--ppo-steps", type=int, default=0, help="PPO steps per run (0: skip)")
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
                env = OccupancyGridObservation(MarsExplorerEnv(level=level), name)
            except Exception as exc:  # a mapper missing from this build
                print(f"| env + {name} | {level} | n/a ({exc}) | - |")
                continue
            rate, lat = valid_random_walk(env, args.steps)
            print(f"| env + {name} (paper settings) | {level} | {rate:,.0f} | {lat * 1e3:.3f} |")
    if args.ppo_steps:
        print()
        print("| PPO, level 1 | steps | seconds | steps/s |")
        print("|---|---|---|---|")
        with tempfile.TemporaryDirectory() as tmp:
            base = None
            for mapper in ("none", "vsa"):
                secs, rate = ppo_seconds(mapper, args.ppo_steps, os.path.join(tmp, mapper))
                base = base or secs
                print(f"| --mapper {mapper} | {args.ppo_steps} | {secs:.1f} | {rate:.0f} |")
            print(f"\nratio vsa / none: {secs / base:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
