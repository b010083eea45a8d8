"""Training checkpoints: a PPO run killed at any moment goes on from its
last checkpoint and ends exactly as the same run never stopped would.

A checkpoint is taken between two PPO updates (at the start of a rollout,
once at least ``every_s`` seconds have passed since the last one) and holds
everything the rest of the run depends on:

* the model with its optimizer state, the last observations and SB3's
  counters (``model.save``),
* the envs themselves, pickled mid-episode (each with its mapper, whose
  state pickles through its state file, and its ``np_random``),
* the VecMonitor's running episode returns and lengths and the monitor
  rows written so far (rows written after the checkpoint are dropped on
  resume, so each episode appears once), the reward normaliser's running
  statistics when there is one,
* the global random states PPO draws from (torch for actions, numpy for
  the minibatch permutation, Python's ``random``),
* the training stage (multi-map runs), the stage's timestep target and the
  wall and CPU seconds spent so far.

It is one file written atomically (:func:`spikemap.runfiles.write_atomic`),
so a kill while it is written leaves the previous checkpoint; a small
``progress.json`` beside it says how far the run is
(:func:`checkpoint_progress`). Resuming needs
the same configuration; a checkpoint of another configuration is refused.
The file is a pickle (what can hold envs mid-episode): load only
checkpoints your own runs wrote. TensorBoard logs of the part before a
resume stay where that part wrote them (in a sweep, a scratch folder that
is removed: a resumed run's ``tb/`` starts at its last resume).

Once training ends, a run's evaluations can take as long as a good part of
its training (a multi-map race-car run evaluates 12 tracks). A sweep's run
therefore keeps, beside its checkpoint, the *trained* run:
:func:`save_trained` copies the run folder (model, monitor files, the
evaluation files so far) into ``trained/`` with ``trained.json`` (the
training summary, the evaluation plan and the evaluations done), after
training and after each evaluation; a run killed in its evaluations goes
on from the next one (:func:`load_trained`) and trains nothing again. The
training checkpoint is removed once the trained run is kept.

Example (a run stopped after its first update goes on from there):
    >>> import tempfile
    >>> from spikemap.rl import TrainConfig, train
    >>> out, ckpt = tempfile.mkdtemp(), tempfile.mkdtemp()
    >>> config = TrainConfig(mapper="none", steps=96, n_steps=32, out=out, progress_bar=False)
    >>> _ = train(config, checkpoint_dir=ckpt, checkpoint_every_s=0.0)
    >>> from spikemap.checkpoints import load_checkpoint
    >>> load_checkpoint(ckpt, config).timesteps   # taken before the last update
    64
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import pickle
import random
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Optional, Union

from spikemap import InvalidInputError
from spikemap.runfiles import write_atomic

if TYPE_CHECKING:  # torch and stable-baselines3 load only when a run needs them
    from stable_baselines3 import PPO
    from stable_baselines3.common.base_class import BaseAlgorithm
    from stable_baselines3.common.vec_env import VecEnv

#: File name of the checkpoint inside its folder.
CHECKPOINT_FILE = "checkpoint.pkl"
#: A small JSON beside it for people and progress lines: timesteps done,
#: the run's total, wall and CPU seconds so far (:func:`checkpoint_progress`).
PROGRESS_FILE = "progress.json"
#: Default seconds between two checkpoints of a run (one is taken at the
#: first rollout start after this much time).
CHECKPOINT_EVERY_S = 600.0
#: Layout version of the checkpoint file.
FORMAT = 1
#: Folder, beside the checkpoint, of the trained run's files.
TRAINED_DIR = "trained"
#: The trained run's record inside :data:`TRAINED_DIR`: the configuration,
#: the training summary, the evaluations done and the files kept.
TRAINED_FILE = "trained.json"


def check_checkpoint_every(every_s: Optional[float]) -> None:
    """Raises :class:`spikemap.InvalidParameterError` unless ``every_s`` is
    None or a finite number of seconds >= 0."""
    from spikemap import InvalidParameterError

    if every_s is not None and not (math.isfinite(every_s) and every_s >= 0):
        raise InvalidParameterError(f"checkpoint_every_s must be >= 0 seconds, got {every_s}")


class CheckpointError(InvalidInputError):
    """A checkpoint that can not resume this run (another configuration,
    another layout version, or an unreadable file)."""


class CheckpointLockedError(CheckpointError):
    """Another live process holds the checkpoint folder (a second
    ``spikemap train`` on it, or a sweep's run)."""


@dataclasses.dataclass
class Checkpoint:
    """A loaded checkpoint (see the module docs)."""

    config: dict[str, Any]
    stage: int
    stage_total_timesteps: int
    timesteps: int
    model_zip: bytes
    envs: list[Any]
    monitor_counts: dict[str, Any]
    monitor_texts: dict[str, str]
    normalizer: Optional[dict[str, Any]]
    rng: dict[str, Any]
    wall_s: float
    cpu_s: float
    earlier_ogm: list[dict[str, Any]]
    resumes: list[int]
    #: The ``versions`` (``spikemap.rl``'s training summary) of every
    #: process that trained up to this checkpoint, in order (empty in
    #: checkpoints written before it was kept).
    segment_versions: list[dict[str, Any]] = dataclasses.field(default_factory=list)

    def restore_model(self, vec_env: VecEnv, tensorboard_log: str) -> PPO:
        """The PPO model on ``vec_env`` (a VecMonitor over this checkpoint's
        ``envs``) with every state restored, ready for ``learn(...,
        reset_num_timesteps=False)``."""
        import numpy as np
        import torch
        from stable_baselines3 import PPO
        from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

        model = PPO.load(io.BytesIO(self.model_zip), env=vec_env, device="cpu",
                         force_reset=False, tensorboard_log=tensorboard_log)
        monitor = _find(vec_env, VecMonitor)
        monitor.episode_returns = self.monitor_counts["episode_returns"].copy()
        monitor.episode_lengths = self.monitor_counts["episode_lengths"].copy()
        monitor.episode_count = self.monitor_counts["episode_count"]
        monitor.t_start = time.time() - self.monitor_counts["elapsed_s"]
        if self.normalizer is not None:
            norm = _find(vec_env, VecNormalize)
            norm.ret_rms = self.normalizer["ret_rms"]
            norm.returns = self.normalizer["returns"].copy()
        # PPO.load reseeds the global generators: the saved states go last.
        torch.set_rng_state(self.rng["torch"])
        np.random.set_state(self.rng["numpy"])
        random.setstate(self.rng["python"])
        return model


def _find(vec_env: VecEnv, kind: type) -> Any:
    v: Any = vec_env
    while not isinstance(v, kind):
        if not hasattr(v, "venv"):
            raise TypeError(f"no {kind.__name__} in {type(vec_env).__name__}")
        v = v.venv
    return v


def save_checkpoint(
    folder: Union[str, Path], model: BaseAlgorithm, config: dict[str, Any], stage: int,
    monitor_files: list[Path], wall_s: float, cpu_s: float,
    earlier_ogm: list[dict[str, Any]], resumes: list[int], total_timesteps: int,
    segment_versions: Optional[list[dict[str, Any]]] = None,
) -> None:
    """Writes the run's checkpoint into ``folder`` (atomically), and its
    progress (``total_timesteps``: the run's steps over all stages).

    ``monitor_files`` are the files of the stages up to ``stage``; their
    current contents are kept so a resume rewrites them as they are now."""
    import numpy as np
    import torch
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor, VecNormalize

    vec_env = model.get_env()
    assert vec_env is not None
    buf = io.BytesIO()
    model.save(buf)
    monitor = _find(vec_env, VecMonitor)
    if monitor.results_writer is not None:
        monitor.results_writer.file_handler.flush()
    try:
        norm = _find(vec_env, VecNormalize)
        normalizer: Optional[dict[str, Any]] = {"ret_rms": norm.ret_rms,
                                                "returns": norm.returns.copy()}
    except TypeError:
        normalizer = None
    state = {
        "format": FORMAT,
        "config": config,
        "stage": stage,
        "stage_total_timesteps": int(model._total_timesteps),
        "timesteps": int(model.num_timesteps),
        "model_zip": buf.getvalue(),
        "envs": _find(vec_env, DummyVecEnv).envs,
        "monitor_counts": {
            "episode_returns": monitor.episode_returns.copy(),
            "episode_lengths": monitor.episode_lengths.copy(),
            "episode_count": monitor.episode_count,
            "elapsed_s": time.time() - monitor.t_start,
        },
        "monitor_texts": {m.name: m.read_text() for m in monitor_files if m.exists()},
        "normalizer": normalizer,
        "rng": {"torch": torch.get_rng_state(), "numpy": np.random.get_state(),
                "python": random.getstate()},
        "wall_s": wall_s,
        "cpu_s": cpu_s,
        "earlier_ogm": earlier_ogm,
        "resumes": resumes,
        "segment_versions": segment_versions or [],
    }
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    write_atomic(folder / CHECKPOINT_FILE, pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL))
    write_atomic(folder / PROGRESS_FILE, json.dumps({
        "timesteps": state["timesteps"],
        "total_timesteps": total_timesteps,
        "stage": stage,
        "wall_seconds": wall_s,
        "cpu_seconds": cpu_s,
    }, indent=2))


def load_checkpoint(folder: Union[str, Path], config: Any) -> Optional[Checkpoint]:
    """The checkpoint in ``folder`` for a run of ``config`` (a
    :class:`~spikemap.rl.TrainConfig` or its ``asdict``), or None when there
    is none.

    Raises:
        CheckpointError: when the file is unreadable, of another layout
            version, or of another configuration (the output folder aside).
    """
    path = Path(folder) / CHECKPOINT_FILE
    if not path.is_file():
        return None
    config = _config_dict(config)
    try:
        # The file is the run's own (written by save_checkpoint into a folder
        # the sweep owns); pickle is what can hold envs mid-episode.
        state = pickle.loads(path.read_bytes())
    except Exception as exc:
        raise CheckpointError(f"{path} is not a readable checkpoint: {exc}") from exc
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise CheckpointError(f"{path} has layout {state.get('format') if isinstance(state, dict) else '?'}, "
                              f"this spikemap reads {FORMAT}")
    if _comparable(state["config"]) != _comparable(config):
        raise CheckpointError(f"{path} is a checkpoint of another configuration; remove it "
                              "to train this one from the start")
    # Fields with a default may be missing from files written before them.
    return Checkpoint(**{f.name: state[f.name] for f in dataclasses.fields(Checkpoint)
                         if f.name in state or f.default_factory is dataclasses.MISSING})


def checkpoint_progress(folder: Union[str, Path]) -> Optional[dict[str, Any]]:
    """The progress of the checkpoint in ``folder`` (``timesteps``,
    ``total_timesteps``, ``stage``, ``wall_seconds``, ``cpu_seconds``), or
    None when there is none or it can not be read."""
    try:
        progress = json.loads((Path(folder) / PROGRESS_FILE).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(progress, dict):
        return None
    # A training checkpoint's progress or a trained run's (save_trained);
    # anything else (edited, damaged) counts as unreadable.
    needed = (("timesteps", "wall_seconds", "evaluations_done", "evaluations_total")
              if "evaluations_done" in progress else ("timesteps", "total_timesteps", "wall_seconds"))
    if not all(isinstance(progress.get(k), (int, float)) and not isinstance(progress.get(k), bool)
               for k in needed):
        return None
    return progress


def discard_checkpoint(folder: Union[str, Path]) -> None:
    """Removes the checkpoint in ``folder`` and the trained run kept beside
    it (and the folders left empty); nothing happens when there is none.

    Only what spikemap wrote goes: the checkpoint and progress files, the
    trained-run record and the files it lists. A folder given as
    ``--checkpoint-dir`` may hold other files, even a ``trained/`` of
    someone else's; they are left as they are."""
    folder = Path(folder)
    (folder / CHECKPOINT_FILE).unlink(missing_ok=True)
    (folder / PROGRESS_FILE).unlink(missing_ok=True)
    kept = folder / TRAINED_DIR
    try:
        record = json.loads((kept / TRAINED_FILE).read_text())
        files = record["files"] if isinstance(record, dict) else []
    except (OSError, ValueError, KeyError):
        files = []  # no record of spikemap's: nothing in it is ours
    if isinstance(files, list):
        for name in files:
            if isinstance(name, str) and ".." not in Path(name).parts and not Path(name).is_absolute():
                (kept / name).unlink(missing_ok=True)
    (kept / TRAINED_FILE).unlink(missing_ok=True)
    # Folders left empty, deepest first (a non-empty one holds other files).
    if kept.is_dir():
        for d in sorted((p for p in kept.rglob("*") if p.is_dir()), key=lambda p: -len(p.parts)):
            _remove_if_empty(d)
    _remove_if_empty(kept)
    _remove_if_empty(folder)


def _remove_if_empty(folder: Path) -> None:
    try:
        folder.rmdir()
    except OSError:
        pass  # absent, or holds other files


def save_trained(folder: Union[str, Path], run: Union[str, Path], config: Any,
                 summary: dict[str, Any], evaluations: list[dict[str, Any]],
                 plan: list[dict[str, Any]]) -> None:
    """Keeps the trained run ``run`` (a run folder: model, monitor files,
    the evaluation files written so far) in ``folder/trained/``, with its
    training ``summary`` (JSON-ready), the evaluation ``plan`` (one
    JSON-ready item per evaluation, in order) and the ``evaluations`` done
    of it; then drops the training checkpoint, which a run with a kept
    trained run does not need (see the module docs).

    Files are copied when new or changed, each atomically; the record goes
    last and lists the files it covers, so a kill at any moment leaves the
    previous record whole (files it does not list are ignored)."""
    config = _config_dict(config)
    folder, run = Path(folder), Path(run)
    kept = folder / TRAINED_DIR
    files = sorted(str(p.relative_to(run)) for p in run.rglob("*") if p.is_file())
    for name in files:
        data = (run / name).read_bytes()
        target = kept / name
        if target.is_file() and target.read_bytes() == data:
            continue
        target.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(target, data)
    write_atomic(kept / TRAINED_FILE, json.dumps({
        "format": FORMAT, "config": config, "train": summary, "plan": plan,
        "evaluations": evaluations, "files": files}, indent=2))
    write_atomic(folder / PROGRESS_FILE, json.dumps({
        "timesteps": summary["timesteps"],
        "total_timesteps": summary["timesteps"],
        "wall_seconds": summary.get("train_seconds", 0.0),
        "cpu_seconds": summary.get("train_cpu_seconds", 0.0),
        "evaluations_done": len(evaluations),
        "evaluations_total": len(plan),
    }, indent=2))
    (folder / CHECKPOINT_FILE).unlink(missing_ok=True)


def load_trained(folder: Union[str, Path], config: Any, run: Union[str, Path],
                 plan: list[dict[str, Any]]) -> Optional[tuple[dict[str, Any], list[dict[str, Any]]]]:
    """Restores the trained run kept in ``folder`` (:func:`save_trained`)
    into the run folder ``run`` and returns its ``(summary, evaluations
    done)``, or None when none is kept.

    Raises:
        CheckpointError: when the record is unreadable, of another layout
            version, of another configuration than ``config`` (a
            :class:`~spikemap.rl.TrainConfig` or its ``asdict``; the output
            folder aside) or of another evaluation ``plan``, or lists a
            file that is missing.
    """
    kept = Path(folder) / TRAINED_DIR
    path = kept / TRAINED_FILE
    if not path.is_file():
        return None
    config = _config_dict(config)
    try:
        state = json.loads(path.read_text())
        if not isinstance(state, dict) or state.get("format") != FORMAT:
            raise ValueError(f"layout {state.get('format') if isinstance(state, dict) else '?'}, "
                             f"this spikemap reads {FORMAT}")
        same = _comparable(state["config"]) == _comparable(config)
        same_plan = state["plan"] == json.loads(json.dumps(plan))
        files, summary, evaluations = state["files"], state["train"], state["evaluations"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise CheckpointError(f"{path} is not a readable trained-run record: {exc}") from exc
    if not same:
        raise CheckpointError(f"{path} is the trained run of another configuration; remove it "
                              "to train this one from the start")
    if not same_plan:
        raise CheckpointError(f"{path} is a trained run with another evaluation plan; remove "
                              "it to train and evaluate this one from the start")
    missing = [name for name in files if not (kept / name).is_file()]
    if missing:
        raise CheckpointError(f"{path} lists files that are missing: {', '.join(missing)}")
    run = Path(run)
    for name in files:
        (run / name).parent.mkdir(parents=True, exist_ok=True)
        (run / name).write_bytes((kept / name).read_bytes())
    return summary, evaluations


def _config_dict(config: Any) -> dict[str, Any]:
    """``config`` as a dict: a :class:`~spikemap.rl.TrainConfig` by ``asdict``,
    a dict as it is."""
    if dataclasses.is_dataclass(config) and not isinstance(config, type):
        return dataclasses.asdict(config)
    return dict(config)


def _comparable(config: dict[str, Any]) -> dict[str, Any]:
    # The output folder and the progress bar change nothing in the result.
    keep = {k: v for k, v in config.items() if k not in ("out", "progress_bar")}
    # As JSON, so that a configuration read back from trained.json (tuples
    # as lists) equals the one it was written from.
    comparable: dict[str, Any] = json.loads(json.dumps(keep, sort_keys=True, default=repr))
    return comparable
