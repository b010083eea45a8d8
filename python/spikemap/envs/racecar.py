"""Race car on a 2-D track: the paper's RaceCarGym experiment without PyBullet.

The dynamics, LiDAR, collision check, lap counting and reward run in Rust
(:class:`spikemap._core.RaceCarSim`, docs in ``spikemap::envs::racecar``); this
module adds the gymnasium interface and the :class:`~spikemap.envs.base.LidarEnv`
protocol, so :class:`spikemap.wrappers.OccupancyGridObservation` can add an
``"ogm"`` key to the observation.

Tracks:

* ``track=None`` or ``"procedural"`` (default): a seeded, generated closed
  track (``track_seed``), about 1.8 m wide; no files needed.
* a path to a ROS map_server YAML (PNG or PGM image), e.g. the F1TENTH maps;
* a bare name such as ``"austria"``: looked up as ``<name>.yaml`` in
  ``tracks_dir`` or in the folders listed in ``$SPIKEMAP_TRACKS_DIR``
  (``os.pathsep``-separated). The racecar_gym tracks start at world (0, 0)
  facing +x, except ``circle_ccw`` which faces -x.

Spaces:

* action ``Box(-1, 1, (2,))``: ``[steering, motor]``; steering +1 turns right
  (racecar_gym's sign), motor < 0 brakes (never reverses).
* observation ``Dict``: ``lidar`` (1080 ranges, m, float32), ``pose``
  ``(x, y, yaw)`` and ``velocity`` ``(vx, vy, yaw_rate)`` in the body frame.
  The space is the same on every track (``x, y`` within
  :data:`POSE_LIMIT_M` of the world origin), so that one policy trains on
  several tracks in turn and is evaluated on any other.

Reward per step (paper): ``v/3.5`` (or -1 below 0.1 m/s) + (0.1 if
``|steer/5| < 0.08`` else ``-|steer|/15``) + (wall distance - 0.4) + (-100 on a
collision). The paper prints ``-steer/15``, which would reward steering one
way; the magnitude is used. Episodes end on a collision or after one lap
(``terminated``) or after 120 s (``truncated``). With ``stall_timeout_s``
set (evaluation sets it), an episode is also truncated once the car's best
progress along the track has not grown by :data:`STALL_MIN_PROGRESS_M` for
that many simulated seconds (``info["stalled"]`` is then True): a car
stopped against nothing, or circling, would otherwise run to the time limit.

Seeding: every reset draws the simulator's seed (start pose of a random
start, LiDAR and pose noise) from gymnasium's ``np_random``, so
``reset(seed=s)`` reproduces an episode while unseeded envs, and the copies
in a vectorised env, differ.

Example:
    >>> import gymnasium as gym
    >>> import spikemap.envs
    >>> env = gym.make("spikemap/RaceCar-v0")
    >>> obs, info = env.reset(seed=0)
    >>> obs["lidar"].shape, obs["pose"].shape
    ((1080,), (3,))
    >>> obs, reward, terminated, truncated, info = env.step([0.0, 1.0])
    >>> bool(info["speed_mps"] > 0)
    True
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Optional, Union

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from spikemap._core import (
    MAX_INTERPOLATION,
    InvalidParameterError,
    RaceCarSim,
    paper_mapper_settings,
    racecar_defaults,
)
from spikemap._typed import flag, integer, number
from spikemap.envs.base import LidarScan

#: The simulator's Rust defaults (``RaceCarConfig``, ``LidarParams``) that
#: the constructor's signature shows.
DEFAULTS: dict[str, Any] = racecar_defaults()
#: Start yaw of racecar_gym tracks that do not face +x.
KNOWN_START_YAW = {"circle_ccw": math.pi}
#: Offset of the LiDAR ahead of the centre of mass (m), from the Rust model.
LIDAR_FORWARD_OFFSET_M: float = DEFAULTS["lidar_forward_offset_m"]
#: Progress (m) that resets the stall clock (see ``stall_timeout_s``).
STALL_MIN_PROGRESS_M = 0.5
#: Bound of the observed ``x, y`` (m) on every track: one observation space
#: for all tracks; float32 still resolves 8 mm there.
POSE_LIMIT_M = 1e5

PathLike = Union[str, os.PathLike]


def find_track(name: str, tracks_dir: Optional[PathLike] = None) -> Path:
    """Resolves a track name or path to a map YAML file.

    Args:
        name: a path to a ``.yaml``/``.yml`` file, or a bare track name.
        tracks_dir: folder to search for ``<name>.yaml``; else the folders in
            ``$SPIKEMAP_TRACKS_DIR``.

    Raises:
        FileNotFoundError: when nothing matches.

    Example:
        >>> find_track("/no/such/map.yaml")
        Traceback (most recent call last):
        ...
        FileNotFoundError: map file /no/such/map.yaml does not exist
    """
    p = Path(name)
    if p.suffix in (".yaml", ".yml") or p.parent != Path("."):
        if not p.is_file():
            raise FileNotFoundError(f"map file {p} does not exist")
        return p
    dirs = [Path(tracks_dir)] if tracks_dir is not None else []
    dirs += [Path(d) for d in os.environ.get("SPIKEMAP_TRACKS_DIR", "").split(os.pathsep) if d]
    for d in dirs:
        for ext in (".yaml", ".yml"):
            cand = d / f"{name}{ext}"
            if cand.is_file():
                return cand
    raise FileNotFoundError(
        f"track {name!r} not found in {[str(d) for d in dirs] or 'no folder'}; pass tracks_dir=, "
        "set SPIKEMAP_TRACKS_DIR, give a map YAML path, or use track='procedural'"
    )


class RaceCarEnv(gym.Env):
    """Gymnasium race-car env (``spikemap/RaceCar-v0``); see the module docs.

    Args:
        track: ``None``/``"procedural"``, a track name or a map YAML path.
        tracks_dir: where bare track names are looked up.
        track_seed: seed of the procedural track.
        start_pose: ``(x, y, yaw)`` start for map tracks (default (0, 0, 0),
            or the racecar_gym yaw of known tracks).
        reset_mode: ``"grid"`` (the start pose) or ``"random"`` (a random
            spot facing along the track); ``options={"mode": ...}`` overrides.
        lidar_noise: uniform relative range noise half-width (paper: 0.05).
        lidar_every_n_steps: scan period in steps (racecar_gym: 4; default 1).
        lidar_parallel: cast the beams on rayon's thread pool (same result;
            pays off only with idle cores, not beside a training loop).
        pose_noise_std, velocity_noise_std: Gaussian observation noise
            (default 0, as in the paper).
        time_limit_s: truncation time; laps: laps to finish.
        stall_timeout_s: truncate when the best progress has not grown by
            :data:`STALL_MIN_PROGRESS_M` for this long (s); None = never.
        terminate_on_collision: end on a wall hit (else the car stops there).
        map_resolution: cell size (m) of the occupancy grid the wrappers build.
        lidar_interpolation: free points per ray for the mappers (paper: 20).
        render_mode: ``None`` or ``"rgb_array"``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 100}

    def __init__(
        self,
        track: Optional[str] = None,
        *,
        tracks_dir: Optional[PathLike] = None,
        track_seed: int = 0,
        start_pose: Optional[tuple[float, float, float]] = None,
        reset_mode: str = "grid",
        lidar_noise: float = DEFAULTS["lidar_noise"],
        lidar_every_n_steps: int = DEFAULTS["lidar_every_n_steps"],
        lidar_parallel: bool = DEFAULTS["lidar_parallel"],
        pose_noise_std: float = DEFAULTS["pose_noise_std"],
        velocity_noise_std: float = DEFAULTS["velocity_noise_std"],
        time_limit_s: float = DEFAULTS["time_limit_s"],
        laps: float = DEFAULTS["laps"],
        stall_timeout_s: Optional[float] = None,
        terminate_on_collision: bool = DEFAULTS["terminate_on_collision"],
        map_resolution: float = 1.0,
        lidar_interpolation: int = 20,
        render_mode: Optional[str] = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise InvalidParameterError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if reset_mode not in ("grid", "random"):
            raise InvalidParameterError(f"reset_mode must be 'grid' or 'random', got {reset_mode!r}")
        # Typed readers: int(2.5), bool("false") and float(True) would
        # change a setting without a word.
        map_resolution = number(map_resolution, "map_resolution")
        if not map_resolution > 0:
            raise InvalidParameterError(f"map_resolution must be > 0, got {map_resolution}")
        lidar_interpolation = integer(lidar_interpolation, "lidar_interpolation")
        if not 0 <= lidar_interpolation <= MAX_INTERPOLATION:
            raise InvalidParameterError(
                f"lidar_interpolation must lie in 0..={MAX_INTERPOLATION} free points per ray, "
                f"got {lidar_interpolation}")
        if stall_timeout_s is not None:
            stall_timeout_s = number(stall_timeout_s, "stall_timeout_s")
            if not stall_timeout_s > 0:
                raise InvalidParameterError(f"stall_timeout_s must be > 0 or None, got {stall_timeout_s}")
        self.stall_timeout_s: Optional[float] = stall_timeout_s
        self._best_progress_m = 0.0
        self._best_progress_time_s = 0.0
        common = dict(
            lidar_noise=number(lidar_noise, "lidar_noise"),
            lidar_every_n_steps=integer(lidar_every_n_steps, "lidar_every_n_steps"),
            lidar_parallel=flag(lidar_parallel, "lidar_parallel"),
            pose_noise_std=number(pose_noise_std, "pose_noise_std"),
            velocity_noise_std=number(velocity_noise_std, "velocity_noise_std"),
            time_limit_s=number(time_limit_s, "time_limit_s"),
            laps=number(laps, "laps"),
            terminate_on_collision=flag(terminate_on_collision, "terminate_on_collision"),
        )
        if track is None or track == "procedural":
            if start_pose is not None:
                raise InvalidParameterError("start_pose applies to map tracks, not the procedural one")
            self._sim_args: tuple[Optional[str], dict[str, Any]] = (
                None, dict(procedural_seed=integer(track_seed, "track_seed"), **common))
        else:
            if track_seed != 0:
                raise InvalidParameterError("track_seed applies to the procedural track, not map tracks")
            # Resolved: a pickled env rebuilds its simulator from this path
            # whatever the working directory is then.
            path = find_track(track, tracks_dir).resolve()
            if start_pose is None:
                start_pose = (0.0, 0.0, KNOWN_START_YAW.get(path.stem, 0.0))
            pose = tuple(number(v, "start_pose") for v in start_pose)
            self._sim_args = (str(path), dict(start_pose=pose, **common))
        self._sim = RaceCarSim(self._sim_args[0], **self._sim_args[1])
        self.track_name: str = self._sim.track_name
        self.render_mode = render_mode
        self.reset_mode = reset_mode

        # LidarEnv protocol: the grid covers the drivable area plus 1 m,
        # snapped outwards to whole multiples of the cell size.
        x0, x1, y0, y1 = self._sim.drivable_bounds
        r = float(map_resolution)
        self.world_bounds: tuple[float, float, float, float] = (
            math.floor((x0 - 1.0) / r) * r,
            math.ceil((x1 + 1.0) / r) * r,
            math.floor((y0 - 1.0) / r) * r,
            math.ceil((y1 + 1.0) / r) * r,
        )
        if max(map(abs, self.world_bounds)) > POSE_LIMIT_M:
            raise InvalidParameterError(
                f"track {self.track_name!r} reaches {max(map(abs, self.world_bounds)):.0f} m "
                f"from the world origin; poses are observed within +-{POSE_LIMIT_M:.0f} m")
        self.map_resolution: float = r
        self.lidar_interpolation: int = lidar_interpolation
        self._angles = self._sim.angles()
        self._max_range = float(self._sim.max_range_m)
        n = self._sim.n_beams

        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.observation_space = spaces.Dict(
            {
                "lidar": spaces.Box(0.0, self._max_range, (n,), np.float32),
                # Track-independent (see the module docs): a track's own
                # bounds would make every track a different space.
                "pose": spaces.Box(
                    np.array([-POSE_LIMIT_M, -POSE_LIMIT_M, -math.pi], np.float32),
                    np.array([POSE_LIMIT_M, POSE_LIMIT_M, math.pi], np.float32),
                    dtype=np.float32,
                ),
                "velocity": spaces.Box(
                    np.array([-5.0, -5.0, -10.0], np.float32),
                    np.array([5.0, 5.0, 10.0], np.float32),
                    dtype=np.float32,
                ),
            }
        )
        self._obs_pose = (0.0, 0.0, 0.0)

    def __getstate__(self) -> dict[str, Any]:
        """Pickles mid-episode: the simulator's episode state
        (``RaceCarSim.episode_state``) with the env's other attributes (its
        ``np_random`` included); unpickling rebuilds the simulator from the
        same track file (by its absolute path) and settings and continues
        the episode exactly (training checkpoints rely on it), or raises
        ``InvalidParameterError`` if the file now describes another track
        (its ``track_fingerprint`` differs)."""
        state = {k: v for k, v in self.__dict__.items() if k != "_sim"}
        state["_episode"] = self._sim.episode_state()
        state["_track_fingerprint"] = self._sim.track_fingerprint
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        state = dict(state)
        episode = state.pop("_episode")
        fingerprint = state.pop("_track_fingerprint", None)
        sim = RaceCarSim(state["_sim_args"][0], **state["_sim_args"][1])
        if fingerprint is not None and sim.track_fingerprint != fingerprint:
            raise InvalidParameterError(
                f"the track {state['_sim_args'][0]} is not the one this env was pickled on (the "
                "file changed since): the episode can not go on over another track")
        sim.restore_episode(*episode)
        self.__dict__.update(state)
        self._sim = sim

    # -- gymnasium API -------------------------------------------------------

    def reset(
        self, *, seed: Optional[int] = None, options: Optional[dict[str, Any]] = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Starts an episode; ``options={"mode": "grid" | "random"}``."""
        if options is not None and not isinstance(options, dict):
            raise InvalidParameterError(f"options must be a dict or None, got {options!r}")
        mode = (options or {}).get("mode", self.reset_mode)
        if mode not in ("grid", "random"):
            raise InvalidParameterError(f"options['mode'] must be 'grid' or 'random', got {mode!r}")
        super().reset(seed=seed)  # after the checks: a refused reset changes nothing
        self._sim.reset(
            seed=int(self.np_random.integers(0, 2**63 - 1)), random_start=(mode == "random")
        )
        obs = self._observe()
        info = self._info(collision=False)
        self._best_progress_m, self._best_progress_time_s = info["progress_m"], info["time_s"]
        return obs, info

    def step(
        self, action: Any
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Applies ``[steering, motor]`` for one 10 ms step."""
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (2,):
            raise InvalidParameterError(f"action must have 2 entries (steering, motor), got shape {a.shape}")
        reward, terminated, truncated, collision = self._sim.step(float(a[0]), float(a[1]))
        obs = self._observe()
        info = self._info(collision)
        info["stalled"] = False
        if self.stall_timeout_s is not None:
            if info["progress_m"] >= self._best_progress_m + STALL_MIN_PROGRESS_M:
                self._best_progress_m, self._best_progress_time_s = info["progress_m"], info["time_s"]
            elif info["time_s"] - self._best_progress_time_s >= self.stall_timeout_s:
                info["stalled"] = True
                truncated = truncated or not terminated
        return obs, float(reward), bool(terminated), bool(truncated), info

    def render(self) -> Optional[np.ndarray]:
        """An ``(H, W, 3)`` uint8 top view (track, beams, car) in ``rgb_array`` mode."""
        if self.render_mode != "rgb_array":
            return None
        return self._sim.render(600, 1)

    # -- LidarEnv protocol ---------------------------------------------------

    def lidar_scan(self) -> LidarScan:
        """The current scan, posed at the (observed) sensor position."""
        x, y, yaw = self._obs_pose
        pose = (
            x + LIDAR_FORWARD_OFFSET_M * math.cos(yaw),
            y + LIDAR_FORWARD_OFFSET_M * math.sin(yaw),
            yaw,
        )
        return LidarScan(self._sim.ranges(), self._angles, self._max_range, pose)

    def agent_cell(self) -> tuple[int, int]:
        """The car's cell ``(ix, iy)`` in the occupancy grid (true pose)."""
        x, y, _ = self._sim.pose()
        x0, x1, y0, y1 = self.world_bounds
        r = self.map_resolution
        nx = int(round((x1 - x0) / r))
        ny = int(round((y1 - y0) / r))
        ix = min(max(int(math.floor((x - x0) / r)), 0), nx - 1)
        iy = min(max(int(math.floor((y - y0) / r)), 0), ny - 1)
        return ix, iy

    # -- helpers -------------------------------------------------------------

    @property
    def lap_length_m(self) -> float:
        """Lap length along the track's progress field (m)."""
        return float(self._sim.lap_length_m)

    def walls(self) -> tuple[np.ndarray, tuple[float, float], float]:
        """The track's ground truth: ``(walls, (x0, y0), resolution)`` with
        ``walls`` uint8 ``[ix, iy]`` (1 = wall) on cells of side
        ``resolution`` m from the world point ``(x0, y0)``."""
        return self._sim.walls()

    def true_pose(self) -> tuple[float, float, float]:
        """Noise-free centre-of-mass pose ``(x, y, yaw)``."""
        return tuple(self._sim.pose())  # type: ignore[return-value]

    def _observe(self) -> dict[str, np.ndarray]:
        self._obs_pose = self._sim.observed_pose()
        pose_space = self.observation_space["pose"]
        vel_space = self.observation_space["velocity"]
        pose = np.clip(np.asarray(self._obs_pose, np.float32), pose_space.low, pose_space.high)
        vel = np.clip(
            np.asarray(self._sim.observed_velocity(), np.float32), vel_space.low, vel_space.high
        )
        return {"lidar": self._sim.lidar(), "pose": pose, "velocity": vel}

    def _info(self, collision: bool) -> dict[str, Any]:
        info = self._sim.info()
        info["collision"] = bool(collision)
        info["track"] = self.track_name
        return info


#: The paper's race-car mapper settings (VSA-OGM: D = 10000, length scale 1,
#: 8 tiles per dimension; BHM: kernel length scale 6 m), for 1 m cells and
#: M = 20 interpolated points per ray (the env's defaults); defined in Rust
#: (``VsaOgmConfig::race_car``, ``BhmConfig::race_car``).
RACECAR_MAPPER_SETTINGS: dict[str, dict[str, Any]] = paper_mapper_settings("racecar")


def racecar_policy_kwargs() -> dict[str, Any]:
    """``policy_kwargs`` for stable-baselines3's ``"MultiInputPolicy"`` with
    the paper's race-car network: every observation key (lidar, pose,
    velocity and, when mapped, the ``ogm`` grid) flattened and concatenated,
    then an MLP of 4 hidden layers of 64 ReLU units for the policy and for
    the value head.

    Example:
        >>> racecar_policy_kwargs()["net_arch"]
        {'pi': [64, 64, 64, 64], 'vf': [64, 64, 64, 64]}
    """
    from torch import nn

    # normalize_images stays True: with False, stable-baselines3 takes any
    # float (1, H, W) Box for a normalised image and puts a CNN on the grid.
    # With True only uint8 spaces count as images (there are none), so every
    # key is flattened, and float inputs are not rescaled either way.
    return {
        "net_arch": {"pi": [64] * 4, "vf": [64] * 4},
        "activation_fn": nn.ReLU,
        "normalize_images": True,
    }


def available_tracks(tracks_dir: PathLike) -> list[str]:
    """Names of the map tracks in ``tracks_dir`` (``<name>.yaml``), sorted;
    empty when the folder does not exist.

    Example:
        >>> available_tracks("/no/such/folder")
        []
    """
    d = Path(tracks_dir)
    if not d.is_dir():
        return []
    return sorted({p.stem for ext in ("*.yaml", "*.yml") for p in d.glob(ext)})
