"""Experiment protocols: a TOML file expanded into the runs of a sweep.

A protocol holds one or more ``[[experiment]]`` tables; each expands into
the grid {level or track} x {mapper} x {gamma} x {lr} x {seed} of training
runs (``train`` then its evaluation), plus one random-policy baseline per
level or track when ``eval.random_baseline`` is true::

    name = "mars_full"
    tracks_dir = "tracks"   # race-car maps; relative to this file (or --tracks-dir)

    [[experiment]]
    name = "mars"
    env = "mars"
    levels = [1, 5, 10]
    mappers = ["none", "vsa", "bhm"]          # default: none, vsa, bhm, spiking
    gammas = [0.95, 0.99, 0.999]              # the default: the paper's
    lrs = [3e-4, 1.98e-4, 9.9e-5]             # the default: the paper's
    seeds = [0]
    steps = 100_000                           # per track for multi-map runs
    n_envs = 1                                # optional: n_steps, n_epochs, batch_size
    [experiment.eval]
    episodes = 25                             # layouts (MarsExplorer) or starts (race car)
    seed = 1000
    random_baseline = true
    render = true                             # keep the first episode's trajectory
    stochastic = false                        # also evaluate with sampled actions

Race-car experiments list ``tracks`` instead of ``levels``; an entry that is
itself a list (``[["austria", "berlin", "treitlstrasse"]]``) trains on the
tracks in turn (multi-map training). ``eval.tracks`` lists where the runs
are evaluated (default: their training tracks; ``"all"`` adds every track of
the tracks folder).

An experiment's name is its folder in the sweep folder: a name starting
with ``.`` (the store's ``.partial`` and ``.checkpoints``, ``..``), holding
``/``, equal to ``sweep.json`` or longer than 255 bytes is refused
(:func:`~spikemap.experiments.store.check_folder_name`), as are eval seeds
outside ``[0, 2^32)`` and more eval episodes than
:data:`spikemap.evaluation.MAX_EPISODES`.

Values keep their TOML types: counts and seeds are integers, gammas and
learning rates numbers, flags ``true`` / ``false``, names strings; a value
of another type is refused (:class:`~spikemap.WrongTypeError`, an
:class:`~spikemap.InvalidParameterError`), not converted.

Example:
    >>> from spikemap.experiments.protocol import parse_protocol
    >>> p = parse_protocol({"name": "demo", "experiment": [
    ...     {"name": "m", "env": "mars", "levels": [1], "mappers": ["none", "vsa"],
    ...      "gammas": [0.99], "lrs": [3e-4], "steps": 512, "eval": {"episodes": 2}}]})
    >>> [r.name for r in p.runs()]
    ['mars-l1-none-g0.99-lr3.00e-04-s0', 'mars-l1-vsa-g0.99-lr3.00e-04-s0', 'mars-l1-random']
"""

from __future__ import annotations

import dataclasses
import itertools
import os
import sys
from pathlib import Path
from typing import Any, Callable, Optional, Union

from spikemap import InvalidParameterError
from spikemap._typed import flag, integer, number, text
from spikemap.experiments.store import check_folder_name

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - the tomli backport has the same API
    import tomli as tomllib

#: The paper's discount factors and learning rates (its nine configurations).
PAPER_GAMMAS = (0.95, 0.99, 0.999)
PAPER_LRS = (3e-4, 1.98e-4, 9.9e-5)
#: Mappers a protocol runs unless it lists its own.
DEFAULT_MAPPERS = ("none", "vsa", "bhm", "spiking")

_EXPERIMENT_KEYS = {
    "name", "env", "levels", "tracks", "mappers", "gammas", "lrs", "seeds", "steps", "n_envs",
    "n_steps", "n_epochs", "batch_size", "eval",
}
_EVAL_KEYS = {"episodes", "layouts", "starts", "seed", "tracks", "random_baseline", "render",
              "stochastic"}


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: a training run with its evaluations
    (``kind="train"``) or a random-policy baseline (``kind="random"``)."""

    experiment: str
    kind: str
    env: str
    level: Optional[int]
    track: Optional[str]
    mapper: str
    gamma: float
    lr: float
    seed: int
    steps: int
    n_envs: int = 1
    n_steps: Optional[int] = None
    n_epochs: int = 10
    batch_size: int = 64
    eval_episodes: int = 25
    eval_seed: int = 1000
    eval_tracks: tuple[str, ...] = ()
    render: bool = False
    tracks_dir: Optional[str] = None
    #: Also evaluate with actions sampled from the policy (the protocol's
    #: evaluation takes the most likely action).
    eval_stochastic: bool = False

    @property
    def target(self) -> str:
        """The level (``l1``) or training track(s) (``a+b+c``)."""
        if self.env == "racecar":
            return (self.track or "procedural").replace(",", "+")
        return f"l{self.level}"

    @property
    def name(self) -> str:
        """The run's folder name, from its parameters."""
        if self.kind == "random":
            return f"{self.env}-{self.target}-random"
        return (f"{self.env}-{self.target}-{self.mapper}-g{self.gamma:g}-lr{self.lr:.2e}"
                f"-s{self.seed}")

    @property
    def path(self) -> str:
        """Folder of the run relative to the sweep's: ``experiment/name``."""
        return f"{self.experiment}/{self.name}"

    def train_config(self, out: Union[str, Path], ogm_shape: Optional[tuple[int, int]] = None
                     ) -> Any:
        """The :class:`spikemap.rl.TrainConfig` of a training run."""
        from spikemap.rl import TrainConfig

        return TrainConfig(
            ogm_shape=ogm_shape,
            env=self.env, level=self.level, mapper=self.mapper, gamma=self.gamma, lr=self.lr,
            steps=self.steps, seed=self.seed, out=str(out), n_steps=self.n_steps,
            n_envs=self.n_envs, n_epochs=self.n_epochs, batch_size=self.batch_size,
            progress_bar=False, track=self.track, tracks_dir=self.tracks_dir,
        )

    def ogm_shape(self) -> Optional[tuple[int, int]]:
        """One grid shape for every track a mapped race-car run meets (its
        training and evaluation tracks), or None when it meets one only."""
        from spikemap.rl import racecar_grid_shape

        if self.env != "racecar" or self.mapper == "none":
            return None
        tracks = list(dict.fromkeys((self.track or "procedural").split(",") + list(self.eval_tracks)))
        return racecar_grid_shape(tracks, self.tracks_dir) if len(tracks) > 1 else None

    def eval_targets(self) -> list[Optional[str]]:
        """Where the run is evaluated: ``[None]`` (its level) or tracks."""
        return list(self.eval_tracks) if self.env == "racecar" else [None]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields (``eval_tracks`` as a list)."""
        d = dataclasses.asdict(self)
        d["eval_tracks"] = list(self.eval_tracks)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "RunSpec":
        """Inverse of :meth:`to_dict`."""
        return cls(**{**d, "eval_tracks": tuple(d.get("eval_tracks", ()))})


@dataclasses.dataclass(frozen=True)
class Experiment:
    """One ``[[experiment]]`` table, validated."""

    name: str
    env: str
    targets: tuple[Any, ...]
    mappers: tuple[str, ...]
    gammas: tuple[float, ...]
    lrs: tuple[float, ...]
    seeds: tuple[int, ...]
    steps: int
    n_envs: int
    n_steps: Optional[int]
    n_epochs: int
    batch_size: int
    eval_episodes: int
    eval_seed: int
    eval_tracks: Any
    random_baseline: bool
    render: bool
    stochastic: bool

    def missing_tracks(self, tracks_dir: Optional[str]) -> list[str]:
        """Race-car tracks this experiment needs that cannot be found."""
        from spikemap.envs.racecar import find_track

        if self.env != "racecar":
            return []
        names = {t for target in self.targets for t in target.split(",")}
        if isinstance(self.eval_tracks, tuple):
            names |= set(self.eval_tracks)
        missing = []
        for t in sorted(names - {"procedural"}):
            try:
                find_track(t, tracks_dir)
            except FileNotFoundError:
                missing.append(t)
        if self.eval_tracks == "all" and tracks_dir is None:
            missing.append("(eval.tracks = 'all' needs a tracks folder)")
        return missing

    def runs(self, tracks_dir: Optional[str]) -> list[RunSpec]:
        """The experiment's runs, training runs first."""
        from spikemap.envs.racecar import available_tracks

        runs = []
        for target in self.targets:
            level = target if self.env == "mars" else None
            track = target if self.env == "racecar" else None
            eval_tracks: tuple[str, ...] = ()
            if self.env == "racecar":
                own = tuple(target.split(","))
                if self.eval_tracks == "all":
                    others = available_tracks(tracks_dir) if tracks_dir else []
                    eval_tracks = own + tuple(t for t in others if t not in own)
                else:
                    eval_tracks = self.eval_tracks or own
            common = dict(
                experiment=self.name, env=self.env, level=level, track=track, steps=self.steps,
                n_envs=self.n_envs, n_steps=self.n_steps, n_epochs=self.n_epochs,
                batch_size=self.batch_size, eval_episodes=self.eval_episodes,
                eval_seed=self.eval_seed, eval_tracks=eval_tracks, tracks_dir=tracks_dir,
            )
            for mapper, gamma, lr, seed in itertools.product(self.mappers, self.gammas, self.lrs,
                                                             self.seeds):
                runs.append(RunSpec(kind="train", mapper=mapper, gamma=gamma, lr=lr, seed=seed,
                                    render=self.render, eval_stochastic=self.stochastic,
                                    **common))
            if self.random_baseline:
                # gamma, lr and seed do not matter to a random policy (its
                # actions are seeded by the evaluation seed).
                runs.append(RunSpec(kind="random", mapper="none", gamma=self.gammas[0],
                                    lr=self.lrs[0], seed=0, render=False, **common))
        return runs


@dataclasses.dataclass(frozen=True)
class Protocol:
    """A parsed protocol file.

    Raises:
        spikemap.InvalidParameterError: when two runs would share a folder.
    """

    name: str
    experiments: tuple[Experiment, ...]
    tracks_dir: Optional[str] = None

    def __post_init__(self) -> None:
        # Checked here, before any sweep folder is made: two runs in one
        # folder would overwrite each other's results.
        paths = [r.path for r in self.runs()]
        if len(set(paths)) != len(paths):
            dup = sorted({p for p in paths if paths.count(p) > 1})
            raise InvalidParameterError(f"runs share folders {dup}: make the experiment grids distinct")

    def runs(self) -> list[RunSpec]:
        """Every run of every experiment whose tracks can be found."""
        return [r for e in self.experiments if not e.missing_tracks(self.tracks_dir)
                for r in e.runs(self.tracks_dir)]

    def skipped(self) -> dict[str, list[str]]:
        """Experiments left out, with the tracks they miss."""
        out = {}
        for e in self.experiments:
            missing = e.missing_tracks(self.tracks_dir)
            if missing:
                out[e.name] = missing
        return out


def load_protocol(path: Union[str, Path], tracks_dir: Optional[str] = None) -> Protocol:
    """Reads a protocol file. The race-car tracks folder is ``tracks_dir``,
    else the file's ``tracks_dir`` (relative to the file's folder), else the
    first folder of ``$SPIKEMAP_TRACKS_DIR``; it is recorded as an absolute
    path, so a sweep resumed from another working directory matches.

    Raises:
        spikemap.InvalidParameterError: for an invalid protocol.
        FileNotFoundError: when the file does not exist.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"protocol {path} does not exist")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise InvalidParameterError(f"{path}: {exc}") from exc
    if tracks_dir is None and data.get("tracks_dir") is not None:
        tracks_dir = str(path.parent / str(data["tracks_dir"]))
    if tracks_dir is None:
        tracks_dir = os.environ.get("SPIKEMAP_TRACKS_DIR", "").split(os.pathsep)[0] or None
    if tracks_dir is not None:
        tracks_dir = str(Path(tracks_dir).resolve())
    data.setdefault("name", path.stem)
    return parse_protocol(data, tracks_dir)


def parse_protocol(data: dict[str, Any], tracks_dir: Optional[str] = None) -> Protocol:
    """A :class:`Protocol` from parsed TOML (see the module docs)."""
    unknown = set(data) - {"name", "description", "tracks_dir", "experiment"}
    if unknown:
        raise InvalidParameterError(f"unknown protocol keys {sorted(unknown)}")
    tables = data.get("experiment")
    if not isinstance(tables, list) or not tables:
        raise InvalidParameterError("a protocol needs at least one [[experiment]] table")
    for i, t in enumerate(tables):
        if not isinstance(t, dict):
            raise InvalidParameterError(f"experiment {i} must be a table, got {t!r}")
    if "name" in data:
        text(data["name"], "the protocol's name")
    experiments = tuple(_experiment(t, i) for i, t in enumerate(tables))
    names = [e.name for e in experiments]
    if len(set(names)) != len(names):
        raise InvalidParameterError(f"experiment names must be unique, got {names}")
    if tracks_dir is None and data.get("tracks_dir") is not None:
        tracks_dir = str(data["tracks_dir"])
    return Protocol(str(data.get("name", "protocol")), experiments, tracks_dir)


def _experiment(t: dict[str, Any], index: int) -> Experiment:
    from spikemap.rl import ENVS, MAPPERS

    where = f"experiment {t.get('name', index)!r}"
    if "name" in t:
        text(t["name"], f"{where}: name")

    def each(read: Callable[[Any, str], Any], key: str, default: list[Any]) -> tuple[Any, ...]:
        return tuple(read(v, f"{where}: {key}") for v in _list(t.get(key, default), where, key))

    unknown = set(t) - _EXPERIMENT_KEYS
    if unknown:
        raise InvalidParameterError(f"{where}: unknown keys {sorted(unknown)}")
    env = t.get("env", "mars")
    if env not in ENVS:
        raise InvalidParameterError(f"{where}: env must be one of {ENVS}, got {env!r}")
    if env == "mars":
        if "tracks" in t:
            raise InvalidParameterError(f"{where}: MarsExplorer takes levels, not tracks")
        targets: tuple[Any, ...] = each(integer, "levels", [1])
        for level in targets:
            if level not in (1, 5, 10):
                raise InvalidParameterError(f"{where}: levels are 1, 5 or 10, got {level}")
    else:
        if "levels" in t:
            raise InvalidParameterError(f"{where}: the race car takes tracks, not levels")
        targets = tuple(
            ",".join(text(x, f"{where}: tracks") for x in v) if isinstance(v, list) else text(v, f"{where}: tracks")
            for v in _list(t.get("tracks", ["procedural"]), where, "tracks")
        )
    mappers = each(text, "mappers", list(DEFAULT_MAPPERS))
    for m in mappers:
        if m not in MAPPERS:
            raise InvalidParameterError(f"{where}: mapper must be one of {MAPPERS}, got {m!r}")
    ev = t.get("eval", {})
    if not isinstance(ev, dict):
        raise InvalidParameterError(f"{where}: eval must be a table")
    unknown = set(ev) - _EVAL_KEYS
    if unknown:
        raise InvalidParameterError(f"{where}: unknown eval keys {sorted(unknown)}")
    given = [k for k in ("episodes", "layouts", "starts") if k in ev]
    if len(given) > 1:
        raise InvalidParameterError(f"{where}: give one of eval.episodes/layouts/starts")
    from spikemap.evaluation import DEFAULT_EPISODES, EVAL_SEED, check_episodes, check_seed

    episodes = (check_episodes(ev[given[0]], f"{where}: eval.{given[0]}") if given
                else DEFAULT_EPISODES[env])
    eval_tracks: Any = ev.get("tracks", ())
    if env != "racecar" and eval_tracks:
        raise InvalidParameterError(f"{where}: eval.tracks applies to the race car only")
    if eval_tracks != "all" and eval_tracks != ():
        eval_tracks = tuple(text(v, f"{where}: eval.tracks") for v in _list(eval_tracks, where, "eval.tracks"))
    exp = Experiment(
        name=str(t.get("name", f"{env}{index}")),
        env=env,
        targets=targets,
        mappers=mappers,
        gammas=each(number, "gammas", list(PAPER_GAMMAS)),
        lrs=each(number, "lrs", list(PAPER_LRS)),
        seeds=each(integer, "seeds", [0]),
        steps=integer(t.get("steps", 100_000), f"{where}: steps"),
        n_envs=integer(t.get("n_envs", 1), f"{where}: n_envs"),
        n_steps=None if t.get("n_steps") is None else integer(t["n_steps"], f"{where}: n_steps"),
        n_epochs=integer(t.get("n_epochs", 10), f"{where}: n_epochs"),
        batch_size=integer(t.get("batch_size", 64), f"{where}: batch_size"),
        eval_episodes=episodes,
        eval_seed=check_seed(ev.get("seed", EVAL_SEED), episodes, f"{where}: eval.seed"),
        eval_tracks=eval_tracks,
        random_baseline=flag(ev.get("random_baseline", True), f"{where}: eval.random_baseline"),
        render=flag(ev.get("render", True), f"{where}: eval.render"),
        stochastic=flag(ev.get("stochastic", False), f"{where}: eval.stochastic"),
    )
    check_folder_name(exp.name, f"{where}: the name")
    # Every run's settings are checked now, not when its turn comes.
    for run in exp.runs(None):
        check_folder_name(run.name, f"{where}: the run folder name")
        if run.kind == "train":
            cfg = run.train_config("-")
            cfg.validate()
            if exp.eval_seed < cfg.seed + cfg.n_envs and cfg.seed < exp.eval_seed + exp.eval_episodes:
                raise InvalidParameterError(
                    f"{where}: eval seeds {exp.eval_seed}.. overlap the training seed {cfg.seed}"
                )
    return exp


def _list(value: Any, where: str, key: str) -> list[Any]:
    if not isinstance(value, (list, tuple)) or not value:
        raise InvalidParameterError(f"{where}: {key} must be a non-empty list, got {value!r}")
    return list(value)
