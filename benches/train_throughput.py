"""PPO training throughput (env + mapper + policy + updates) by mapper and
number of vectorised envs, and the protocols' cost extrapolated from it.

Each row is one real `spikemap.rl.train` run in a temporary folder (one
torch thread, one rayon thread: a sweep's settings), reporting wall and CPU
(this process) seconds and steps per second of both. CPU time is the steadier
figure on a shared machine; a sweep runs one run per core, so a machine with
C cores does C runs' CPU-seconds per second.

    .venv/bin/python benches/train_throughput.py                     # the table
    .venv/bin/python benches/train_throughput.py --json out.json     # + raw rows
    .venv/bin/python benches/train_throughput.py --cost out.json     # cost table from rows

Race-car rows need ../shared/data/tracks (else the procedural track is used);
mapped race-car rows are estimated (see `estimated_row`).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("RAYON_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

from spikemap.rl import TrainConfig, train  # noqa: E402

TRACKS = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "tracks"


def measure(env: str, target, mapper: str, n_envs: int, steps: int) -> dict:
    with tempfile.TemporaryDirectory() as out:
        kw = dict(level=target) if env == "mars" else dict(
            track=target, tracks_dir=str(TRACKS) if target != "procedural" else None)
        s = train(TrainConfig(env=env, mapper=mapper, n_envs=n_envs, steps=steps, out=out,
                              progress_bar=False, **kw))
    return {
        "env": env, "target": target, "mapper": mapper, "n_envs": n_envs,
        "steps": s["timesteps"], "wall_s": s["train_seconds"], "cpu_s": s["train_cpu_seconds"],
        "ogm_latency_ms": (None if s["ogm_mean_latency_s"] is None
                           else s["ogm_mean_latency_s"] * 1e3),
    }


def env_step_cpu_s(env: str, target, mapper: str, steps: int = 30) -> float:
    """CPU seconds per env step (env + mapper, constant action, no policy)."""
    import time

    from spikemap.rl import make_env

    kw = dict(level=target) if env == "mars" else dict(
        track=target, tracks_dir=str(TRACKS) if target != "procedural" else None)
    e = make_env(TrainConfig(env=env, mapper=mapper, **kw))
    e.reset(seed=0)
    start = time.process_time()
    for _ in range(steps):
        _, _, terminated, truncated, _ = e.step([0.0, 0.3] if env == "racecar" else 0)
        if terminated or truncated:
            e.reset()
    return (time.process_time() - start) / steps


def estimated_row(base: dict, mapper: str, steps: int = 30) -> dict:
    """A PPO row for ``mapper`` from a measured mapper-free PPO row: its CPU
    per step plus the mapper's extra CPU per env step (a mapped race-car
    PPO run of even one rollout takes many minutes)."""
    extra = (env_step_cpu_s(base["env"], base["target"], mapper, steps)
             - env_step_cpu_s(base["env"], base["target"], "none", steps))
    cpu = base["cpu_s"] + max(extra, 0.0) * base["steps"]
    return {**base, "mapper": mapper, "cpu_s": cpu, "wall_s": float("nan"),
            "ogm_latency_ms": None, "estimated": True}


def print_rows(rows: list[dict]) -> None:
    print("| env | level/track | mapper | n_envs | steps | wall s | CPU s | steps/s (wall) "
          "| steps/s (CPU) | OGM latency ms |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        lat = "-" if r["ogm_latency_ms"] is None else f"{r['ogm_latency_ms']:.3f}"
        mapper = r["mapper"] + (" (estimated)" if r.get("estimated") else "")
        print(f"| {r['env']} | {r['target']} | {mapper} | {r['n_envs']} | {r['steps']} | "
              f"{r['wall_s']:.1f} | {r['cpu_s']:.1f} | {r['steps'] / r['wall_s']:.0f} | "
              f"{r['steps'] / r['cpu_s']:.0f} | {lat} |")


def rate(rows: list[dict], env: str, mapper: str, target=None) -> float:
    """CPU steps per second at n_envs = 1 (the target's row, else any)."""
    cand = [r for r in rows if r["env"] == env and r["mapper"] == mapper and r["n_envs"] == 1]
    exact = [r for r in cand if r["target"] == target]
    pick = exact or cand
    if not pick:
        return float("nan")
    return sum(r["steps"] for r in pick) / sum(r["cpu_s"] for r in pick)


def print_cost(rows: list[dict], cores: int, machines: tuple[int, ...]) -> None:
    """Training CPU-hours of the protocols from the measured rates:
    hours = sum over runs of steps / rate(mapper, level); wall on K machines
    of C cores = hours / (K * C) (one run per core; evaluation excluded)."""
    mars = {m: {lv: rate(rows, "mars", m, lv) for lv in (1, 5, 10)}
            for m in ("none", "vsa", "bhm", "spiking")}
    car = {m: rate(rows, "racecar", m) for m in ("none", "vsa", "bhm", "spiking")}
    protocols = {
        "MarsExplorer, 3 levels x 9 configs x {none, vsa, bhm} x 100k":
            sum(9 * 100_000 / mars[m][lv] for m in ("none", "vsa", "bhm") for lv in (1, 5, 10)),
        "MarsExplorer spiking, level 1 x 9 configs x 100k": 9 * 100_000 / mars["spiking"][1],
        "race car, 3 tracks x 9 configs x {none, vsa, bhm} x 300k":
            sum(3 * 9 * 300_000 / car[m] for m in ("none", "vsa", "bhm")),
        "race car multi-map, 9 configs x {none, vsa, bhm} x 3 x 300k":
            sum(9 * 900_000 / car[m] for m in ("none", "vsa", "bhm")),
        "race car reduced (protocols/racecar_reduced.toml)":
            sum(3 * 100_000 / car[m] + 3 * 90_000 / car[m] for m in ("none", "vsa", "bhm")),
    }
    head = " | ".join(f"wall, {k} machine{'s' if k > 1 else ''}" for k in machines)
    print(f"| protocol | CPU hours | {head} |")
    print("|---|---|" + "---|" * len(machines))
    for name, seconds in protocols.items():
        walls = " | ".join(_hours(seconds / (k * cores)) for k in machines)
        print(f"| {name} | {seconds / 3600:.1f} | {walls} |")


def _hours(s: float) -> str:
    return f"{s / 3600:.1f} h" if s >= 3600 else f"{s / 60:.0f} min"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=4096, help="MarsExplorer steps per row")
    p.add_argument("--racecar-steps", type=int, default=2048, help="race-car steps per row")
    p.add_argument("--n-envs", default="1,4,8")
    p.add_argument("--mappers", default="none,vsa,bhm,spiking")
    p.add_argument("--racecar-mappers", default="bhm,vsa",
                   help="mapped race-car rows, estimated from the mapper-free PPO row")
    p.add_argument("--append", default=None,
                   help="race-car rows only, added to the rows of this --json file")
    p.add_argument("--levels", default="1,10", help="levels at n_envs = 1 (level 1 gets every N)")
    p.add_argument("--json", default=None, help="write the rows here")
    p.add_argument("--cost", default=None, help="print the cost table from a --json file")
    p.add_argument("--cores", type=int, default=2)
    args = p.parse_args(argv)
    if args.cost:
        print_cost(json.loads(Path(args.cost).read_text()), args.cores, (1, 4, 16))
        return 0
    rows = json.loads(Path(args.append).read_text()) if args.append else []
    for mapper in [] if args.append else args.mappers.split(","):
        for n in (int(v) for v in args.n_envs.split(",")):
            rows.append(measure("mars", 1, mapper, n, args.steps))
            print(rows[-1], file=sys.stderr, flush=True)
        for level in (int(v) for v in args.levels.split(",")):
            if level != 1:
                rows.append(measure("mars", level, mapper, 1, args.steps))
                print(rows[-1], file=sys.stderr, flush=True)
    track = "austria" if (TRACKS / "austria.yaml").exists() else "procedural"
    base = measure("racecar", track, "none", 1, args.racecar_steps)
    rows.append(base)
    for mapper in filter(None, args.racecar_mappers.split(",")):
        if mapper != "none":
            rows.append(estimated_row(base, mapper))
        print(rows[-1], file=sys.stderr, flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    print_rows(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
