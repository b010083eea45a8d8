"""PPO training and evaluation on the mapped environments (stable-baselines3).

The paper's policy: a small CNN feature extractor (:class:`PaperCnn`: conv
8 @ 3x3 stride 2, conv 16 @ 2x2 stride 2, flatten, linear 256, ReLU after
each) and an MLP of 4 hidden layers of 64 ReLU units for both the policy and
the value head (:func:`paper_policy_kwargs`).

:func:`train` writes into its output folder::

    config.json     the run's configuration, timing and mean OGM latency
    model.zip       the trained PPO model
    monitor.csv     episode rewards and lengths of all ``n_envs`` envs
                    (stable-baselines3 VecMonitor); a multi-map run writes
                    ``<k>-<track>.monitor.csv`` per training stage instead
    tb/             TensorBoard logs

and :func:`spikemap.evaluation.evaluate` adds one ``eval-*.json`` per
evaluation.

Vectorised training (``n_envs > 1``) steps ``n_envs`` copies of the env, each
with its own mapper, in one process (stable-baselines3's ``DummyVecEnv``);
the rollout per update stays ``n_steps x n_envs`` = :data:`ROLLOUT_BATCH`
unless ``n_steps`` is set.

Example (a tiny run; real runs use 100k steps):
    >>> import tempfile
    >>> from spikemap.rl import TrainConfig, train
    >>> out = tempfile.mkdtemp()
    >>> summary = train(TrainConfig(mapper="none", steps=128, n_steps=32, n_envs=2, out=out,
    ...                             progress_bar=False))
    >>> summary["timesteps"], summary["config"]["n_envs"]
    (128, 2)
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from pathlib import Path
from typing import Any, Callable, Optional, Union

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecMonitor, VecNormalize
from torch import nn

from spikemap._typed import WrongTypeError, flag, integer, number, pair, seed, text
from spikemap.checkpoints import (
    CHECKPOINT_EVERY_S,
    check_checkpoint_every,
    load_checkpoint,
    save_checkpoint,
)
from spikemap.envs.mars import MarsExplorerEnv
from spikemap.envs.racecar import RACECAR_MAPPER_SETTINGS, RaceCarEnv, racecar_policy_kwargs
from spikemap.runfiles import RunFileError, check_folder, read_json, write_atomic
from spikemap.wrappers import MAPPER_NAMES, OccupancyGridObservation

#: Environments `train` can build, by name.
ENVS = ("mars", "racecar")
#: Mapper choices; "none" trains on the env's plain observation.
MAPPERS = ("none", *MAPPER_NAMES)
#: The paper's PPO rollout per update (stable-baselines3's default
#: ``n_steps`` for one env): ``n_steps x n_envs`` keeps it when ``n_steps``
#: is not set.
ROLLOUT_BATCH = 2048
#: The smallest height and width :class:`PaperCnn` takes (its two strided
#: convolutions leave no feature for less).
CNN_MIN_SIDE = 6
#: The most torch or mapper threads a run may ask for (far above any
#: machine's cores; more aborts inside the OpenMP runtime).
MAX_THREADS = 1024


class PaperCnn(BaseFeaturesExtractor):
    """The paper's feature extractor for ``(C, H, W)`` float observations.

    ``H, W >= CNN_MIN_SIDE`` (6: the two strided convolutions need it); 20 x 20 gives
    9 x 9 then 4 x 4 feature maps, 40 x 40 gives 19 x 19 then 9 x 9.

    Without padding (the paper states none, and PyTorch pads nothing by
    default) the strided convolutions drop the trailing rows and columns
    their strides do not reach (:func:`cnn_blind_cells`): on 20 x 20, rows
    and columns 17-19 never reach the features, so the policy cannot see
    the agent, or an obstacle, there. ``padding=1`` on the first
    convolution makes every cell visible (20 x 20 gives 10 x 10, 5 x 5).

    Example:
        >>> import torch
        >>> from gymnasium import spaces
        >>> net = PaperCnn(spaces.Box(0, 1, (1, 40, 40)))
        >>> net(torch.zeros(2, 1, 40, 40)).shape
        torch.Size([2, 256])
    """

    def __init__(
        self, observation_space: spaces.Box, features_dim: int = 256, padding: int = 0
    ) -> None:
        if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 3:
            raise ValueError(
                f"PaperCnn needs a (C, H, W) Box observation space, got {observation_space}"
            )
        c, h, w = observation_space.shape
        if min(h, w) < CNN_MIN_SIDE:
            raise ValueError(f"PaperCnn needs H, W >= {CNN_MIN_SIDE}, got {h} x {w}")
        super().__init__(observation_space, features_dim)
        self.cnn = nn.Sequential(
            nn.Conv2d(c, 8, kernel_size=3, stride=2, padding=padding),
            nn.ReLU(),
            nn.Conv2d(8, 16, kernel_size=2, stride=2),
            nn.ReLU(),
            nn.Flatten(),
        )
        with torch.no_grad():
            n_flat = self.cnn(torch.zeros(1, c, h, w)).shape[1]
        self.linear = nn.Sequential(nn.Linear(n_flat, features_dim), nn.ReLU())

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        """Features ``(batch, features_dim)``."""
        return self.linear(self.cnn(observations))


def cnn_blind_cells(n: int, padding: int = 0) -> int:
    """How many trailing rows (and columns) of an ``n x n`` input
    :class:`PaperCnn` never reads.

    Example:
        >>> cnn_blind_cells(20), cnn_blind_cells(20, padding=1)
        (3, 0)
    """
    n1 = (n + 2 * padding - 3) // 2 + 1  # first conv: 3x3, stride 2
    n2 = (n1 - 2) // 2 + 1  # second conv: 2x2, stride 2
    last_read = 2 * (2 * (n2 - 1) + 1) + 2 - padding  # last input index reached
    return max(0, n - 1 - last_read)


def paper_policy_kwargs(cnn_padding: int = 0) -> dict[str, Any]:
    """``policy_kwargs`` for PPO's ``"CnnPolicy"`` with the paper's network.
    Images are not rescaled: the observations are already in [0, 1]."""
    return {
        "features_extractor_class": PaperCnn,
        "features_extractor_kwargs": {"features_dim": 256, "padding": cnn_padding},
        "net_arch": {"pi": [64] * 4, "vf": [64] * 4},
        "activation_fn": nn.ReLU,
        "normalize_images": False,
    }


@dataclasses.dataclass
class TrainConfig:
    """Settings of one training run (PPO defaults of stable-baselines3
    except where the paper fixes a value)."""

    env: str = "mars"
    level: Optional[int] = 1
    size: Optional[int] = None
    mapper: str = "vsa"
    gamma: float = 0.99
    lr: float = 3e-4
    # PPO steps (per stage); SB3 ends a run at the end of a rollout, so it
    # trains a whole number of rollouts (n_steps x n_envs) of at least this.
    steps: int = 100_000
    seed: int = 0
    out: str = "runs/default"
    # Rollout steps per env and update; None = ROLLOUT_BATCH // n_envs.
    n_steps: Optional[int] = None
    # Envs stepped together (each with its own mapper).
    n_envs: int = 1
    batch_size: int = 64
    n_epochs: int = 10
    # One thread: the paper's network is tiny, and on a 2-core machine the
    # env and mapper need the other core more than torch does.
    torch_threads: int = 1
    # The mappers parallelise over rayon's global pool; on 2 cores its idle
    # threads would spin against torch. Applied through RAYON_NUM_THREADS
    # (unless already set) before the first mapper work in the process.
    mapper_threads: int = 1
    progress_bar: bool = True
    mapper_kwargs: dict[str, Any] = dataclasses.field(default_factory=dict)
    # Race car only: the track (None = the procedural track) and where bare
    # track names are looked up (see spikemap.envs.racecar.find_track).
    # Several comma-separated tracks train sequentially (multi-map
    # training), ``steps`` on each.
    track: Optional[str] = None
    tracks_dir: Optional[str] = None
    # (nx, ny) of the grid the policy sees (None: the mapper's own). A run
    # that meets several race tracks needs one shape for all of them; see
    # OccupancyGridObservation's obs_shape.
    ogm_shape: Optional[tuple[int, int]] = None

    # Learning knobs beyond the paper's stated protocol (the defaults are the
    # paper's: SB3 PPO defaults, unpadded CNN, raw rewards, the env's
    # defaults); benches/learning.py measures what each one changes.
    #: Extra keyword arguments for SB3's PPO (e.g. ``ent_coef``).
    ppo_kwargs: dict[str, Any] = dataclasses.field(default_factory=dict)
    #: Extra keyword arguments for the MarsExplorer env (e.g. ``max_steps``).
    env_kwargs: dict[str, Any] = dataclasses.field(default_factory=dict)
    #: Padding of the CNN's first convolution (see :class:`PaperCnn`).
    cnn_padding: int = 0
    #: Scale rewards by a running estimate of the return's std
    #: (SB3 ``VecNormalize(norm_obs=False)``); monitor.csv stays unscaled.
    normalize_reward: bool = False

    def validate(self) -> None:
        """Raises :class:`spikemap.InvalidParameterError` for bad values,
        also for values of the wrong type (``steps=1.5``, ``seed=None``),
        which are refused rather than converted. Values of the right kind
        but another Python type (numpy integers and floats) are stored as
        plain ``int`` / ``float``, so that everything downstream (JSON,
        stable-baselines3) takes them."""
        from spikemap import InvalidParameterError

        self._check_types()
        if self.env not in ENVS:
            raise InvalidParameterError(f"env must be one of {ENVS}, got {self.env!r}")
        if self.mapper not in MAPPERS:
            raise InvalidParameterError(f"mapper must be one of {MAPPERS}, got {self.mapper!r}")
        if not 0.0 < self.gamma <= 1.0:
            raise InvalidParameterError(f"gamma must be in (0, 1], got {self.gamma}")
        if not self.lr > 0.0:
            raise InvalidParameterError(f"lr must be > 0, got {self.lr}")
        if self.n_steps is not None and self.n_steps < 1:
            raise InvalidParameterError(f"n_steps must be >= 1, got {self.n_steps}")
        if self.n_envs > ROLLOUT_BATCH:
            raise InvalidParameterError(f"n_envs must be <= {ROLLOUT_BATCH}, got {self.n_envs}")
        if self.env != "racecar" and self.track is not None:
            raise InvalidParameterError("track applies to env='racecar' only")
        if self.track is not None and not all(self.tracks()):
            raise InvalidParameterError(f"empty track name in {self.track!r}")
        for name in ("steps", "n_envs", "batch_size", "n_epochs", "torch_threads",
                     "mapper_threads"):
            if getattr(self, name) < 1:
                raise InvalidParameterError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("torch_threads", "mapper_threads"):
            if getattr(self, name) > MAX_THREADS:
                raise InvalidParameterError(
                    f"{name} must be <= {MAX_THREADS}, got {getattr(self, name)}")
        seed(self.seed, "seed")
        # PPO seeds env i with seed + i: the last one must be a seed too.
        seed(self.seed + self.n_envs - 1, "seed + n_envs - 1")
        if self.env == "mars":
            # The policy's CNN sees the mapper's grid (ogm_shape when set) or
            # the env's own size x size observation; the paper's levels are
            # large enough.
            shape = self.ogm_shape if self.mapper != "none" and self.ogm_shape else None
            if shape is None and self.size is not None:
                shape = (self.size, self.size)
            if shape is not None and min(shape) < CNN_MIN_SIDE:
                what = "ogm_shape" if self.mapper != "none" and self.ogm_shape else "size"
                raise InvalidParameterError(
                    f"{what} must be at least {CNN_MIN_SIDE} cells per side for the policy's "
                    f"CNN, got {shape[0]} x {shape[1]}")
        reserved = {"policy", "env", "learning_rate", "gamma", "n_steps", "batch_size",
                    "n_epochs", "seed", "policy_kwargs", "tensorboard_log", "device", "verbose"}
        if reserved & set(self.ppo_kwargs):
            raise InvalidParameterError(
                f"ppo_kwargs may not set {sorted(reserved & set(self.ppo_kwargs))}: "
                "TrainConfig has its own fields for them"
            )
        # SB3's PPO asserts these when it normalises advantages (its
        # default): refused here as a typed error before anything is made.
        if self.ppo_kwargs.get("normalize_advantage", True):
            if self.batch_size < 2:
                raise InvalidParameterError(
                    f"batch_size must be >= 2 (advantages are normalised per batch), got {self.batch_size}"
                )
            if self.rollout_steps() * self.n_envs < 2:
                raise InvalidParameterError(
                    f"n_steps x n_envs must be >= 2, got {self.rollout_steps()} x {self.n_envs}"
                )
        if self.cnn_padding not in (0, 1):
            raise InvalidParameterError(f"cnn_padding must be 0 or 1, got {self.cnn_padding}")

    def _check_types(self) -> None:
        """Checks each field's type and stores it as its plain Python
        value (the readers' result)."""
        for name in ("steps", "n_envs", "batch_size", "n_epochs", "torch_threads",
                     "mapper_threads", "cnn_padding"):
            setattr(self, name, integer(getattr(self, name), name))
        self.seed = integer(self.seed, "seed")
        for name in ("level", "size", "n_steps"):
            if getattr(self, name) is not None:
                setattr(self, name, integer(getattr(self, name), name))
        for name in ("gamma", "lr"):
            setattr(self, name, number(getattr(self, name), name))
        for name in ("progress_bar", "normalize_reward"):
            setattr(self, name, flag(getattr(self, name), name))
        for name in ("env", "mapper"):
            text(getattr(self, name), name)
        for name in ("track", "tracks_dir"):
            if getattr(self, name) is not None:
                text(getattr(self, name), name)
        if not isinstance(self.out, (str, os.PathLike)):
            raise WrongTypeError(f"out must be a path, got {self.out!r}")
        for name in ("mapper_kwargs", "ppo_kwargs", "env_kwargs"):
            if not isinstance(getattr(self, name), dict):
                raise WrongTypeError(f"{name} must be a dict, got {getattr(self, name)!r}")
        if self.ogm_shape is not None:
            self.ogm_shape = pair(self.ogm_shape, "ogm_shape")

    def rollout_steps(self) -> int:
        """PPO's ``n_steps`` (per env): as set, else ``ROLLOUT_BATCH // n_envs``."""
        return self.n_steps if self.n_steps is not None else max(ROLLOUT_BATCH // self.n_envs, 1)

    def tracks(self) -> list[Optional[str]]:
        """The training stages: ``[None]`` (MarsExplorer, or the procedural
        track) or the race-car tracks in training order."""
        if self.track is None:
            return [None]
        return [t.strip() for t in self.track.split(",")]

    def training_seeds(self) -> range:
        """Env reset seeds training draws from (PPO seeds env ``i`` with
        ``seed + i``); evaluations must use others."""
        return range(self.seed, self.seed + self.n_envs)


def check_outputs(config: TrainConfig, checkpoint_dir: Optional[Union[str, Path]] = None) -> None:
    """Raises :class:`spikemap.InvalidParameterError` unless :func:`train`
    can write ``config.out`` and ``checkpoint_dir``: a path that is (or is
    inside) a file, or a run folder that already holds a finished run
    (its ``config.json``), which training would overwrite. A folder with
    no ``config.json`` (new, empty, or a killed run's) is fine: a killed
    run resumed from its checkpoints writes it only at the end."""
    from spikemap import InvalidParameterError

    check_folder(config.out, "out")
    if checkpoint_dir is not None:
        check_folder(checkpoint_dir, "checkpoint_dir")
    if (Path(config.out) / "config.json").exists():
        raise InvalidParameterError(
            f"out={config.out} holds a finished run (config.json): training would overwrite it; "
            "choose another folder, or remove it to train it again")


def make_env(config: TrainConfig, track: Optional[str] = None, **env_kwargs: Any) -> gym.Env:
    """The env of a run: MarsExplorer at the configured level/size (or the
    race car), wrapped with the mapper unless ``mapper == "none"``.

    For the race car, ``track`` overrides the configured one (default: the
    first training track) and ``env_kwargs`` go to
    :class:`~spikemap.envs.racecar.RaceCarEnv`; MarsExplorer passes them to
    :class:`~spikemap.envs.mars.MarsExplorerEnv`."""
    config.validate()
    env: gym.Env
    if config.env == "racecar":
        # The race car's mapper settings differ from MarsExplorer's; the
        # mapper is built here so the wrapper's (MarsExplorer) defaults do
        # not mix in.
        track = track if track is not None else config.tracks()[0]
        env = RaceCarEnv(track, tracks_dir=config.tracks_dir, **env_kwargs)
        if config.mapper != "none":
            from spikemap import make_mapper

            kwargs = {**RACECAR_MAPPER_SETTINGS.get(config.mapper, {}), **config.mapper_kwargs}
            mapper = make_mapper(config.mapper, env.world_bounds, env.map_resolution, **kwargs)
            env = OccupancyGridObservation(env, mapper, obs_shape=config.ogm_shape)
    else:
        level = None if config.size is not None else config.level
        env = MarsExplorerEnv(level=level, size=config.size, **{**config.env_kwargs, **env_kwargs})
        if config.mapper != "none":
            env = OccupancyGridObservation(env, config.mapper, obs_shape=config.ogm_shape,
                                           **config.mapper_kwargs)
    return env


def make_vec_env(
    config: TrainConfig, monitor_file: Optional[Union[str, Path]] = None,
    track: Optional[str] = None, envs: Optional[list[gym.Env]] = None,
) -> VecEnv:
    """``config.n_envs`` envs of :func:`make_env` (each with its own mapper)
    stepped in this process, inside a VecMonitor writing ``monitor_file``
    when given. PPO seeds env ``i`` with ``config.seed + i``. ``envs``
    (a checkpoint's, mid-episode) are used instead of new ones."""
    if envs is not None and len(envs) != config.n_envs:
        raise ValueError(f"{len(envs)} envs given for n_envs={config.n_envs}")
    makers: list[Callable[[], gym.Env]] = (
        [lambda e=e: e for e in envs] if envs is not None  # type: ignore[misc]
        else [lambda: make_env(config, track=track) for _ in range(config.n_envs)])
    vec_env: VecEnv = DummyVecEnv(makers)
    if monitor_file is not None:
        vec_env = VecMonitor(vec_env, str(monitor_file))
    return vec_env


def mapper_wrapper(env: gym.Env) -> Optional[OccupancyGridObservation]:
    """The :class:`OccupancyGridObservation` inside ``env``, or None."""
    while isinstance(env, gym.Wrapper):
        if isinstance(env, OccupancyGridObservation):
            return env
        env = env.env
    return None


def _ogm_stats(vec_env: VecEnv) -> dict[str, Any]:
    """Mapper latency (mean and sd per update, seconds) and memory over the
    envs of ``vec_env``; ``None`` values without a mapper."""
    wrappers = [mapper_wrapper(e) for e in vec_env.unwrapped.envs]  # type: ignore[attr-defined]
    wrappers = [w for w in wrappers if w is not None]
    n = sum(w.ogm_updates for w in wrappers)
    if not wrappers or n == 0:
        return {"ogm_mean_latency_s": None, "ogm_latency_sd_s": None, "ogm_updates": 0,
                "ogm_memory_bytes": None}
    total = sum(w.ogm_total_latency_s for w in wrappers)
    total_sq = sum(w.ogm_total_sq_latency_s for w in wrappers)
    mean = total / n
    return {
        "ogm_mean_latency_s": mean,
        "ogm_latency_sd_s": float(np.sqrt(max(total_sq / n - mean * mean, 0.0))),
        "ogm_updates": n,
        # One mapper's memory: the per-agent figure the paper reports.
        "ogm_memory_bytes": int(wrappers[0].mapper.memory_bytes()),
    }


def _monitor_rewards(path: Path) -> list[float]:
    """Episode rewards from a (Vec)Monitor CSV."""
    lines = path.read_text().splitlines()[2:] if path.exists() else []
    return [float(line.split(",")[0]) for line in lines if line]


def monitor_files(config: TrainConfig, out: Union[str, Path]) -> list[Path]:
    """The monitor CSV of each training stage of a run, in training order."""
    stages = config.tracks()
    if len(stages) == 1:
        return [Path(out) / "monitor.csv"]
    return [Path(out) / f"{k}-{Path(str(t)).stem}.monitor.csv" for k, t in enumerate(stages)]


class Checkpointer(BaseCallback):
    """Saves a checkpoint at the start of a rollout once ``every_s`` seconds
    have passed since the last one (between two updates, where the run's
    state is whole). ``context`` supplies what the model does not know:
    ``stage``, ``monitor_files``, ``earlier_ogm``, ``resumes``,
    ``total_timesteps``, and the wall and CPU seconds of earlier processes
    (``wall_before_s``, ``cpu_before_s``) with this process's start
    (``wall_start``, ``cpu_start``)."""

    def __init__(self, folder: Union[str, Path], config: dict[str, Any], every_s: float,
                 context: dict[str, Any]) -> None:
        super().__init__()
        self.folder = Path(folder)
        self.config = config
        self.every_s = every_s
        self.context = context
        self._last = time.perf_counter()
        self._rollouts = 0

    def _on_rollout_start(self) -> None:
        self._rollouts += 1
        if self._rollouts == 1 or time.perf_counter() - self._last < self.every_s:
            # A learn() call's first rollout starts where the run (or its
            # stage) began or resumed: nothing new to save.
            return
        c = self.context
        save_checkpoint(
            self.folder, self.model, self.config, c["stage"], c["monitor_files"],
            wall_s=c["wall_before_s"] + time.perf_counter() - c["wall_start"],
            cpu_s=c["cpu_before_s"] + time.process_time() - c["cpu_start"],
            earlier_ogm=c["earlier_ogm"], resumes=c["resumes"],
            total_timesteps=c["total_timesteps"],
            segment_versions=[*c["earlier_versions"], _versions()],
        )
        self._last = time.perf_counter()

    def _on_step(self) -> bool:
        return True


def train(
    config: TrainConfig,
    checkpoint_dir: Optional[Union[str, Path]] = None,
    checkpoint_every_s: Optional[float] = None,
) -> dict[str, Any]:
    """Trains PPO as configured and writes the run folder (see the module
    docs). Returns the summary also written to ``config.json``.

    With ``checkpoint_dir``, the run saves a checkpoint there every
    ``checkpoint_every_s`` seconds (default
    :data:`spikemap.checkpoints.CHECKPOINT_EVERY_S`) and, when the folder
    holds one of the same configuration, goes on from it: the result equals
    that of a run never stopped (see :mod:`spikemap.checkpoints`). The
    checkpoint is left in place; the caller removes it once the run's
    results are stored.

    The run folder is created only once the configuration is valid and the
    env of every training stage (track files, mapper settings) can be built.

    Raises:
        spikemap.InvalidParameterError: for an invalid configuration, and
            for an output folder :func:`check_outputs` refuses (one that
            holds a finished run, or a file).
        spikemap.checkpoints.CheckpointError: when ``checkpoint_dir`` holds
            a checkpoint of another configuration.
    """
    config.validate()
    check_outputs(config, checkpoint_dir)
    check_checkpoint_every(checkpoint_every_s)
    _set_threads(config)
    stages = config.tracks()
    ckpt = load_checkpoint(checkpoint_dir, config) if checkpoint_dir is not None else None
    for track in stages:
        make_env(config, track=track).close()
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    monitors = monitor_files(config, out)

    def stage_env(monitor: Path, track: Optional[str], envs: Optional[list[gym.Env]] = None) -> Any:
        v: Any = make_vec_env(config, monitor, track, envs=envs)
        if config.normalize_reward:
            v = VecNormalize(v, norm_obs=False, norm_reward=True, gamma=config.gamma)
        return v

    first = ckpt.stage if ckpt is not None else 0
    if ckpt is not None:
        # The monitor rows up to the checkpoint, earlier stages' files whole.
        for m in monitors[:first]:
            m.write_text(ckpt.monitor_texts[m.name])
    vec_env = stage_env(monitors[first], stages[first], ckpt.envs if ckpt is not None else None)
    # MarsExplorer: the paper's CNN over the grid; race car: the paper's
    # multi-input MLP over lidar, pose, velocity (and the grid).
    racecar = config.env == "racecar"
    if ckpt is not None:
        _restore_monitor_text(vec_env, ckpt.monitor_texts.get(monitors[first].name, ""))
        model = ckpt.restore_model(vec_env, tensorboard_log=str(out / "tb"))
    else:
        model = PPO(
            "MultiInputPolicy" if racecar else "CnnPolicy",
            vec_env,
            learning_rate=config.lr,
            gamma=config.gamma,
            n_steps=config.rollout_steps(),
            batch_size=config.batch_size,
            n_epochs=config.n_epochs,
            seed=config.seed,
            policy_kwargs=(racecar_policy_kwargs() if racecar
                           else paper_policy_kwargs(config.cnn_padding)),
            tensorboard_log=str(out / "tb"),
            device="cpu",
            verbose=0,
            **config.ppo_kwargs,
        )
    start, start_cpu = time.perf_counter(), time.process_time()
    batch = config.rollout_steps() * config.n_envs
    context: dict[str, Any] = {
        "stage": first, "monitor_files": monitors[:first + 1],
        "earlier_ogm": list(ckpt.earlier_ogm) if ckpt is not None else [],
        "resumes": [*ckpt.resumes, ckpt.timesteps] if ckpt is not None else [],
        "earlier_versions": list(ckpt.segment_versions) if ckpt is not None else [],
        "wall_before_s": ckpt.wall_s if ckpt is not None else 0.0,
        "cpu_before_s": ckpt.cpu_s if ckpt is not None else 0.0,
        "wall_start": start, "cpu_start": start_cpu,
        # PPO trains whole rollouts: each stage ends at the first multiple
        # of the rollout batch at or past `steps`.
        "total_timesteps": len(stages) * -(-config.steps // batch) * batch,
    }
    ogm: list[dict[str, Any]] = context["earlier_ogm"]
    config_dict = dataclasses.asdict(config)
    for k in range(first, len(stages)):
        if k > first:
            # Multi-map training: the same model goes on to the next track.
            ogm.append(_ogm_stats(vec_env))
            vec_env.close()
            vec_env = stage_env(monitors[k], stages[k])
            # Seeded as PPO seeds the first stage's envs (env i: seed + i):
            # an unseeded reset would draw the starts from OS entropy.
            vec_env.seed(config.seed)
            model.set_env(vec_env)
            context.update(stage=k, monitor_files=monitors[:k + 1])
        callback = None
        if checkpoint_dir is not None:
            every = CHECKPOINT_EVERY_S if checkpoint_every_s is None else checkpoint_every_s
            callback = Checkpointer(checkpoint_dir, config_dict, every, context)
        if ckpt is not None and k == first:
            # The stage goes on to the timestep target it had.
            steps, reset = ckpt.stage_total_timesteps - model.num_timesteps, False
        else:
            steps, reset = config.steps, k == 0
        model.learn(total_timesteps=steps, progress_bar=config.progress_bar,
                    tb_log_name="ppo", reset_num_timesteps=reset, callback=callback)
    wall = context["wall_before_s"] + time.perf_counter() - start
    cpu = context["cpu_before_s"] + time.process_time() - start_cpu
    model.save(out / "model.zip")
    ogm.append(_ogm_stats(vec_env))
    vec_env.close()
    episodes = [r for m in monitors for r in _monitor_rewards(m)]
    summary = {
        "config": config_dict,
        "timesteps": int(model.num_timesteps),
        "train_seconds": wall,
        # Timesteps of the checkpoints this run was resumed from (empty for
        # a run trained in one go).
        "resumed_at_timesteps": context["resumes"],
        # CPU time of this process: less sensitive than wall time to other
        # load on a shared machine.
        "train_cpu_seconds": cpu,
        "steps_per_second": model.num_timesteps / wall if wall > 0 else None,
        "episodes": len(episodes),
        "mean_episode_reward": float(np.mean(episodes)) if episodes else None,
        # The last (or only) training stage's mapper figures.
        **ogm[-1],
        "n_steps": config.rollout_steps(),
        "monitor_files": [m.name for m in monitors],
        # The end of training (SB3's ep_rew_mean window); the eval on unseen
        # layouts (spikemap.evaluation) is the figure to compare with the paper.
        "mean_last_100_episode_reward": float(np.mean(episodes[-100:])) if episodes else None,
        "versions": _versions(),
        # The versions of the processes that trained before the checkpoints
        # this run was resumed from (one per resume; empty when trained in
        # one go or resumed from a checkpoint that did not keep them).
        "resumed_versions": context["earlier_versions"],
    }
    write_atomic(out / "config.json", json.dumps(summary, indent=2))
    return summary


def _restore_monitor_text(vec_env: VecEnv, text: str) -> None:
    """Replaces what the new VecMonitor wrote into its file (a fresh header)
    by the rows up to the checkpoint; later rows append to them."""
    v: Any = vec_env
    while not isinstance(v, VecMonitor):
        v = v.venv
    if v.results_writer is not None and text:
        fh = v.results_writer.file_handler
        fh.seek(0)
        fh.truncate()
        fh.write(text)
        fh.flush()


def _set_threads(config: TrainConfig) -> None:
    torch.set_num_threads(config.torch_threads)
    os.environ.setdefault("RAYON_NUM_THREADS", str(config.mapper_threads))


def _versions() -> dict[str, Optional[str]]:
    import stable_baselines3

    import spikemap

    return {
        "spikemap": spikemap.__version__,
        # The version string does not change between commits; the commit
        # does (None outside a git checkout, "+dirty" with local changes).
        # It is the commit this process imported: a checkout that changes
        # while a run trains does not change the code that runs.
        "spikemap_commit": _LOADED_COMMIT,
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
        "gymnasium": gym.__version__,
    }


def _source_commit(folder: Path) -> Optional[str]:
    import subprocess

    try:
        head = subprocess.run(["git", "-C", str(folder), "rev-parse", "HEAD"], capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
        # Changes to the code (Python, Rust, models), not to results.
        dirty = subprocess.run(["git", "-C", str(folder), "status", "--porcelain",
                                "--untracked-files=no", "--", ":/python", ":/src", ":/neurons"],
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return head + ("+dirty" if dirty else "")


def load_run_config(run: Union[str, Path]) -> TrainConfig:
    """The :class:`TrainConfig` a run folder was trained with.

    Raises:
        FileNotFoundError: when ``run`` has no ``config.json``.
        spikemap.runfiles.RunFileError: when it does not parse, holds no
            training settings this version knows, or a setting of the wrong
            type or an invalid value.
    """
    path = Path(run) / "config.json"
    if not path.is_file():
        raise FileNotFoundError(f"{run} is not a run folder (no config.json from `spikemap train`)")
    summary = read_json(path)
    config = summary.get("config") if isinstance(summary, dict) else None
    if not isinstance(config, dict):
        raise RunFileError(f"{path} holds no `config` table of training settings: not a `spikemap train` run")
    if isinstance(config.get("ogm_shape"), list):
        config["ogm_shape"] = tuple(config["ogm_shape"])
    unknown = sorted(set(config) - {f.name for f in dataclasses.fields(TrainConfig)})
    if unknown:
        raise RunFileError(f"{path}: unknown training settings {unknown} (a run of another spikemap version?)")
    loaded = TrainConfig(**config)
    from spikemap import InvalidParameterError

    try:
        # Every setting, not only its type: an edited `env` or `mapper`
        # would otherwise fail deep inside an evaluation.
        loaded.validate()
    except InvalidParameterError as exc:
        raise RunFileError(f"{path}: {exc} (the file was edited or damaged)") from None
    return loaded


def racecar_grid_shape(tracks: list[str], tracks_dir: Optional[str] = None,
                       resolution: float = 1.0) -> tuple[int, int]:
    """The smallest grid shape holding the occupancy grid of every track in
    ``tracks`` (the ``ogm_shape`` of a run that meets them all)."""
    shapes = []
    for t in tracks:
        x0, x1, y0, y1 = RaceCarEnv(t, tracks_dir=tracks_dir, map_resolution=resolution).world_bounds
        shapes.append((int(round((x1 - x0) / resolution)), int(round((y1 - y0) / resolution))))
    return max(s[0] for s in shapes), max(s[1] for s in shapes)


#: :func:`episode_ending` values that are invalid moves.
INVALID_ENDINGS = ("collision", "off_map")


def episode_ending(terminated: bool, info: dict[str, Any]) -> str:
    """How an episode ended, from its last step: ``"collision"``,
    ``"off_map"`` (a MarsExplorer move off the map), ``"goal"`` (terminated
    otherwise: coverage reached, or the race car's laps), or
    ``"truncated"`` (the step limit)."""
    if info.get("collision"):
        return "collision"
    if info.get("out_of_bounds"):
        return "off_map"
    return "goal" if terminated else "truncated"


#: The commit of the spikemap source this process imported (see
#: ``_versions``); read once, at import.
_LOADED_COMMIT = _source_commit(Path(__file__).resolve().parent)
