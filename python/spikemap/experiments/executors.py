"""Where a sweep's runs execute: a local process pool, or a Ray cluster.

Both take run specs and yield each run's outcome (see
:func:`spikemap.experiments.runner.execute`) as soon as it finishes, in
completion order; the sweep writes it into the store on the calling machine.

* :class:`LocalExecutor`: a ``concurrent.futures`` process pool, one fresh
  process per run (``max_tasks_per_child=1``: no state carries over; forked
  from a server that has the libraries imported), as
  many at once as there are cores unless ``jobs`` says otherwise. A worker
  ends itself within a tenth of a second of the sweep process's death (a
  watchdog thread), so a killed sweep leaves no orphans computing behind
  it; a run of a restarted sweep waits for the same run of the killed one
  to be gone before it reads its checkpoint folder (the one part of the
  sweep folder a worker writes; see :func:`spikemap.experiments.runner.run_lock`).
* :class:`RayExecutor`: each run a Ray task of one CPU, retried by Ray when
  its worker or node dies (``max_retries``); ``address="auto"`` joins the
  running cluster, an address such as ``"ray://head:10001"`` a remote one,
  and an already initialised Ray (``ray.init(num_cpus=2)``) is used as is.
  Every node needs spikemap installed, and the tracks folder at the same
  path for race-car runs. Training checkpoints are written by the node that
  runs a run, at the sweep folder's path, so they are off unless the nodes
  share that file system (``checkpoints=True``, ``spikemap sweep --ray ADDRESS
  --shared-checkpoints``).
"""

from __future__ import annotations

import multiprocessing
import os
import threading
import time
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any, Iterator, Optional

from spikemap import InvalidParameterError
from spikemap.experiments.runner import RUN_THREAD_ENV, execute


def _init_worker(sweep_pid: int) -> None:
    for k, v in RUN_THREAD_ENV.items():
        os.environ.setdefault(k, v)
    # A worker's parent is the fork server, which outlives a killed sweep:
    # a watchdog thread ends the worker once the sweep process is gone,
    # within a tenth of a second, so that no orphan computes on, and the
    # same run of a sweep restarted at once, which waits for the orphan's
    # lock on the run's checkpoint folder, does not wait long.
    threading.Thread(target=_watch, args=(sweep_pid,), daemon=True).start()


def _watch(sweep_pid: int, period_s: float = 0.1) -> None:
    while True:
        try:
            os.kill(sweep_pid, 0)
        except ProcessLookupError:
            os._exit(1)
        time.sleep(period_s)


class LocalExecutor:
    """Runs specs in a local process pool of ``jobs`` processes (default: the
    cores this process may use)."""

    def __init__(self, jobs: Optional[int] = None) -> None:
        if jobs is not None and jobs < 1:
            raise InvalidParameterError(f"jobs must be >= 1, got {jobs}")
        if jobs is None:
            jobs = (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                    else os.cpu_count() or 1)
        self.jobs = jobs

    def describe(self) -> str:
        """One line for the progress output."""
        return f"local pool of {self.jobs} processes"

    def run(self, specs: list[dict[str, Any]], checkpoint_root: Optional[str] = None,
            checkpoint_every_s: Optional[float] = None,
            poll_s: Optional[float] = None) -> Iterator[Optional[dict[str, Any]]]:
        """Yields each spec's outcome as it finishes, and ``None`` after every
        ``poll_s`` seconds in which none did (checkpoint arguments: see
        :func:`~spikemap.experiments.runner.execute`)."""
        if not specs:
            return
        # Workers fork from a server that has imported torch and
        # stable-baselines3 once (seconds per run otherwise); the server
        # itself runs nothing, so no threads are forked.
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["spikemap.rl", "spikemap.evaluation",
                                    "spikemap.experiments.runner"])
        for k, v in RUN_THREAD_ENV.items():
            os.environ.setdefault(k, v)
        pool = ProcessPoolExecutor(max_workers=min(self.jobs, len(specs)), mp_context=ctx,
                                   initializer=_init_worker, initargs=(os.getpid(),),
                                   max_tasks_per_child=1)
        completed = False
        try:
            futures: dict[Future, dict[str, Any]] = {
                pool.submit(execute, s, checkpoint_root, checkpoint_every_s): s for s in specs}
            pending = set(futures)
            while pending:
                done, pending = wait(pending, timeout=poll_s, return_when=FIRST_COMPLETED)
                if not done:
                    yield None
                for f in done:
                    yield _outcome(f, futures[f])
            completed = True
        finally:
            if completed:
                pool.shutdown(wait=True)
            else:
                _abandon(pool)


def _abandon(pool: ProcessPoolExecutor) -> None:
    """Stops ``pool`` at once: running runs are ended and queued ones
    dropped (they run, the interrupted ones from their checkpoints, in the
    next sweep). Used when the sweep stops early (Ctrl-C, an error, the
    caller leaving the loop): a plain shutdown would wait for every queued
    run to train first."""
    terminate = getattr(pool, "terminate_workers", None)  # Python >= 3.14
    if terminate is not None:
        terminate()
        return
    # The pool has no public way to end running workers before Python
    # 3.14. Ending them breaks the pool, so its manager thread fails every
    # queued run and returns (futures cancelled here would make it raise
    # instead); it may start a worker for a queued run meanwhile, so workers
    # are ended until it has returned.
    manager: Optional[threading.Thread] = getattr(pool, "_executor_manager_thread", None)
    # The pool's own dict (it adds the workers it starts), even while empty.
    processes: Optional[dict[int, Any]] = getattr(pool, "_processes", None)
    while manager is not None and manager.is_alive():
        for p in list((processes or {}).values()):
            if p.is_alive():
                p.terminate()
        manager.join(timeout=0.1)
    pool.shutdown(wait=True)


def _outcome(f: Future, spec: dict[str, Any]) -> dict[str, Any]:
    try:
        return f.result()
    except Exception as exc:  # the worker process died (killed, out of memory)
        return _crashed(spec, exc)


def _crashed(spec: dict[str, Any], exc: BaseException) -> dict[str, Any]:
    import json

    from spikemap.experiments.protocol import RunSpec
    from spikemap.experiments.store import ERROR

    path = RunSpec.from_dict(spec).path
    error = {"path": path, "spec": spec, "status": "failed",
             "error": f"worker died: {type(exc).__name__}: {exc}"}
    return {"path": path, "status": "failed",
            "files": {ERROR: json.dumps(error, indent=2).encode()}, "summary": error["error"]}


class RayExecutor:
    """Runs specs as Ray tasks (see the module docs).

    Raises:
        ImportError: when ray is not installed (``pip install
            'spikemap[distributed]'``).
    """

    def __init__(self, address: Optional[str] = "auto", max_retries: int = 3,
                 checkpoints: bool = False) -> None:
        try:
            import ray
        except ImportError as exc:
            raise ImportError(
                "`--ray` needs the ray package: pip install 'spikemap[distributed]'"
            ) from exc
        self._ray = ray
        self.checkpoints = checkpoints
        if not ray.is_initialized():
            ray.init(address=address, runtime_env={"env_vars": dict(RUN_THREAD_ENV)},
                     log_to_driver=False)
        self._task = ray.remote(num_cpus=1, max_retries=max_retries)(execute)

    def describe(self) -> str:
        """One line for the progress output."""
        cpus = self._ray.cluster_resources().get("CPU", 0)
        nodes = len([n for n in self._ray.nodes() if n.get("Alive")])
        return f"Ray cluster of {nodes} node(s), {cpus:g} CPUs"

    def run(self, specs: list[dict[str, Any]], checkpoint_root: Optional[str] = None,
            checkpoint_every_s: Optional[float] = None,
            poll_s: Optional[float] = None) -> Iterator[Optional[dict[str, Any]]]:
        """Yields each spec's outcome as it finishes, and ``None`` after every
        ``poll_s`` seconds in which none did (checkpoints only with
        ``checkpoints=True``; see the module docs)."""
        ray = self._ray
        root = checkpoint_root if self.checkpoints else None
        refs = {self._task.remote(s, root, checkpoint_every_s): s for s in specs}
        pending = list(refs)
        completed = False
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1, timeout=poll_s)
                if not done:
                    yield None
                for ref in done:
                    try:
                        yield ray.get(ref)
                    except Exception as exc:  # retries exhausted
                        yield _crashed(refs[ref], exc)
            completed = True
        finally:
            if not completed:
                # The sweep stopped early (Ctrl-C, an error): the cluster
                # would otherwise train every queued run for nobody.
                for ref in pending:
                    ray.cancel(ref, force=True)
