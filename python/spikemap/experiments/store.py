"""The sweep folder: one folder per run, each written whole or not at all.

Layout::

    RUNS/
      sweep.json                    the protocol's runs (rewritten by each sweep)
      <experiment>/<run name>/      a finished run: result.json and its files
      <experiment>/<run name>/      a failed run: error.json (and no result.json)
      .partial/                     runs being written (removed at the next start)
      .checkpoints/<experiment>/<run name>/
                                    training checkpoints of unfinished runs
                                    (spikemap.checkpoints; removed once the
                                    run is stored)

A run's files are first written into ``.partial/`` and the folder is then
renamed into place, so a run folder exists only once it is complete: a sweep
killed at any moment loses at most the runs that were still running, and
never leaves a half-written run that looks finished. A lock file keeps two
sweeps from writing one folder at once.

Example:
    >>> import tempfile
    >>> from spikemap.experiments.store import RunStore
    >>> store = RunStore(tempfile.mkdtemp())
    >>> store.state("mars/run-a")
    'pending'
    >>> store.save("mars/run-a", {"result.json": b"{}"})
    >>> store.state("mars/run-a")
    'finished'
"""

from __future__ import annotations

import os
import shutil
import uuid
from pathlib import Path
from typing import Any, Optional, Union

from spikemap import InvalidInputError, InvalidParameterError
from spikemap.runfiles import check_folder, read_json

RESULT = "result.json"
ERROR = "error.json"
#: The protocol's run list in the sweep folder.
SWEEP_FILE = "sweep.json"
#: The longest file or folder name in bytes (NAME_MAX of Linux and macOS).
NAME_MAX = 255


def check_folder_name(name: str, what: str) -> None:
    """Raises :class:`spikemap.InvalidParameterError` unless ``name`` can be
    a folder of the sweep folder: non-empty, no ``/`` or NUL, not starting
    with ``.`` (``.``, ``..`` and the store's own ``.partial``,
    ``.checkpoints``, ``.lock``), not :data:`SWEEP_FILE`, at most
    :data:`NAME_MAX` bytes."""
    if (not name or "/" in name or "\0" in name or name.startswith(".") or name == SWEEP_FILE
            or len(name.encode("utf-8", "surrogateescape")) > NAME_MAX):
        raise InvalidParameterError(
            f"{what} {name!r} must be a folder name: non-empty, without '/', not starting with "
            f"'.', not {SWEEP_FILE!r}, at most {NAME_MAX} bytes")


class SweepLockedError(InvalidInputError):
    """Another sweep is writing the same folder."""


class RunStore:
    """The run folders of one sweep under ``root`` (see the module docs)."""

    def __init__(self, root: Union[str, Path]) -> None:
        self.root = Path(root)
        check_folder(self.root, "out")
        self.root.mkdir(parents=True, exist_ok=True)
        self._lock_fd: Optional[int] = None

    # -- locking -------------------------------------------------------------

    def lock(self) -> None:
        """Takes the folder's lock (released when the process ends, even by
        SIGKILL) and clears leftovers of interrupted writes.

        Raises:
            SweepLockedError: when another live sweep holds it.
        """
        import fcntl

        fd = os.open(self.root / ".lock", os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise SweepLockedError(f"another sweep is writing {self.root}") from None
        self._lock_fd = fd
        shutil.rmtree(self.root / ".partial", ignore_errors=True)

    def unlock(self) -> None:
        """Releases the lock."""
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None

    # -- run folders ---------------------------------------------------------

    def path(self, run: str) -> Path:
        """Folder of run ``experiment/name``."""
        return self.root / run

    def state(self, run: str) -> str:
        """``"finished"``, ``"failed"`` or ``"pending"`` (never written)."""
        p = self.path(run)
        if (p / RESULT).is_file():
            return "finished"
        if (p / ERROR).is_file():
            return "failed"
        return "pending"

    def read(self, run: str) -> dict[str, Any]:
        """The run's ``result.json`` or ``error.json``."""
        p = self.path(run)
        name = RESULT if (p / RESULT).is_file() else ERROR
        return read_json(p / name)

    def save(self, run: str, files: dict[str, bytes]) -> None:
        """Writes the run's folder from ``{relative path: content}`` at once
        (replacing a failed attempt's folder)."""
        # A short name of its own: the run's path may be as long as a folder
        # name allows, and more than that with anything added.
        partial = self.root / ".partial" / uuid.uuid4().hex
        for rel, data in files.items():
            target = partial / rel
            if Path(rel).is_absolute() or ".." in Path(rel).parts:
                raise ValueError(f"run file {rel!r} is outside the run folder")
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(data)
        final = self.path(run)
        final.parent.mkdir(parents=True, exist_ok=True)
        if final.exists():
            # Only a failed run is ever rewritten; between these two lines a
            # kill leaves the run pending, which the next sweep reruns.
            shutil.rmtree(final)
        os.rename(partial, final)

    def checkpoints_root(self) -> Path:
        """Folder of the unfinished runs' training checkpoints."""
        return self.root / ".checkpoints"

    def drop_checkpoint(self, run: str) -> None:
        """Removes run ``experiment/name``'s checkpoint folder (once the
        run's results are stored)."""
        shutil.rmtree(self.checkpoints_root() / run, ignore_errors=True)

    def finished(self) -> list[Path]:
        """Folders of the finished runs, sorted (:func:`finished_runs`)."""
        return finished_runs(self.root)


def finished_runs(root: Union[str, Path]) -> list[Path]:
    """The finished run folders under a sweep folder ``root``, sorted:
    ``experiment/run`` folders with a ``result.json``, never the store's
    own hidden folders (a run being stored waits in ``.partial/`` until it
    is renamed into place, and a kill can leave it there)."""
    return sorted(p.parent for p in Path(root).glob(f"*/*/{RESULT}")
                  if not p.parent.parent.name.startswith("."))
