"""One run of a sweep, start to end, in a scratch folder.

:func:`execute` trains (``spikemap.rl.train``) and evaluates
(``spikemap.evaluation``) one :class:`~spikemap.experiments.protocol.RunSpec`,
or evaluates the random baseline, and returns the run folder's files as
bytes with its ``result.json``; it never raises: a failure comes back as an
``error.json`` with the traceback. The executor that called it hands the
files to :class:`~spikemap.experiments.store.RunStore`, on the machine that
owns the sweep folder, so a Ray worker needs no shared file system.

``result.json`` holds the run's spec, an ``attempt`` id, the host, start
time and wall time, the training summary (``train``: timesteps, seconds,
mean episode reward, OGM latency mean and sd, memory, and the timesteps of
the checkpoints it was resumed from) and the list of ``evaluations`` (one
per level or track).

With a ``checkpoint_root``, training saves checkpoints (see
:mod:`spikemap.checkpoints`) in ``<checkpoint_root>/<run path>`` and a run
that was interrupted goes on from its last one; the sweep removes the
checkpoint once the run's folder is stored. Once trained, the run is kept
there with each evaluation as it finishes
(:func:`spikemap.checkpoints.save_trained`), so a run killed in its
evaluations goes on from the next one without training again (the result
says how many were done before: ``evaluations_resumed``). A checkpoint of
another configuration (the code's defaults changed) is discarded, and the
result says so (``discarded_checkpoint``).

A run holds an exclusive lock on its checkpoint folder (``flock`` on
``<folder>/.lock``, POSIX) from before it reads the folder until it ends,
so a run of a sweep restarted at once on the same folder waits for the
same run of the killed sweep to be gone (its watchdog ends it within a
tenth of a second) before it reads a checkpoint that run might still be
writing. The kernel drops the lock when the holder dies, however it dies.
Where the file system refuses locks, the run goes on without one.

The scratch folder is named ``spikemap-run-<host>-<pid>-*`` in the system's
temporary folder; a process killed outright can not remove its own, so
each run first removes those of this host's processes that are gone.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import socket
import sys
import tempfile
import time
import traceback
import uuid
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Iterator, Optional

from spikemap.experiments.protocol import RunSpec
from spikemap.experiments.store import ERROR, RESULT

#: The lock file a run holds in its checkpoint folder.
RUN_LOCK = ".lock"

#: Prefix of a run's scratch folder (then ``<host>-<pid>-``).
SCRATCH_PREFIX = "spikemap-run-"

#: Thread counts for every run: one torch and one rayon thread, so a
#: machine runs as many runs at once as it has cores.
RUN_THREAD_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "RAYON_NUM_THREADS": "1"}


def execute(spec_dict: dict[str, Any], checkpoint_root: Optional[str] = None,
            checkpoint_every_s: Optional[float] = None) -> dict[str, Any]:
    """Runs one spec (as :meth:`RunSpec.to_dict`); returns ``{"path",
    "status": "finished" | "failed", "files": {name: bytes}, "summary"}``.
    ``checkpoint_root`` and ``checkpoint_every_s``: see the module docs."""
    for k, v in RUN_THREAD_ENV.items():
        os.environ.setdefault(k, v)
    spec = RunSpec.from_dict(spec_dict)
    started = time.perf_counter()
    meta = {
        "name": spec.name,
        "path": spec.path,
        "spec": spec.to_dict(),
        "attempt": uuid.uuid4().hex,
        "host": socket.gethostname(),
        "started_at": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }
    remove_orphaned_scratch()
    scratch = Path(tempfile.mkdtemp(prefix=f"{_scratch_prefix()}{os.getpid()}-"))
    try:
        try:
            checkpoints = (None if checkpoint_root is None
                           else Path(checkpoint_root) / spec.path)
            with run_lock(checkpoints):
                result = _run(spec, scratch, checkpoints, checkpoint_every_s)
        except Exception as exc:  # recorded, so the sweep goes on
            error = {**meta, "status": "failed", "error": f"{type(exc).__name__}: {exc}",
                     "traceback": traceback.format_exc(),
                     "wall_seconds": time.perf_counter() - started}
            return {"path": spec.path, "status": "failed",
                    "files": {ERROR: json.dumps(error, indent=2).encode()},
                    "summary": error["error"]}
        result = {**meta, "status": "finished", **result,
                  "wall_seconds": time.perf_counter() - started}
        files = {str(p.relative_to(scratch)): p.read_bytes()
                 for p in sorted(scratch.rglob("*")) if p.is_file()}
        files[RESULT] = json.dumps(result, indent=2).encode()
        return {"path": spec.path, "status": "finished", "files": files,
                "summary": _summary(result)}
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


@contextlib.contextmanager
def run_lock(folder: Optional[Path], wait: bool = True) -> Iterator[None]:
    """Holds the exclusive lock of the checkpoint folder ``folder`` (made if
    absent), waiting while another process holds it (``wait=False``:
    raising :class:`~spikemap.checkpoints.CheckpointLockedError` instead);
    nothing when ``folder`` is None, off POSIX or where the file system
    refuses locks. The lock is per open file: a process that holds it and
    asks again waits for itself, so only the outermost caller takes it.

    >>> import tempfile, pathlib
    >>> folder = pathlib.Path(tempfile.mkdtemp()) / "exp" / "run"
    >>> with run_lock(folder):
    ...     (folder / RUN_LOCK).exists()
    True
    """
    if folder is None or os.name != "posix":
        yield
        return
    import fcntl

    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / RUN_LOCK, "a+b") as f:
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            if not wait:
                from spikemap.checkpoints import CheckpointLockedError

                raise CheckpointLockedError(
                    f"{folder} is held by another process (another `spikemap train` or a "
                    "sweep's run writing its checkpoints)"
                ) from None
            print(f"spikemap: {folder} is held by another process (a run of a killed "
                  "or concurrent sweep); waiting for it", file=sys.stderr, flush=True)
            fcntl.flock(f.fileno(), fcntl.LOCK_EX)
        except OSError:  # a file system without locks
            pass
        yield


def _scratch_prefix() -> str:
    return f"{SCRATCH_PREFIX}{socket.gethostname()}-"


def remove_orphaned_scratch(tmp: Optional[Path] = None) -> list[Path]:
    """Removes the scratch folders in ``tmp`` (default the system's
    temporary folder) of runs on this host whose process is gone; returns
    them. POSIX only (elsewhere nothing is removed)."""
    if os.name != "posix":
        return []
    prefix = _scratch_prefix()
    removed = []
    for path in Path(tmp or tempfile.gettempdir()).glob(f"{prefix}*"):
        pid = path.name[len(prefix):].split("-", 1)[0]
        if path.is_dir() and pid.isdigit() and not _alive(int(pid)):
            shutil.rmtree(path, ignore_errors=True)
            removed.append(path)
    return removed


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)  # signal 0: only asks whether the process exists
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # another user's
    return True


def _run(spec: RunSpec, out: Path, checkpoints: Optional[Path],
         checkpoint_every_s: Optional[float]) -> dict[str, Any]:
    from spikemap.checkpoints import CheckpointError, discard_checkpoint, load_trained, save_trained
    from spikemap.evaluation import evaluate, evaluate_random

    evaluations = []
    if spec.kind == "random":
        config = spec.train_config(out)
        for track in spec.eval_targets():
            evaluations.append(evaluate_random(config, out, spec.eval_episodes, spec.eval_seed,
                                               track=track))
        return {"train": None, "evaluations": evaluations}
    from spikemap.rl import train

    config = spec.train_config(out, spec.ogm_shape())
    # Every evaluation of the run, in order (the kept trained run counts them).
    calls: list[dict[str, Any]] = []
    for i, track in enumerate(spec.eval_targets()):
        calls.append({"track": track, "render": spec.render and i == 0})
        if spec.eval_stochastic:
            calls.append({"track": track, "deterministic": False})
    # What a kept trained run must have been evaluated by to go on.
    plan = [{"episodes": spec.eval_episodes, "seed": spec.eval_seed, **c} for c in calls]
    discarded = None
    kept = None
    if checkpoints is not None:
        try:
            kept = load_trained(checkpoints, config, out, plan)
        except CheckpointError as exc:
            discarded = str(exc)
            discard_checkpoint(checkpoints)
    if kept is None:
        try:
            summary = train(config, checkpoint_dir=checkpoints,
                            checkpoint_every_s=checkpoint_every_s)
        except CheckpointError as exc:
            assert checkpoints is not None
            discarded = str(exc)
            discard_checkpoint(checkpoints)
            summary = train(config, checkpoint_dir=checkpoints,
                            checkpoint_every_s=checkpoint_every_s)
        summary.pop("config", None)  # in config.json
        evaluations = []
        if checkpoints is not None:
            save_trained(checkpoints, out, config, summary, evaluations, plan)
    else:
        summary, evaluations = kept
    resumed_at = len(evaluations)
    for call in calls[resumed_at:]:
        evaluations.append(evaluate(out, spec.eval_episodes, spec.eval_seed, **call))
        if checkpoints is not None:
            save_trained(checkpoints, out, config, summary, evaluations, plan)
    extra: dict[str, Any] = {} if discarded is None else {"discarded_checkpoint": discarded}
    if kept is not None:
        extra["evaluations_resumed"] = resumed_at
    return {"train": summary, "evaluations": evaluations, **extra}


def _summary(result: dict[str, Any]) -> str:
    parts = []
    train = result.get("train")
    if train:
        parts.append(f"train reward {_fmt(train.get('mean_episode_reward'))}")
    for e in result["evaluations"]:
        sampled = e.get("policy") != "random" and not e.get("deterministic", True)
        parts.append(f"{e['target']}{' sampled' if sampled else ''} {_fmt(e['mean_reward'])}")
    return ", ".join(parts) + f" ({result['wall_seconds']:.0f} s)"


def _fmt(x: Any) -> str:
    return "n/a" if x is None else f"{x:.1f}"
