"""Evaluation of a trained run, or of a random policy, on unseen episodes.

* MarsExplorer: one episode on each of ``episodes`` unseen *layouts*, reset
  seeds ``seed .. seed + episodes - 1`` (disjoint from the training seeds,
  which :func:`evaluate` checks).
* Race car: one episode from each of ``episodes`` random *starts* (reset
  seeds as above, ``options={"mode": "random"}``), on the training track or
  any other map track. A car that stops making progress ends its episode
  after :data:`STALL_TIMEOUT_S` simulated seconds (``stall_timeout_s`` of
  :class:`~spikemap.envs.racecar.RaceCarEnv`), so every evaluation finishes
  well before the 120 s time limit of a stalled car.

Each evaluation writes its own file, named from what it evaluated::

    eval-<target>-<policy>[-via-<mapper>]-s<first seed>x<episodes>.json

(``target`` the level ``l1`` or track name, ``policy`` ``det``, ``stoch`` or
``random``; ``-via-<mapper>`` when the policy observed the grids of another
mapper than the one it was trained with, see :func:`evaluate`). An
existing file is never overwritten: the next free
``...-2.json``, ``...-3.json`` is written and its name returned in
``result["file"]``. With ``render=True`` the first episode's trajectory is
kept too (``traj-*.npz``, and a PNG from
:func:`spikemap.experiments.figures.trajectory_figure`): the agent's path
over the ground-truth map next to the grid the mapper built.

Example:
    >>> import tempfile
    >>> from spikemap.rl import TrainConfig
    >>> from spikemap.evaluation import evaluate_random
    >>> result = evaluate_random(TrainConfig(mapper="none"), tempfile.mkdtemp(), episodes=2)
    >>> result["unit"], len(result["rewards"]), result["file"]
    ('layouts', 2, 'eval-l1-random-s1000x2.json')
"""

from __future__ import annotations

import json
import os
import pickle
import time
import zipfile
from pathlib import Path
from typing import Any, Callable, Optional, Union

import numpy as np

from spikemap._typed import integer
from spikemap._typed import seed as seed_value
from spikemap.rl import TrainConfig, episode_ending, load_run_config, make_env, mapper_wrapper
from spikemap.runfiles import RunFileError, write_atomic

#: Simulated seconds without progress that end a race-car evaluation episode.
STALL_TIMEOUT_S = 10.0
#: First reset seed of an evaluation (training uses seeds from 0).
EVAL_SEED = 1000
#: The paper's evaluation sizes: 25 layouts per MarsExplorer level, 5 starts
#: per race track.
DEFAULT_EPISODES = {"mars": 25, "racecar": 5}
#: The most episodes one evaluation runs (its per-episode lists are held in
#: memory and written into one JSON file).
MAX_EPISODES = 1_000_000

Policy = Callable[[Any], Any]


def unit(env: str) -> str:
    """What one evaluation episode stands for: ``"layouts"`` on MarsExplorer,
    ``"starts"`` on the race car.

    Example:
        >>> unit("racecar")
        'starts'
    """
    return "starts" if env == "racecar" else "layouts"


def target_name(config: TrainConfig, track: Optional[str] = None) -> str:
    """The evaluated level (``l1``, or ``n25`` for a size) or track name."""
    if config.env == "racecar":
        name = track if track is not None else config.tracks()[-1]
        return Path(name).stem if name is not None else "procedural"
    return f"n{config.size}" if config.size is not None else f"l{config.level}"


def unique_path(folder: Union[str, Path], stem: str, suffix: str) -> Path:
    """``folder/stem.suffix``, or the first free ``stem-2.suffix``,
    ``stem-3.suffix``... when it exists, created empty: the name is
    reserved atomically (``O_CREAT | O_EXCL``), so two processes evaluating
    the same run at once never pick the same file. The caller replaces it
    with its content (or removes it)."""
    folder = Path(folder)
    path, k = folder / f"{stem}{suffix}", 2
    while True:
        try:
            os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644))
            return path
        except FileExistsError:
            path, k = folder / f"{stem}-{k}{suffix}", k + 1


def run_episodes(
    config: TrainConfig,
    policy: Optional[Policy],
    episodes: int,
    seed: int,
    track: Optional[str] = None,
    stall_timeout_s: Optional[float] = STALL_TIMEOUT_S,
    render: bool = False,
    log: Optional[Callable[[str], None]] = None,
    observation_space: Optional[Any] = None,
) -> tuple[dict[str, Any], Optional[dict[str, Any]]]:
    """One episode per reset seed ``seed .. seed + episodes - 1`` with
    ``policy(obs) -> action`` (None: uniformly random actions, seeded by
    ``seed``). Returns the result dict (without ``"file"``) and, with
    ``render``, the first episode's trajectory (else None).

    ``observation_space``: the policy's; an env (track, mapper) whose space
    differs is refused with ``InvalidParameterError`` before any episode."""
    from spikemap import InvalidParameterError

    episodes, seed = _check_args(config, episodes, seed, track, stall_timeout_s)
    racecar = config.env == "racecar"
    env_kwargs: dict[str, Any] = {"stall_timeout_s": stall_timeout_s} if racecar else {}
    # A random policy reads no observation: skip the mapper's work.
    env_config = config if policy is not None else _observed_through(config, "none")
    env = make_env(env_config, track=track, **env_kwargs)
    if observation_space is not None and env.observation_space != observation_space:
        env.close()
        raise InvalidParameterError(
            f"mapper {config.mapper!r} on {target_name(config, track)} observes "
            f"{env.observation_space}, but the policy was trained on {observation_space}")
    if policy is None:
        env.action_space.seed(seed)
    score = "laps" if racecar else "coverage"
    options = {"mode": "random"} if racecar else None
    seeds = list(range(seed, seed + episodes))
    rewards, scores, steps, stalled, endings, end_cells = [], [], [], [], [], []
    trajectory: Optional[dict[str, Any]] = None
    for i, s in enumerate(seeds):
        start = time.perf_counter()
        obs, info = env.reset(seed=s, options=options)
        record = render and i == 0
        path = [_position(env)] if record else []
        total, done, n = 0.0, False, 0
        while not done:
            action = env.action_space.sample() if policy is None else policy(obs)
            obs, reward, terminated, truncated, info = env.step(action)
            total += float(reward)
            n += 1
            done = terminated or truncated
            if record:
                path.append(_position(env))
        rewards.append(total)
        scores.append(float(info[score]))
        steps.append(n)
        stalled.append(bool(info.get("stalled", False)))
        endings.append(episode_ending(terminated, info))
        if "agent_cell" in info:
            end_cells.append([int(c) for c in info["agent_cell"]])
        if record:
            trajectory = _trajectory(env, config, np.asarray(path, np.float32), total)
        if log is not None:
            end = " (stalled)" if stalled[-1] else ""
            log(f"{unit(config.env)[:-1]} {i + 1}/{episodes} (seed {s}): reward {total:.1f}, "
                f"{score} {info[score]:.2f}, {n} steps, {time.perf_counter() - start:.1f} s{end}")
    env.close()
    result: dict[str, Any] = {
        "target": target_name(config, track),
        "unit": unit(config.env),
        unit(config.env): episodes,
        "seeds": seeds,
        "policy": "random" if policy is None else "trained",
        "mean_reward": float(np.mean(rewards)),
        "std_reward": float(np.std(rewards)),
        "rewards": rewards,
        score: scores,
        "episode_steps": steps,
        # How each episode ended (spikemap.rl.episode_ending).
        "endings": endings,
    }
    if end_cells:
        result["end_cells"] = end_cells
    if racecar:
        result["stall_timeout_s"] = stall_timeout_s
        result["stalled"] = stalled
    return result, trajectory


def evaluate(
    run: Union[str, Path],
    episodes: Optional[int] = None,
    seed: int = EVAL_SEED,
    track: Optional[str] = None,
    deterministic: bool = True,
    render: bool = False,
    stall_timeout_s: Optional[float] = STALL_TIMEOUT_S,
    log: Optional[Callable[[str], None]] = None,
    mapper: Optional[str] = None,
) -> dict[str, Any]:
    """Runs the trained policy of ``run`` on ``episodes`` unseen layouts or
    starts (default :data:`DEFAULT_EPISODES`) and writes the result into the
    run folder (see the module docs).

    ``mapper`` (default: the run's own) lets the policy observe the grids of
    another mapper with the same observation space, at that mapper's
    defaults: ``mapper="spiking"`` on a run trained with ``"vsa"`` asks
    whether the spiking network's maps serve the same agent as the exact
    ones (the file gets ``-via-spiking``; ``result["mapper"]`` names the
    mapper observed, ``result["trained_mapper"]`` the training one).

    Returns ``{"target", "unit", "layouts" | "starts", "seeds", "mean_reward",
    "std_reward", "rewards", "coverage" | "laps", "episode_steps",
    "deterministic", "mapper", "trained_mapper", "file", ...}``.

    Raises:
        spikemap.InvalidParameterError: for ``episodes < 1``, seeds that
            overlap the training seeds, a track or a stall time other than
            the default given for MarsExplorer, ``stall_timeout_s <= 0``, an
            unknown ``mapper``, or a mapper or track whose observation
            space differs from the policy's.
        FileNotFoundError: when ``run`` has no trained model.
        spikemap.runfiles.RunFileError: when its ``config.json`` or
            ``model.zip`` can not be read back.
    """
    from stable_baselines3 import PPO

    trained = load_run_config(run)
    config = _observed_through(trained, mapper)
    episodes = DEFAULT_EPISODES[config.env] if episodes is None else episodes
    episodes, seed = _check_args(config, episodes, seed, track, stall_timeout_s)
    _check_seeds(config, seed, episodes)
    model_path = Path(run) / "model.zip"
    if not model_path.exists():
        raise FileNotFoundError(f"{model_path} does not exist: train the run first")
    import torch

    torch.set_num_threads(config.torch_threads)
    try:
        model = PPO.load(model_path, device="cpu")
    except (ValueError, KeyError, EOFError, zipfile.BadZipFile, pickle.UnpicklingError,
            RuntimeError) as exc:
        # RuntimeError: torch's own report of a damaged tensor archive.
        raise RunFileError(f"{model_path} is not a model stable-baselines3 can load ({exc}): "
                           "retrain the run or restore the file") from None

    def policy(obs: Any) -> Any:
        return model.predict(obs, deterministic=deterministic)[0]

    result, trajectory = run_episodes(config, policy, episodes, seed, track, stall_timeout_s,
                                      render, log, model.observation_space)
    result["deterministic"] = deterministic
    result["mapper"], result["trained_mapper"] = config.mapper, trained.mapper
    tag = "det" if deterministic else "stoch"
    if config.mapper != trained.mapper:
        tag += f"-via-{config.mapper}"
    return _write(Path(run), result, trajectory, tag, seed, episodes)


def evaluate_random(
    config: TrainConfig,
    out: Union[str, Path],
    episodes: Optional[int] = None,
    seed: int = EVAL_SEED,
    track: Optional[str] = None,
    stall_timeout_s: Optional[float] = STALL_TIMEOUT_S,
    log: Optional[Callable[[str], None]] = None,
) -> dict[str, Any]:
    """The random-policy baseline on the layouts or starts :func:`evaluate`
    uses with the same ``seed`` and ``episodes``; writes its file into
    ``out``. Only ``config``'s env, level/size, track and tracks folder
    matter."""
    config.validate()
    episodes = DEFAULT_EPISODES[config.env] if episodes is None else episodes
    result, _ = run_episodes(config, None, episodes, seed, track, stall_timeout_s, False, log)
    Path(out).mkdir(parents=True, exist_ok=True)
    return _write(Path(out), result, None, "random", seed, episodes)


def _observed_through(config: TrainConfig, mapper: Optional[str]) -> TrainConfig:
    """``config`` with ``mapper`` (at its defaults) in place of the run's own
    mapper; ``config`` itself for None or the same mapper."""
    import dataclasses

    from spikemap import InvalidParameterError
    from spikemap.rl import MAPPERS

    if mapper is None or mapper == config.mapper:
        return config
    if mapper not in MAPPERS:
        raise InvalidParameterError(f"mapper must be one of {', '.join(MAPPERS)}, got {mapper!r}")
    return dataclasses.replace(config, mapper=mapper, mapper_kwargs={})


def check_episodes(episodes: Any, what: str = "episodes") -> int:
    """``episodes`` as an int if it is a count of evaluation episodes in
    ``[1, MAX_EPISODES]``, else :class:`spikemap.InvalidParameterError`."""
    from spikemap import InvalidParameterError

    episodes = integer(episodes, what)
    if not 1 <= episodes <= MAX_EPISODES:
        raise InvalidParameterError(f"{what} must be >= 1 and <= {MAX_EPISODES}, got {episodes}")
    return episodes


def check_seed(seed: Any, episodes: int, what: str = "seed") -> int:
    """``seed`` as an int if ``seed .. seed + episodes - 1`` are all valid
    reset seeds (:func:`spikemap._typed.seed`), else
    :class:`spikemap.InvalidParameterError`."""
    seed = seed_value(seed, what)
    seed_value(seed + episodes - 1, f"{what} + episodes - 1")
    return seed


def _check_args(
    config: TrainConfig, episodes: Any, seed: Any, track: Optional[str], stall_timeout_s: Optional[float]
) -> tuple[int, int]:
    """``(episodes, seed)`` as plain ints once every argument is checked."""
    from spikemap import InvalidParameterError

    episodes = check_episodes(episodes)
    seed = check_seed(seed, episodes)
    if config.env != "racecar":
        if track is not None:
            raise InvalidParameterError("track applies to race-car runs only")
        if stall_timeout_s != STALL_TIMEOUT_S:
            raise InvalidParameterError("stall_timeout_s applies to race-car runs only")
    elif stall_timeout_s is not None and not stall_timeout_s > 0:
        raise InvalidParameterError(f"stall_timeout_s must be > 0 or None, got {stall_timeout_s}")
    return episodes, seed


def _check_seeds(config: TrainConfig, seed: int, episodes: int) -> None:
    from spikemap import InvalidParameterError

    train_seeds = config.training_seeds()
    # The overlap of two ranges, without listing them (episodes may be huge).
    overlap = list(range(max(seed, train_seeds.start), min(seed + episodes, train_seeds.stop)))
    if overlap:
        raise InvalidParameterError(
            f"seed={seed}: evaluation seeds {seed}..{seed + episodes - 1} include the "
            f"training seeds {overlap}"
        )


def _position(env: Any) -> tuple[float, float]:
    base = env.unwrapped
    if hasattr(base, "true_pose"):
        x, y, _ = base.true_pose()
        return float(x), float(y)
    ix, iy = base.agent_cell()
    return ix + 0.5, iy + 0.5


def _trajectory(env: Any, config: TrainConfig, path: np.ndarray, reward: float) -> dict[str, Any]:
    """Ground truth, path and mapper grid of the episode just ended."""
    base = env.unwrapped
    if hasattr(base, "walls"):
        truth, (x0, y0), res = base.walls()
        w, h = truth.shape
        truth_extent = (x0, x0 + w * res, y0, y0 + h * res)
    else:
        truth = base.obstacles()
        n = truth.shape[0]
        truth_extent = (0.0, float(n), 0.0, float(n))
    wrapper = mapper_wrapper(env)
    traj: dict[str, Any] = {
        "truth": np.asarray(truth, np.uint8),
        "truth_extent": np.asarray(truth_extent, np.float64),
        "path": path,
        "reward": reward,
        "env": config.env,
        "mapper": config.mapper,
    }
    if wrapper is not None:
        traj["grid"] = np.asarray(wrapper.mapper.grid(), np.float32)
        traj["grid_extent"] = np.asarray(base.world_bounds, np.float64)
    return traj


def _write(
    folder: Path,
    result: dict[str, Any],
    trajectory: Optional[dict[str, Any]],
    tag: str,
    seed: int,
    episodes: int,
) -> dict[str, Any]:
    stem = f"eval-{result['target']}-{tag}-s{seed}x{episodes}"
    path = unique_path(folder, stem, ".json")
    try:
        result["file"] = path.name
        if trajectory is not None:
            from spikemap.experiments.figures import save_trajectory

            npz = path.with_name(path.name.replace("eval-", "traj-", 1)).with_suffix(".npz")
            save_trajectory(trajectory, npz, title=f"{result['target']} ({trajectory['mapper']})")
            result["trajectory"] = npz.name
        write_atomic(path, json.dumps(result, indent=2))
    except BaseException:
        path.unlink(missing_ok=True)  # the reservation, never written
        raise
    return result
