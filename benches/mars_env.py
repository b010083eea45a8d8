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
import statistics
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


def ppo_table(steps: int, repeats: int) -> None:
    """PPO with plain observations against the exact mapper, in pairs.

    A first run of each (not counted) warms torch and the caches. The pairs
    then alternate their order (none, vsa; vsa, none; ...) so that a drift
    of the machine's speed over the runs hits both sides alike. Printed:
    each run, the ratio of the summed times, the median of the pairs'
    ratios, and the mapper's own share of each vsa run's wall time (the
    wrapper's summed update + grid latency over the run's wall time), with
    the ratio it implies, ``1 / (1 - share)``. PPO's own work per step
    does not depend on what the observation holds, so the share is the
    overhead measured inside one run, not across two runs minutes apart;
    it leaves out the wrapper's Python around the mapper (about 0.02 ms a
    step), so it is a lower bound.
    """
    print()
    print("| PPO, level 1 | pair | steps | wall s | CPU s | steps/s (wall) | mean OGM ms | mapper share of wall |")
    print("|---|---|---|---|---|---|---|---|")
    totals = {"none": [0.0, 0.0], "vsa": [0.0, 0.0]}
    pair_ratios: list[float] = []
    shares: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        for mapper in ("none", "vsa"):
            ppo_run(mapper, steps, os.path.join(tmp, f"warm-{mapper}"))
        for rep in range(repeats):
            order = ("none", "vsa") if rep % 2 == 0 else ("vsa", "none")
            cpu = {}
            for mapper in order:
                s = ppo_run(mapper, steps, os.path.join(tmp, f"{mapper}{rep}"))
                totals[mapper][0] += s["train_seconds"]
                totals[mapper][1] += s["train_cpu_seconds"]
                cpu[mapper] = s["train_cpu_seconds"]
                lat = s["ogm_mean_latency_s"]
                share = lat * s["ogm_updates"] / s["train_seconds"] if lat else None
                if share is not None:
                    shares.append(share)
                print(f"| --mapper {mapper} | {rep} | {s['timesteps']} | "
                      f"{s['train_seconds']:.1f} | {s['train_cpu_seconds']:.1f} | "
                      f"{s['timesteps'] / s['train_seconds']:.0f} | "
                      + (f"{lat * 1e3:.3f} | {share:.3f}" if share is not None else "- | -") + " |")
            pair_ratios.append(cpu["vsa"] / cpu["none"])
    share = statistics.median(shares)
    print(f"\nratio vsa / none over {repeats} pairs: wall {totals['vsa'][0] / totals['none'][0]:.3f}, "
          f"CPU {totals['vsa'][1] / totals['none'][1]:.3f}; median pair (CPU) "
          f"{statistics.median(pair_ratios):.3f} ({min(pair_ratios):.3f}-{max(pair_ratios):.3f})")
    print(f"mapper share of the vsa runs' wall time: median {share:.4f} "
          f"({min(shares):.4f}-{max(shares):.4f}), implying {1 / (1 - share):.3f}x")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=5000, help="env steps per wrapped row")
    p.add_argument("--raw-steps", type=int, default=100_000, help="env steps per raw row")
    p.add_argument("--ppo-steps", type=int, default=0, help="PPO steps per run (0: skip)")
    p.add_argument("--ppo-repeats", type=int, default=2, help="PPO run pairs (orders alternate)")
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
        ppo_table(args.ppo_steps, args.ppo_repeats)
    return 0


if __name__ == "__main__":
    sys.exit(main())
