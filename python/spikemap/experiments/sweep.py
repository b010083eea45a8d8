"""``spikemap sweep``: run a protocol's runs into a sweep folder, resumably.

Finished runs are skipped; runs that never finished (the sweep was killed,
the machine went down) run again; failed runs are kept with their error and
skipped unless ``retry_failed``. Runs save training checkpoints every
``checkpoint_every_s`` seconds into the folder's ``.checkpoints/`` (see
:mod:`spikemap.checkpoints`), so a run longer than the sweep's life goes on
where it stopped in the next sweep instead of starting again; ``None``
disables them. A finished run whose recorded spec differs
from the protocol's (the protocol file changed) is an error rather than a
silent mix of settings. One line is printed per finished run and an overall
progress bar shows the runs done and the estimated time left; while runs
train, a line per run reports each new checkpoint's progress (``<run>: N
of M steps, h trained``, looked up every :data:`PROGRESS_POLL_S` seconds),
and once it is trained each evaluation done (``<run>: trained (...), K of
E evaluations done``), so a run of hours is seen to move.

Example:
    >>> import tempfile
    >>> from spikemap.experiments.protocol import parse_protocol
    >>> from spikemap.experiments.sweep import plan
    >>> p = parse_protocol({"experiment": [{"name": "m", "mappers": ["none"], "gammas": [0.99],
    ...                     "lrs": [3e-4], "steps": 64, "eval": {"random_baseline": False}}]})
    >>> [(r.path, state) for r, state in plan(p, tempfile.mkdtemp())]
    [('m/mars-l1-none-g0.99-lr3.00e-04-s0', 'pending')]
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, Callable, Optional, Union

from spikemap import InvalidParameterError
from spikemap.checkpoints import CHECKPOINT_EVERY_S, check_checkpoint_every, checkpoint_progress
from spikemap.experiments.protocol import Protocol, RunSpec
from spikemap.experiments.store import RESULT, SWEEP_FILE, RunStore
from spikemap.runfiles import RunFileError, write_atomic


#: Seconds between two looks at the running runs' checkpoint progress.
PROGRESS_POLL_S = 30.0


def plan(protocol: Protocol, out: Union[str, Path]) -> list[tuple[RunSpec, str]]:
    """Each run of ``protocol`` with its state in ``out`` (``"finished"``,
    ``"failed"`` or ``"pending"``).

    Raises:
        spikemap.InvalidParameterError: when a finished run was made with
            other settings than the protocol's (a failed one is rerun with
            the protocol's settings).
        spikemap.runfiles.RunFileError: when a finished run's
            ``result.json`` does not parse or holds no run spec.
    """
    store = RunStore(out)
    states = []
    for r in protocol.runs():
        state = store.state(r.path)
        if state == "finished":
            result = store.read(r.path)
            recorded = result.get("spec") if isinstance(result, dict) else None
            if not isinstance(recorded, dict):
                raise RunFileError(
                    f"{store.path(r.path) / RESULT} holds no `spec` table of a finished run "
                    "(edited, or from another version): rerun the run by removing its run folder"
                )
            try:
                same = RunSpec.from_dict(recorded) == r
            except (KeyError, TypeError, ValueError) as exc:
                raise RunFileError(
                    f"{store.path(r.path) / RESULT}: its `spec` is not a run's ({type(exc).__name__}: {exc}): "
                    "rerun the run by removing its run folder"
                ) from None
            if not same:
                raise InvalidParameterError(
                    f"{store.path(r.path)} was made with other settings than the protocol's "
                    "(a changed protocol needs a new sweep folder)"
                )
        states.append((r, state))
    return states


def sweep(
    protocol: Protocol,
    out: Union[str, Path],
    executor: Optional[Any] = None,
    retry_failed: bool = False,
    progress: bool = True,
    log: Callable[[str], None] = print,
    checkpoint_every_s: Optional[float] = CHECKPOINT_EVERY_S,
) -> dict[str, Any]:
    """Runs the protocol's unfinished runs with ``executor`` (default: a
    :class:`~spikemap.experiments.executors.LocalExecutor`) into ``out``.

    Returns counts: ``{"runs", "finished_before", "ran", "failed",
    "skipped_failed", "skipped_experiments"}``.

    Raises:
        spikemap.experiments.store.SweepLockedError: when another sweep is
            writing ``out``.
        spikemap.InvalidParameterError: see :func:`plan`, and for a negative
            or non-finite ``checkpoint_every_s``.
    """
    from spikemap.experiments.executors import LocalExecutor

    check_checkpoint_every(checkpoint_every_s)
    store = RunStore(out)
    store.lock()
    try:
        states = plan(protocol, out)
        for name, missing in protocol.skipped().items():
            log(f"skipping experiment {name!r}: tracks not found: {', '.join(missing)} "
                f"(tracks folder: {protocol.tracks_dir or 'none; pass --tracks-dir'})")
        write_atomic(store.root / SWEEP_FILE, json.dumps({
            "protocol": protocol.name,
            "tracks_dir": protocol.tracks_dir,
            "runs": [r.path for r, _ in states],
        }, indent=2))
        todo = [r for r, s in states if s == "pending" or (s == "failed" and retry_failed)]
        counts = {
            "runs": len(states),
            "finished_before": sum(s == "finished" for _, s in states),
            "ran": 0,
            "failed": 0,
            "skipped_failed": sum(s == "failed" for _, s in states) if not retry_failed else 0,
            "skipped_experiments": sorted(protocol.skipped()),
        }
        executor = executor or LocalExecutor()
        log(f"{protocol.name}: {len(states)} runs, {counts['finished_before']} finished, "
            f"{counts['skipped_failed']} failed and kept, {len(todo)} to run on "
            f"{executor.describe()}")
        if todo:
            if checkpoint_every_s is not None:
                for r in todo:
                    done = checkpoint_progress(store.checkpoints_root() / r.path)
                    if done is not None:
                        log(f"{r.path} goes on from its checkpoint: {_describe(done)}")
            _run_all(store, executor, todo, counts, progress, log, checkpoint_every_s)
        return counts
    finally:
        store.unlock()


def _run_all(store: RunStore, executor: Any, todo: list[RunSpec], counts: dict[str, Any],
             progress: bool, log: Callable[[str], None],
             checkpoint_every_s: Optional[float]) -> None:
    from tqdm import tqdm

    start = time.perf_counter()
    with tqdm(total=len(todo), desc="sweep", unit="run", disable=not progress,
              dynamic_ncols=True) as bar:
        root = None if checkpoint_every_s is None else str(store.checkpoints_root())
        outcomes = executor.run([r.to_dict() for r in todo], checkpoint_root=root,
                                checkpoint_every_s=checkpoint_every_s,
                                poll_s=None if root is None else PROGRESS_POLL_S)
        unfinished = {r.path for r in todo}
        # The checkpointed steps each run was last reported at.
        seen = {p: _checkpointed_steps(store, p) for p in unfinished}
        k = 0
        try:
            for outcome in outcomes:
                if outcome is None:
                    for line in _new_progress(store, sorted(unfinished), seen):
                        bar.write(line) if progress else log(line)
                    continue
                k += 1
                unfinished.discard(outcome["path"])
                store.save(outcome["path"], outcome["files"])
                ok = outcome["status"] == "finished"
                if ok:
                    store.drop_checkpoint(outcome["path"])
                counts["ran"] += 1
                counts["failed"] += not ok
                line = (f"[{k}/{len(todo)}] {'done' if ok else 'FAILED'} {outcome['path']}: "
                        f"{outcome['summary']}")
                bar.write(line) if progress else log(line)
                bar.update(1)
        except KeyboardInterrupt:
            # Closing the executor's generator cancels the queued runs and
            # ends the running ones (they go on from their checkpoints).
            outcomes.close()
            bar.write(_interrupted(counts, len(todo))) if progress else log(
                _interrupted(counts, len(todo)))
            raise
    log(f"{counts['ran']} runs in {time.perf_counter() - start:.0f} s, {counts['failed']} failed"
        + (" (see error.json; rerun with --retry-failed)" if counts["failed"] else ""))


def _interrupted(counts: dict[str, Any], n_todo: int) -> str:
    """The line a stopped sweep ends with: what it kept and what is left."""
    return (f"interrupted: {counts['ran']} of {n_todo} runs stored ({counts['failed']} failed); "
            "the others were stopped and run (from their checkpoints) when the sweep is rerun")


def _checkpointed_steps(store: RunStore, path: str) -> Optional[tuple[int, int]]:
    """How far the run's checkpoint is: (timesteps, evaluations done)."""
    done = checkpoint_progress(store.checkpoints_root() / path)
    return None if done is None else (done["timesteps"], done.get("evaluations_done", -1))


def _describe(done: dict[str, Any]) -> str:
    """A checkpoint's progress in words (training or evaluations)."""
    if "evaluations_done" in done:
        return (f"trained ({done['timesteps']:,} steps, {done['wall_seconds'] / 3600:.1f} h), "
                f"{done['evaluations_done']} of {done['evaluations_total']} evaluations done")
    return (f"{done['timesteps']:,} of {done['total_timesteps']:,} steps, "
            f"{done['wall_seconds'] / 3600:.1f} h trained")


def _new_progress(store: RunStore, paths: list[str],
                  seen: dict[str, Optional[tuple[int, int]]]) -> list[str]:
    """A line for each run whose checkpoint moved since ``seen`` (updated)."""
    lines = []
    for path in paths:
        done = checkpoint_progress(store.checkpoints_root() / path)
        if done is None:
            continue
        now = (done["timesteps"], done.get("evaluations_done", -1))
        if now == seen.get(path):
            continue
        seen[path] = now
        lines.append(f"{path}: {_describe(done)}")
    return lines
