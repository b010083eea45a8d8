"""Gymnasium wrappers that put an occupancy-grid mapper between a LiDAR env
and the agent.

:class:`OccupancyGridObservation` reads only the
:class:`~spikemap.envs.base.LidarEnv` interface of ``env.unwrapped``, so any
env implementing it can be mapped. Each reset and step it turns the env's
scan into labelled world-frame points (the paper's Algorithm 1 with ``M``
free points interpolated per ray, then the pose transform), feeds them to
the mapper and reads the mapper's grid back:

* for a ``Box`` observation space the observation *becomes* the grid scaled
  to ``[0, 0.5]`` with the agent's cell set to 1.0, float32
  ``(1, nx, ny)`` (the paper's MarsExplorer observation);
* for a ``Dict`` space an ``"ogm"`` key with the grid scaled to
  ``[0, 0.5]``, float32 ``(1, nx, ny)``, is added (the paper's race car).

``info`` carries ``ogm_memory_bytes`` (the mapper's memory size) and, with
``record_latency=True``, ``ogm_latency_s`` (the mapper's update plus grid
read for that step, wall-clock seconds). The latency is opt-in because it is
the one value that differs between two identical runs: gymnasium's
``check_env`` compares infos for determinism. The running totals
``ogm_updates`` / ``ogm_mean_latency_s`` are kept either way.

The wrapper records its constructor arguments
(``gymnasium.utils.RecordConstructorArgs``), so ``gym.make(env.spec)``
rebuilds it with the same mapper. A mapper *instance* is recorded as
itself, so an env rebuilt from the spec shares it with the original: pass a
name (and keyword arguments) where envs are rebuilt from specs (vector envs).

Example:
    >>> import gymnasium as gym
    >>> import spikemap.envs
    >>> from spikemap.wrappers import OccupancyGridObservation
    >>> env = OccupancyGridObservation(gym.make("spikemap/MarsExplorer-v0", level=1), "vsa")
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, float(obs[0, 0, 0]), sorted(k for k in info if k.startswith("ogm"))
    ((1, 20, 20), 1.0, ['ogm_memory_bytes'])
    >>> again = gym.make(env.spec)  # the spec keeps the mapper
    >>> type(again.mapper).__name__
    'VsaOgm'
"""

from __future__ import annotations

import time
from typing import Any, Optional, Union

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from spikemap._core import MAX_GRID_CELLS, paper_mapper_settings
from spikemap._typed import flag, pair
from spikemap.envs.base import LidarEnv
from spikemap.mappers import MAPPERS

#: The paper's MarsExplorer settings, used unless overridden by keyword:
#: VSA-OGM with D = 4096, length scale 3, 4 x 4 tiles; BHM with RBF
#: bandwidth gamma = 6 per m^2 (its other settings at the Bhm defaults). The
#: spiking mapper takes the VSA-OGM settings. Defined in Rust
#: (``VsaOgmConfig::default``, ``BhmConfig::default``). The race car's
#: settings (D = 10000, length scale 1, 8 tiles) are passed by its callers.
PAPER_MAPPER_SETTINGS: dict[str, dict[str, Any]] = paper_mapper_settings("mars")

#: Mapper names the wrapper accepts (those of :data:`spikemap.MAPPERS`).
MAPPER_NAMES = tuple(MAPPERS)


def resolve_mapper(
    mapper: Union[str, Any],
    world_bounds: tuple[float, float, float, float],
    resolution: float,
    **mapper_kwargs: Any,
) -> Any:
    """A mapper from a name (see :data:`spikemap.MAPPERS`; keyword arguments
    override :data:`PAPER_MAPPER_SETTINGS`) or an instance (checked against
    the world and returned), through :func:`spikemap.make_mapper`.

    Raises:
        spikemap.InvalidParameterError: for an unknown name, keyword
            arguments given with an instance, an instance over another world,
            or an object that is not a mapper.
    """
    from spikemap import InvalidParameterError, make_mapper

    bounds = tuple(float(b) for b in world_bounds)
    if isinstance(mapper, str):
        defaults = dict(PAPER_MAPPER_SETTINGS.get(mapper.lower(), {}))
        if "length_scale" in mapper_kwargs and "gamma" in defaults:
            # BHM takes its kernel width as either gamma or a length scale.
            del defaults["gamma"]
        kwargs = {**defaults, **mapper_kwargs}
        return make_mapper(mapper, bounds, float(resolution), **kwargs)
    instance = make_mapper(mapper, bounds, float(resolution), **mapper_kwargs)
    if not callable(getattr(instance, "memory_bytes", None)):
        raise InvalidParameterError(f"{mapper!r} is not a mapper (no memory_bytes() method)")
    return instance


class OccupancyGridObservation(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Replaces (``Box``) or augments (``Dict``) the observation with the
    occupancy grid a mapper builds from the env's LiDAR; see the module docs.

    Args:
        env: an env whose ``unwrapped`` implements
            :class:`~spikemap.envs.base.LidarEnv`.
        mapper: ``"vsa"``, ``"bhm"``, ``"spiking"`` or a mapper instance.
        obs_shape: ``(nx, ny)`` of the observed grid; default the mapper's.
            A larger shape pads the grid with "unknown" (0.25 after
            scaling) beyond its ``x_max``/``y_max`` edges, a smaller one
            crops it there, so one policy can see the maps of different
            worlds (multi-map training).
        record_latency: add ``info["ogm_latency_s"]`` each step (wall
            clock, so two identical runs differ in it).
        **mapper_kwargs: constructor arguments overriding the paper's
            settings (only with a name).

    Attributes:
        mapper: the mapper in use.
        ogm_updates: mapper updates since construction.
        ogm_total_latency_s: their summed latency (seconds).
        ogm_total_sq_latency_s: the sum of squared latencies (s^2), for
            the latency's standard deviation.

    Raises:
        TypeError: if the env does not implement ``LidarEnv`` or its
            observation space is neither ``Box`` nor ``Dict``.
    """

    def __init__(
        self,
        env: gym.Env,
        mapper: Union[str, Any] = "vsa",
        obs_shape: Optional[tuple[int, int]] = None,
        record_latency: bool = False,
        **mapper_kwargs: Any,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self, mapper=mapper, obs_shape=obs_shape, record_latency=record_latency, **mapper_kwargs
        )
        gym.Wrapper.__init__(self, env)
        self.record_latency = flag(record_latency, "record_latency")
        base = env.unwrapped
        if not isinstance(base, LidarEnv):
            raise TypeError(
                f"{type(base).__name__} does not implement spikemap.envs.LidarEnv "
                "(world_bounds, map_resolution, lidar_interpolation, lidar_scan(), agent_cell())"
            )
        from spikemap.geometry import scan_to_points

        self._scan_to_points = scan_to_points
        self._lidar: LidarEnv = base
        self.mapper = resolve_mapper(mapper, base.world_bounds, base.map_resolution, **mapper_kwargs)
        self._interpolation = int(base.lidar_interpolation)
        # Mappers with `update_scan` take the scan as ranges and angles and may
        # use the rays' structure (exact VSA-OGM sums each ray in closed form);
        # the result is the same as `update(*scan_points())`.
        self._update_scan = getattr(self.mapper, "update_scan", None)
        grid_shape = tuple(np.asarray(self.mapper.grid()).shape)
        if len(grid_shape) != 2:
            raise TypeError(f"mapper grid must be 2-D, got shape {grid_shape}")
        self._mapper_shape = grid_shape
        if obs_shape is not None:
            from spikemap import InvalidParameterError

            nx, ny = pair(obs_shape, "obs_shape")
            if min(nx, ny) < 1:
                raise InvalidParameterError(f"obs_shape must be (nx >= 1, ny >= 1), got {obs_shape}")
            if nx * ny > MAX_GRID_CELLS:
                raise InvalidParameterError(
                    f"obs_shape {(nx, ny)} has more than MAX_GRID_CELLS = {MAX_GRID_CELLS} cells"
                )
            grid_shape = (nx, ny)
        self._grid_shape = grid_shape
        inner = env.observation_space
        if isinstance(inner, spaces.Box):
            self._mode = "replace"
            self.observation_space = spaces.Box(0.0, 1.0, shape=(1, *grid_shape), dtype=np.float32)
        elif isinstance(inner, spaces.Dict):
            if "ogm" in inner.spaces:
                raise TypeError("the env's Dict observation already has an 'ogm' key")
            self._mode = "dict"
            self.observation_space = spaces.Dict(
                {
                    **inner.spaces,
                    "ogm": spaces.Box(0.0, 0.5, shape=(1, *grid_shape), dtype=np.float32),
                }
            )
        else:
            raise TypeError(
                f"observation space must be Box or Dict, got {type(inner).__name__}"
            )
        self.ogm_updates = 0
        self.ogm_total_latency_s = 0.0
        self.ogm_total_sq_latency_s = 0.0

    @property
    def ogm_mean_latency_s(self) -> float:
        """Mean mapper latency per update so far (seconds; 0 before any)."""
        return self.ogm_total_latency_s / self.ogm_updates if self.ogm_updates else 0.0

    def reset(
        self, *, seed: Optional[int] = None, options: Optional[dict[str, Any]] = None
    ) -> tuple[Any, dict[str, Any]]:
        """Resets the env and the mapper, then maps the first scan."""
        obs, info = self.env.reset(seed=seed, options=options)
        self.mapper.reset()
        return self._observe(obs, info)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Steps the env and maps the new scan."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        obs, info = self._observe(obs, info)
        return obs, reward, terminated, truncated, info

    def scan_points(self) -> tuple[np.ndarray, np.ndarray]:
        """The labelled world-frame point cloud of the env's current scan
        (what the next mapper update receives)."""
        scan = self._lidar.lidar_scan()
        return self._scan_to_points(
            scan.ranges, scan.angles, scan.max_range, self._interpolation, pose=scan.pose
        )

    def _observe(self, obs: Any, info: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
        start = time.perf_counter()
        if callable(self._update_scan):
            scan = self._lidar.lidar_scan()
            self._update_scan(scan.ranges, scan.angles, scan.max_range, self._interpolation, scan.pose)
        else:
            points, labels = self.scan_points()
            start = time.perf_counter()
            self.mapper.update(points, labels)
        grid = np.asarray(self.mapper.grid())
        latency = time.perf_counter() - start
        self.ogm_updates += 1
        self.ogm_total_latency_s += latency
        self.ogm_total_sq_latency_s += latency * latency
        if self._grid_shape == self._mapper_shape:
            ogm = (0.5 * grid).astype(np.float32, copy=False).reshape(1, *self._grid_shape)
        else:
            ogm = np.full((1, *self._grid_shape), 0.25, dtype=np.float32)
            nx = min(self._grid_shape[0], self._mapper_shape[0])
            ny = min(self._grid_shape[1], self._mapper_shape[1])
            ogm[0, :nx, :ny] = 0.5 * grid[:nx, :ny]
        if self._mode == "replace":
            ix, iy = self._lidar.agent_cell()
            if ix < self._grid_shape[0] and iy < self._grid_shape[1]:  # not cropped away
                ogm[0, ix, iy] = 1.0
            new_obs: Any = ogm
        else:
            new_obs = dict(obs)
            new_obs["ogm"] = ogm
        info = dict(info)
        if self.record_latency:
            info["ogm_latency_s"] = latency
        info["ogm_memory_bytes"] = int(self.mapper.memory_bytes())
        return new_obs, info
