"""Reading back the JSON files spikemap writes into run and sweep folders
(``config.json``, ``result.json``, ``eval-*.json``, ``sweep.json``).

spikemap writes each of them whole (:func:`write_atomic`: a temporary
file and a rename), so one that does not parse was damaged or edited outside
spikemap; :func:`read_json` says which file and what to do instead of
showing the parser's traceback.

>>> import json, pathlib, tempfile
>>> p = pathlib.Path(tempfile.mkdtemp()) / "result.json"
>>> _ = p.write_text(json.dumps({"status": "finished"}))
>>> read_json(p)["status"]
'finished'
>>> _ = p.write_text("{ not json")
>>> try:
...     read_json(p)
... except RunFileError as exc:
...     print("not valid JSON" in str(exc))
True
"""

from __future__ import annotations

import json
import os
import uuid
from pathlib import Path
from typing import Any, Union

from spikemap import InvalidInputError, InvalidParameterError


def check_folder(path: Union[str, Path], what: str) -> None:
    """Raises :class:`spikemap.InvalidParameterError` when the folder
    ``path`` could not be made or used because it, or the nearest of its
    parents that exists, is not a folder (a file); ``what`` names the
    setting (``out``, ``checkpoint_dir``). Checked before anything is
    written, so such a path fails with a message instead of an ``OSError``
    half-way.

    >>> import pathlib, tempfile
    >>> f = pathlib.Path(tempfile.mkdtemp()) / "afile"
    >>> _ = f.write_text("")
    >>> try:
    ...     check_folder(f / "sub", "out")
    ... except InvalidParameterError as exc:
    ...     print("is not a folder" in str(exc))
    True
    """
    path = Path(path)
    for p in (path, *path.parents):
        if p.exists() or p.is_symlink():
            if not p.is_dir():
                raise InvalidParameterError(
                    f"{what}={path} exists and is not a folder" if p == path
                    else f"{what}={path} can not be made: {p} exists and is not a folder")
            return


def output_dir(value: str) -> Path:
    """An ``argparse`` type for every ``--out``: :func:`check_folder`'s
    rule, refused as an argparse error (status 2, before any work).

    >>> import argparse, pathlib, tempfile
    >>> with tempfile.NamedTemporaryFile() as f:
    ...     try:
    ...         output_dir(f.name)
    ...     except argparse.ArgumentTypeError:
    ...         print("refused")
    refused
    >>> output_dir("out/fidelity") == pathlib.Path("out/fidelity")
    True
    """
    import argparse

    try:
        check_folder(value, "--out")
    except InvalidParameterError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return Path(value)


def write_atomic(path: Union[str, Path], data: Union[str, bytes]) -> None:
    """Writes ``path`` through a temporary file and a rename: readers see
    the old file or the whole new one, never part of it."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    tmp.write_bytes(data.encode() if isinstance(data, str) else data)
    os.replace(tmp, path)


class RunFileError(InvalidInputError):
    """A file of a run or sweep folder that spikemap can not read back
    (damaged, edited, or from something other than spikemap)."""


def read_json(path: Union[str, Path]) -> Any:
    """The JSON value in ``path``.

    Raises:
        RunFileError: when the file does not parse, naming it and what to
            do (the folder's other files are left as they are).
        FileNotFoundError: when it does not exist.
    """
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise RunFileError(
            f"{path} is not valid JSON ({exc}); spikemap writes it whole, so it was damaged "
            "or edited outside spikemap: restore it, or remove its run folder to run that run again"
        ) from None
