"""PPO training and evaluation on the mapped environments (stable-baselines3).

The paper's policy: a small CNN feature extractor (:class:`PaperCnn`: conv
8 @ 3x3 stride 2, conv 16 @ 2x2 stride 2, flatten, linear 256, ReLU after
each) and an MLP of 4 hidden layers of 64 ReLU units for both the policy and
the value head (:func:`paper_policy_kwargs`).

:func:`train` writes into its output folder::

    config.json     the run's configuration, timing and mean OGM latency
    model.zip       the trained PPO model
    monitor.csv     episode rewards and lengths (stable-baselines3 Monitor)
    tb/             TensorBoard logs

and :func:`evaluate` adds ``eval.json`` (mean and std reward on unseen
layouts).

Example (a tiny run; real runs use 100k steps):
    >>> import tempfile
    >>> from spikemap.rl import TrainConfig, train, evaluate
    >>> out = tempfile.mkdtemp()
    >>> summary = train(TrainConfig(mapper="none", steps=128, n_steps=64, out=out,
    ...                             progress_bar=False))
    >>> result = evaluate(out, layouts=2, seed=1000)
    >>> result["layouts"], len(result["rewards"])
    (2, 2)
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
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize
from torch import nn

from spikemap.envs.mars import MarsExplorerEnv
from spikemap.envs.racecar import RACECAR_MAPPER_SETTINGS, RaceCarEnv, racecar_policy_kwargs
from spikemap.wrappers import MAPPER_NAMES, OccupancyGridObservation

#: Environments `train` can build, by name.
ENVS = ("mars", "racecar")
#: Mapper choices; "none" trains on the env's plain observation.
MAPPERS = ("none", *MAPPER_NAMES)


class PaperCnn(BaseFeaturesExtractor):
    """The paper's feature extractor for ``(C, H, W)`` float observations.

    ``H, W >= 6`` (the two strided convolutions need it); 20 x 20 gives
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
        if min(h, w) < 6:
            raise ValueError(f"PaperCnn needs H, W >= 6, got {h} x {w}")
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
    steps: int = 100_000
    seed: int = 0
    out: str = "runs/default"
    n_steps: int = 2048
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
    track: Optional[str] = None
    tracks_dir: Optional[str] = None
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
        """Raises :class:`spikemap.InvalidParameterError` for bad values."""
        from spikemap import InvalidParameterError

        if self.env not in ENVS:
            raise InvalidParameterError(f"env must be one of {ENVS}, got {self.env!r}")
        if self.mapper not in MAPPERS:
            raise InvalidParameterError(f"mapper must be one of {MAPPERS}, got {self.mapper!r}")
        if not 0.0 < self.gamma <= 1.0:
            raise InvalidParameterError(f"gamma must be in (0, 1], got {self.gamma}")
        if not self.lr > 0.0:
            raise InvalidParameterError(f"lr must be > 0, got {self.lr}")
        for name in ("steps", "n_steps", "batch_size", "n_epochs", "torch_threads",
                     "mapper_threads"):
            if getattr(self, name) < 1:
                raise InvalidParameterError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.seed < 0:
            raise InvalidParameterError(f"seed must be >= 0, got {self.seed}")
        reserved = {"policy", "env", "learning_rate", "gamma", "n_steps", "batch_size",
                    "n_epochs", "seed", "policy_kwargs", "tensorboard_log", "device", "verbose"}
        if reserved & set(self.ppo_kwargs):
            raise InvalidParameterError(
                f"ppo_kwargs may not set {sorted(reserved & set(self.ppo_kwargs))}: "
                "TrainConfig has its own fields for them"
            )
        if self.cnn_padding not in (0, 1):
            raise InvalidParameterError(f"cnn_padding must be 0 or 1, got {self.cnn_padding}")


def make_env(
    config: TrainConfig, monitor_dir: Optional[Union[str, Path]] = None
) -> gym.Env:
    """The env of a run: MarsExplorer at the configured level/size, wrapped
    with the mapper unless ``mapper == "none"``, inside a Monitor when
    ``monitor_dir`` is given (it writes ``monitor_dir/monitor.csv``)."""
    config.validate()
    env: gym.Env
    if config.env == "racecar":
        # The race car's mapper settings differ from MarsExplorer's; the
        # mapper is built here so the wrapper's (MarsExplorer) defaults do
        # not mix in.
        env = RaceCarEnv(config.track, tracks_dir=config.tracks_dir)
        if config.mapper != "none":
            from spikemap import make_mapper

            kwargs = {**RACECAR_MAPPER_SETTINGS.get(config.mapper, {}), **config.mapper_kwargs}
            mapper = make_mapper(config.mapper, env.world_bounds, env.map_resolution, **kwargs)
            env = OccupancyGridObservation(env, mapper)
    else:
        level = None if config.size is not None else config.level
        env = MarsExplorerEnv(level=level, size=config.size, **config.env_kwargs)
        if config.mapper != "none":
            env = OccupancyGridObservation(env, config.mapper, **config.mapper_kwargs)
    if monitor_dir is not None:
        env = Monitor(env, str(monitor_dir))
    return env


def _find_wrapper(env: gym.Env) -> Optional[OccupancyGridObservation]:
    while isinstance(env, gym.Wrapper):
        if isinstance(env, OccupancyGridObservation):
            return env
        env = env.env
    return None


def train(config: TrainConfig) -> dict[str, Any]:
    """Trains PPO as configured and writes the run folder (see the module
    docs). Returns the summary also written to ``config.json``."""
    config.validate()
    _set_threads(config)
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    env = make_env(config, monitor_dir=out)
    vec_env: Any = DummyVecEnv([lambda: env])
    if config.normalize_reward:
        vec_env = VecNormalize(vec_env, norm_obs=False, norm_reward=True, gamma=config.gamma)
    # MarsExplorer: the paper's CNN over the grid; race car: the paper's
    # multi-input MLP over lidar, pose, velocity (and the grid).
    racecar = config.env == "racecar"
    model = PPO(
        "MultiInputPolicy" if racecar else "CnnPolicy",
        vec_env,
        learning_rate=config.lr,
        gamma=config.gamma,
        n_steps=config.n_steps,
        batch_size=config.batch_size,
        n_epochs=config.n_epochs,
        seed=config.seed,
        policy_kwargs=racecar_policy_kwargs() if racecar else paper_policy_kwargs(config.cnn_padding),
        tensorboard_log=str(out / "tb"),
        device="cpu",
        verbose=0,
        **config.ppo_kwargs,
    )
    start, start_cpu = time.perf_counter(), time.process_time()
    model.learn(total_timesteps=config.steps, progress_bar=config.progress_bar, tb_log_name="ppo")
    wall = time.perf_counter() - start
    cpu = time.process_time() - start_cpu
    model.save(out / "model.zip")
    wrapper = _find_wrapper(env)
    episodes = [float(r) for r in env.get_episode_rewards()] if isinstance(env, Monitor) else []
    vec_env.close()
    summary = {
        "config": dataclasses.asdict(config),
        "timesteps": int(model.num_timesteps),
        "train_seconds": wall,
        # CPU time of this process: less sensitive than wall time to other
        # load on a shared machine.
        "train_cpu_seconds": cpu,
        "steps_per_second": model.num_timesteps / wall if wall > 0 else None,
        "episodes": len(episodes),
        "mean_episode_reward": float(np.mean(episodes)) if episodes else None,
        # The end of training (SB3's ep_rew_mean window); the eval on unseen
        # layouts (evaluate) is the figure to compare with the paper.
        "mean_last_100_episode_reward": float(np.mean(episodes[-100:])) if episodes else None,
        "ogm_mean_latency_s": wrapper.ogm_mean_latency_s if wrapper else None,
        "ogm_updates": wrapper.ogm_updates if wrapper else 0,
        "ogm_memory_bytes": int(wrapper.mapper.memory_bytes()) if wrapper else None,
        "versions": _versions(),
    }
    (out / "config.json").write_text(json.dumps(summary, indent=2))
    return summary


def _set_threads(config: TrainConfig) -> None:
    torch.set_num_threads(config.torch_threads)
    os.environ.setdefault("RAYON_NUM_THREADS", str(config.mapper_threads))


def _versions() -> dict[str, str]:
    import stable_baselines3

    import spikemap

    return {
        "spikemap": spikemap.__version__,
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
        "gymnasium": gym.__version__,
    }


def load_run_config(run: Union[str, Path]) -> TrainConfig:
    """The :class:`TrainConfig` a run folder was trained with."""
    summary = json.loads((Path(run) / "config.json").read_text())
    return TrainConfig(**summary["config"])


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


def evaluate(
    run: Union[str, Path],
    layouts: int = 25,
    seed: int = 1000,
    deterministic: bool = True,
    log: Optional[Callable[[str], None]] = None,
) -> dict[str, Any]:
    """Runs the trained policy of ``run`` for one episode on each of
    ``layouts`` unseen layouts (reset seeds ``seed .. seed + layouts - 1``;
    they must not include the training seed) and writes ``eval.json``.

    Returns ``{"mean_reward", "std_reward", "rewards", "coverage",
    "lengths", "endings", "seeds", "layouts"}`` (``endings``: see
    :func:`episode_ending`) and, for MarsExplorer, ``"end_cells"`` (the
    agent's last cell in each episode). For the race car each seed is a random start on the
    training track (``options={"mode": "random"}``: the paper's different
    starting conditions) and ``"laps"`` (net laps driven) replaces
    ``"coverage"``.

    Raises:
        spikemap.InvalidParameterError: for ``layouts < 1`` or seeds that
            overlap the training seed.
    """
    from spikemap import InvalidParameterError

    if layouts < 1:
        raise InvalidParameterError(f"layouts must be >= 1, got {layouts}")
    config = load_run_config(run)
    seeds = list(range(seed, seed + layouts))
    if config.seed in seeds:
        raise InvalidParameterError(
            f"evaluation seeds {seed}..{seed + layouts - 1} include the training seed {config.seed}"
        )
    _set_threads(config)
    model = PPO.load(Path(run) / "model.zip", device="cpu")
    env = make_env(config)
    racecar = config.env == "racecar"
    score = "laps" if racecar else "coverage"
    options = {"mode": "random"} if racecar else None
    rewards, coverage, lengths, endings, end_cells = [], [], [], [], []
    for s in seeds:
        obs, info = env.reset(seed=s, options=options)
        total, done, length = 0.0, False, 0
        while not done:
            action, _ = model.predict(obs, deterministic=deterministic)
            obs, reward, terminated, truncated, info = env.step(action)
            total += float(reward)
            length += 1
            done = terminated or truncated
        rewards.append(total)
        coverage.append(float(info[score]))
        lengths.append(length)
        endings.append(episode_ending(terminated, info))
        if "agent_cell" in info:
            end_cells.append([int(c) for c in info["agent_cell"]])
        if log is not None:
            log(f"layout seed {s}: reward {total:.1f}, {score} {info[score]:.2f}")
    result = {
        "layouts": layouts,
        "seeds": seeds,
        "mean_reward": float(np.mean(rewards)),
        "std_reward": float(np.std(rewards)),
        "rewards": rewards,
        score: coverage,
        "lengths": lengths,
        "endings": endings,
        "deterministic": deterministic,
    }
    if end_cells:
        result["end_cells"] = end_cells
    (Path(run) / "eval.json").write_text(json.dumps(result, indent=2))
    return result

