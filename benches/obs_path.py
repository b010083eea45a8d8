"""Where a mapped observation step goes: the pieces of
``OccupancyGridObservation.step`` for MarsExplorer and the race car, each
timed on its own over the same trajectory, next to the wrapper's end to end.

Rows (median over the steps, ms):

* ``env.step``: the bare env step (no mapper);
* ``wrapper.step``: the wrapped env's step, end to end (env step included);
* ``obs path``: ``wrapper.step - env.step``, the whole observation step;
* ``lidar_scan``: the env's scan as the wrapper reads it;
* ``update_scan``: the mapper update of that scan;
* ``grid``: the grid read after the update;
* ``update + grid``: the two together (the wrapper's ``ogm_latency_s``).

The pieces' mapper is reset where the env resets, as the wrapper's is
(random MarsExplorer moves end an episode every few steps, so most of its
updates are to fresh maps). A step that ends an episode includes the reset
(and, wrapped, the mapper's reset and first update of the new episode).
MarsExplorer runs twice: with random moves, and with a random walk over
the valid moves (``valid_actions``), whose episodes run on as a trained
agent's do: the agent leaves the start corner, its rays grow longer and
its scans touch more tiles, so each step costs the mapper more (the
trajectories PPO sees).

Each row gives the median wall time and the median CPU time of this process
(``time.process_time``) per step: on a machine that other jobs load, the CPU
time is close to what the step costs on a core of its own, the wall time is
what the run waited. Set ``RAYON_NUM_THREADS=1`` to keep the mapper on one
core (as ``spikemap train`` does), so that the two measure the same work.

Usage: ``.venv/bin/python benches/obs_path.py [--steps N] [--mapper vsa]
[--track NAME --tracks-dir DIR]`` (``--track`` adds a row group for a real
track, e.g. ``austria`` from ``../shared/data/tracks``, driven from its
first start pose with the same constant command).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from typing import Any, Callable

import numpy as np

import spikemap
from spikemap.envs.mars import MarsExplorerEnv
from spikemap.envs.racecar import RACECAR_MAPPER_SETTINGS, RaceCarEnv
from spikemap.wrappers import OccupancyGridObservation


def median_ms(samples: list[float]) -> float:
    return 1e3 * statistics.median(samples)


def timed(fn: Callable[[], Any]) -> tuple[Any, tuple[float, float]]:
    """``fn()`` and its (wall, CPU) seconds."""
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, (time.perf_counter() - t0, time.process_time() - c0)


def step(env: Any, action: Any) -> bool:
    """One step, resetting at episode end (the reset is not timed apart);
    whether it reset."""
    _, _, terminated, truncated, _ = env.step(action)
    if terminated or truncated:
        env.reset()
        return True
    return False


def valid_move(i: int, env: Any) -> int:
    """A random valid MarsExplorer move (drawn from a stream seeded by the
    step index, so that every replay of the trajectory makes the same)."""
    valid = env.unwrapped.valid_actions()
    return int(valid[np.random.default_rng([7, i]).integers(len(valid))]) if valid else 0


def profile(label: str, make_env: Callable[[], Any], action: Callable[[int, Any], Any],
            mapper: str, kwargs: dict[str, Any], steps: int) -> None:
    # One trajectory: the same actions for the bare and the wrapped env
    # (``action(i, env)``: step i's action, which may look at the env).
    bare = make_env()
    bare.reset(seed=0)
    t_env = []
    for i in range(steps):
        a = action(i, bare)  # not timed
        _, dt = timed(lambda: step(bare, a))
        t_env.append(dt)
    wrapped = OccupancyGridObservation(make_env(), mapper, **kwargs)
    wrapped.reset(seed=0)
    t_wrap = []
    for i in range(steps):
        a = action(i, wrapped)  # not timed
        _, dt = timed(lambda: step(wrapped, a))
        t_wrap.append(dt)
    # The pieces, on a fresh mapper over the same trajectory.
    env = make_env()
    env.reset(seed=0)
    base = env.unwrapped
    m = OccupancyGridObservation(make_env(), mapper, **kwargs).mapper
    m.reset()
    t_scan, t_upd, t_grid = [], [], []
    for i in range(steps):
        if step(env, action(i, env)):
            m.reset()  # as the wrapper does, so that the pieces map the same scans
        scan, dt = timed(base.lidar_scan)
        t_scan.append(dt)
        _, dt = timed(lambda: m.update_scan(scan.ranges, scan.angles, scan.max_range,
                                            int(base.lidar_interpolation), scan.pose))
        t_upd.append(dt)
        _, dt = timed(m.grid)
        t_grid.append(dt)
    both = [(a[0] + b[0], a[1] + b[1]) for a, b in zip(t_upd, t_grid)]
    env_ms = [median_ms([t[i] for t in t_env]) for i in (0, 1)]
    wrap_ms = [median_ms([t[i] for t in t_wrap]) for i in (0, 1)]
    pieces = [("lidar_scan", t_scan), ("update_scan", t_upd), ("grid", t_grid),
              ("update + grid", both)]
    rows = [
        ("env.step", env_ms),
        ("wrapper.step", wrap_ms),
        ("obs path (wrapper - env)", [w - e for w, e in zip(wrap_ms, env_ms)]),
    ] + [(name, [median_ms([t[i] for t in ts]) for i in (0, 1)]) for name, ts in pieces]
    for name, (wall, cpu) in rows:
        print(f"| {label} | {mapper} | {name} | {wall:.4f} | {cpu:.4f} |")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--mapper", default="vsa")
    p.add_argument("--track", default=None, help="also profile this real track")
    p.add_argument("--tracks-dir", default=None, help="folder of the track's YAML + PNG")
    args = p.parse_args()
    print(f"spikemap {spikemap.__version__}, {os.cpu_count()} CPUs, "
          f"RAYON_NUM_THREADS={os.environ.get('RAYON_NUM_THREADS', 'unset')}, "
          f"load {os.getloadavg()[0]:.2f}, {args.steps} steps")
    print()
    print("| env | mapper | piece | median wall ms | median CPU ms |")
    print("|---|---|---|---|---|")
    moves = np.random.default_rng(0).integers(0, 4, size=args.steps)
    profile("MarsExplorer level 1", lambda: MarsExplorerEnv(level=1),
            lambda i, env: int(moves[i]), args.mapper, {}, args.steps)
    profile("MarsExplorer level 1, valid walk", lambda: MarsExplorerEnv(level=1), valid_move,
            args.mapper, {}, args.steps)
    drive = np.array([0.05, 0.3], np.float32)
    race_kwargs = dict(RACECAR_MAPPER_SETTINGS.get(args.mapper, {}))
    profile("race car (procedural)", lambda: RaceCarEnv(), lambda i, env: drive, args.mapper,
            race_kwargs, args.steps)
    if args.track is not None:
        profile(f"race car ({args.track})",
                lambda: RaceCarEnv(args.track, tracks_dir=args.tracks_dir),
                lambda i, env: drive, args.mapper, race_kwargs, args.steps)
    return 0


if __name__ == "__main__":
    sys.exit(main())
