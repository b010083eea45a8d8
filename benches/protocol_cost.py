"""What the protocols cost, from the runs that were made: training CPU
seconds per step measured by every finished run of the sweeps run on this
machine (``results/mars_full``, ``results/racecar_reduced``; ``result.json``:
``train.train_cpu_seconds / train.timesteps``) and by the checkpoints of
their unfinished runs (``progress.json``), summed over each protocol's runs
(the full race-car protocol at the reduced one's rates).

Rates are pooled per (env, MarsExplorer level, mapper): the median over the
runs of that kind (race-car tracks pooled, multi-map stages included).
A protocol's CPU hours are the sum over its training runs of ``steps per
run x CPU seconds per step`` (a multi-map run trains ``steps`` on each of
its tracks; PPO rounds every stage up to whole rollouts); evaluation is
left out. Wall time on K machines of 2 cores is ``CPU hours / (2 K)``: one
run per core, as a sweep runs by default and as the rates were measured.

Usage: ``.venv/bin/python benches/protocol_cost.py [--results results]
[--sweeps mars_full racecar_reduced] [--tracks-dir ../shared/data/tracks]
[--machines 1 4 16]``
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
from collections import defaultdict
from pathlib import Path
from typing import Optional

from spikemap.checkpoints import PROGRESS_FILE
from spikemap.experiments.protocol import RunSpec, load_protocol

ROOT = Path(__file__).resolve().parent.parent


def kind(spec: RunSpec) -> tuple[str, Optional[int], str]:
    """The pool a run's rate goes to: env, MarsExplorer level, mapper."""
    return spec.env, spec.level if spec.env == "mars" else None, spec.mapper


def stages(spec: RunSpec) -> int:
    return len(spec.track.split(",")) if spec.env == "racecar" and spec.track else 1


def stage_steps(spec: RunSpec) -> int:
    """Steps PPO trains per stage: whole rollouts of ``n_steps x n_envs``."""
    batch = (spec.n_steps or 2048 // spec.n_envs) * spec.n_envs
    return math.ceil(spec.steps / batch) * batch


def measured_rates(sweeps: list[Path], protocols: list) -> dict[tuple, dict[str, list[float]]]:
    """CPU seconds per step of every finished run of ``sweeps``, and of every
    checkpoint there, by :func:`kind`."""
    rates: dict[tuple, dict[str, list[float]]] = defaultdict(lambda: {"runs": [], "partial": []})
    results = [path for sweep in sweeps for path in sorted(sweep.rglob("result.json"))]
    progress = [path for sweep in sweeps for path in sorted(sweep.rglob(PROGRESS_FILE))]
    for path in results:
        r = json.loads(path.read_text())
        train = r.get("train")
        if not train or not train.get("train_cpu_seconds") or not r.get("spec"):
            continue
        spec = RunSpec.from_dict(r["spec"])
        rates[kind(spec)]["runs"].append(train["train_cpu_seconds"] / train["timesteps"])
    by_path = {spec.path: spec for p in protocols for spec in p.runs()}
    for path in progress:
        folder = path.parent
        # <sweep>/.checkpoints/<experiment>/<run>
        run = f"{folder.parent.name}/{folder.name}"
        done = json.loads(path.read_text())
        if run in by_path and done.get("timesteps"):
            rates[kind(by_path[run])]["partial"].append(done["cpu_seconds"] / done["timesteps"])
    return rates


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", type=Path, default=ROOT / "results")
    ap.add_argument("--sweeps", nargs="+", default=["mars_full", "racecar_reduced"],
                    help="sweep folders under --results whose runs give the rates")
    ap.add_argument("--tracks-dir", default=str(ROOT.parent / "shared" / "data" / "tracks"))
    ap.add_argument("--machines", type=int, nargs="+", default=[1, 4, 16])
    args = ap.parse_args()
    names = ["mars_full", "racecar_reduced", "racecar_full"]
    protocols = [load_protocol(ROOT / "protocols" / f"{n}.toml", tracks_dir=args.tracks_dir)
                 for n in names]
    rates = measured_rates([args.results / s for s in args.sweeps], protocols)

    print("Rates (training CPU ms per step; median over finished runs, else checkpoints):\n")
    print("| env | level | mapper | finished runs | checkpoints | CPU ms / step |")
    print("|---|---|---|---|---|---|")
    rate: dict[tuple, float] = {}
    for key in sorted(rates, key=lambda k: (k[0], k[1] or 0, k[2])):
        got = rates[key]
        pool = got["runs"] or got["partial"]
        rate[key] = statistics.median(pool)
        env, level, mapper = key
        print(f"| {env} | {level if level is not None else 'all tracks'} | {mapper} | "
              f"{len(got['runs'])} | {len(got['partial'])} | {1e3 * rate[key]:.2f} |")

    machines = args.machines
    print("\nProtocol training cost (CPU hours; wall on K machines of 2 cores):\n")
    print("| protocol | experiment | mapper | runs | CPU hours | "
          + " | ".join(f"wall, {k} machine{'s' * (k > 1)}" for k in machines) + " |")
    print("|---|---|---|---|---|" + "---|" * len(machines))
    for name, protocol in zip(names, protocols):
        skipped = protocol.skipped()
        if skipped:
            print(f"| {name} | {', '.join(skipped)} | skipped: tracks not found | | | "
                  + " | " * len(machines))
        parts: dict[tuple[str, str], list[float]] = defaultdict(list)
        missing: set[tuple] = set()
        for spec in protocol.runs():
            if spec.kind != "train":
                continue
            key = kind(spec)
            if key not in rate:
                missing.add(key)
                continue
            parts[(spec.experiment, spec.mapper)].append(stages(spec) * stage_steps(spec) * rate[key])
        for (experiment, mapper), seconds in sorted(parts.items()):
            hours = sum(seconds) / 3600
            walls = " | ".join(wall(hours / (2 * k)) for k in machines)
            print(f"| {name} | {experiment} | {mapper} | {len(seconds)} | {hours:.1f} | {walls} |")
        if parts:
            hours = sum(sum(v) for v in parts.values()) / 3600
            walls = " | ".join(f"**{wall(hours / (2 * k))}**" for k in machines)
            runs = sum(len(v) for v in parts.values())
            print(f"| {name} | all | all | {runs} | **{hours:.1f}** | {walls} |")
        for key in sorted(missing, key=str):
            print(f"| {name} | | {key[2]} (level {key[1]}) | no measured rate | | "
                  + " | " * len(machines))


def wall(hours: float) -> str:
    if hours >= 1:
        return f"{hours:.1f} h"
    return f"{60 * hours:.0f} min" if hours >= 1 / 60 else "< 1 min"


if __name__ == "__main__":
    main()
