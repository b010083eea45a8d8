"""Trained policies observing another mapper: the same agent on exact and spiking maps.

For each finished sweep run folder given (trained with ``--mapper vsa``, say)
it evaluates the run's policy on the run's unseen layouts through another
mapper (``spikemap.evaluation.evaluate(..., mapper=...)``), which writes
``eval-<level>-det-via-<mapper>-...json`` into the run folder; ``spikemap
report`` shows it as the ``vsa→spiking`` row and tests it against ``vsa``
paired by run.

Sweep folders keep no model files. A run without ``model.zip`` is trained
again from the spec in its ``result.json`` (same seed, one torch and one
rayon thread, as the sweep trains) in a scratch folder; the model is used
only if the retrained run reproduces the committed ``monitor.csv`` episode
for episode (rewards and lengths), else the run is skipped with a message.
A run that already has an evaluation through the mapper is skipped, so an
interrupted call resumes.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benches/transfer.py --mapper spiking \\
        results/mars_full/mars/mars-l1-vsa-*
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from spikemap.evaluation import evaluate
from spikemap.experiments.protocol import RunSpec
from spikemap.experiments.runner import RUN_THREAD_ENV
from spikemap.rl import train


def episodes(monitor: Path) -> list[tuple[str, str]]:
    """``(reward, length)`` of every episode of a monitor CSV."""
    with monitor.open() as f:
        return [(r[0], r[1]) for r in list(csv.reader(f))[2:]]


def model_for(folder: Path, spec: RunSpec, scratch: Path) -> bool:
    """Puts a model that reproduces the run into ``folder``; False if the
    retrained run differs from the committed one."""
    if (folder / "model.zip").exists():
        return True
    out = scratch / folder.name
    start = time.perf_counter()
    train(spec.train_config(out, spec.ogm_shape()))
    same = episodes(out / "monitor.csv") == episodes(folder / "monitor.csv")
    print(f"{folder.name}: retrained in {time.perf_counter() - start:.0f} s, "
          f"{'reproduces' if same else 'DIFFERS FROM'} the committed monitor.csv", flush=True)
    if same:
        shutil.copy(out / "model.zip", folder / "model.zip")
    return same


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", type=Path, help="finished sweep run folders")
    p.add_argument("--mapper", default="spiking", help="mapper the policies observe")
    args = p.parse_args(argv)
    for k, v in RUN_THREAD_ENV.items():
        os.environ.setdefault(k, v)
    scratch = Path(tempfile.mkdtemp(prefix="spikemap-transfer-"))
    try:
        for folder in args.runs:
            if list(folder.glob(f"eval-*-via-{args.mapper}-*.json")):
                print(f"{folder.name}: already evaluated through {args.mapper}", flush=True)
                continue
            spec = RunSpec.from_dict(json.loads((folder / "result.json").read_text())["spec"])
            if not model_for(folder, spec, scratch):
                continue
            start = time.perf_counter()
            r = evaluate(folder, spec.eval_episodes, spec.eval_seed, mapper=args.mapper)
            print(f"{folder.name}: through {args.mapper} {r['mean_reward']:.1f} on "
                  f"{len(r['rewards'])} {r['unit']} in {time.perf_counter() - start:.0f} s "
                  f"-> {r['file']}", flush=True)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
