"""MarsExplorer as a gymnasium environment (dynamics in Rust).

A rebuild of Koutras et al. (2021) as the seed paper uses it: explore an
unknown ``N x N`` grid with a 32-ray LiDAR of range 6 cells. The dynamics,
layouts, LiDAR and rewards live in :mod:`spikemap._core`
(``spikemap::envs::mars``, whose docs give the exact rules and, under "What
the paper fixes and what is chosen here", every choice the paper leaves
open, with its measured effect on learning); this class adds
the spaces, gymnasium seeding and rendering, and the
:class:`~spikemap.envs.base.LidarEnv` interface for the mapping wrappers.

Levels: the paper's levels 1, 5 and 10 (20 x 20, 30 x 30, 40 x 40) take the
original MarsExplorer training levels of the same numbers with the map side
changed, as the paper's naming implies: a 3 x 3 grid of obstacle anchors
moved by up to 1, 2, 3 cells, with 1 x 1 blocks (levels 1 and 5) or 1..3
cells a side (level 10). ``size=N`` without a level gives the original's
default random mode (2 x 2 blocks, about 10% of the cells).

Observation: float32 ``(1, N, N)`` indexed ``[0, ix, iy]``: 0 unknown,
0.3 free, 1.0 obstacle, 0.6 agent. Actions ``Discrete(4)``: 0 ``+x``,
1 ``-x``, 2 ``+y``, 3 ``-y`` (right, left, up, down with y up). Reward (the
paper's, ``reward="paper"``): newly explored cells minus 0.5 per move, +100
on reaching 95% coverage (terminates), -100 for an invalid move, replacing
the rest (terminates). ``reward="original"`` uses the original code's
constants (0.2, 400 replacing, -400). Episodes are truncated after
``max_steps`` (default ``N**2``) steps.

Example:
    >>> import gymnasium as gym
    >>> import spikemap.envs
    >>> env = gym.make("spikemap/MarsExplorer-v0", level=1)
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, obs[0, 0, 0]
    ((1, 20, 20), np.float32(0.6))
    >>> obs, reward, terminated, truncated, info = env.step(0)
"""

from __future__ import annotations

from typing import Any, Optional, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from spikemap._core import MarsExplorerCore, mars_defaults
from spikemap._typed import integer, number, pair
from spikemap.envs.base import LidarScan

#: The Rust defaults (``spikemap::envs::MarsConfig`` of level 1) that the
#: constructor's signature shows; the level- or size-dependent ones
#: (layout, blocks, ``max_steps``) come from the core when left at None.
DEFAULTS: dict[str, Any] = mars_defaults(level=1)

# Colours of the rendered map (RGB).
_UNKNOWN = (40, 40, 46)
_UNKNOWN_OBSTACLE = (78, 52, 40)
_FREE = (222, 205, 170)
_OBSTACLE = (168, 62, 36)
_AGENT = (40, 110, 220)

# (dx, dy) of actions 0..3.
_MOVES = ((1, 0), (-1, 0), (0, 1), (0, -1))


def _action_index(action: Any) -> int:
    """The move index of ``action``: an int, a numpy integer or a 0-d (or
    one-element 1-d, as SB3 passes) integer array. Anything else, a float
    such as ``1.7`` included, is an error, never rounded or truncated.

    Raises:
        spikemap.InvalidParameterError: not an integer, or not in 0..3.
    """
    from spikemap import InvalidParameterError

    value = action
    if isinstance(value, np.ndarray) and value.size == 1 and value.ndim <= 1:
        value = value.reshape(())[()]
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise InvalidParameterError(
            f"action must be an integer in 0..3, got {action!r} ({type(action).__name__})"
        )
    if not 0 <= int(value) <= 3:
        raise InvalidParameterError(f"action must be 0, 1, 2 or 3, got {int(value)}")
    return int(value)


def _layout_array(layout: Any, size: int) -> np.ndarray:
    """A layout option as contiguous uint8 ``(size, size)``, 1 = obstacle.

    Raises:
        spikemap.ShapeError: not ``(size, size)``.
        spikemap.InvalidParameterError: values other than 0/1 (or
            False/True), NaN included.
    """
    from spikemap import InvalidParameterError, ShapeError

    arr = np.asarray(layout)
    if arr.shape != (size, size):
        raise ShapeError(f"layout has shape {arr.shape}, expected ({size}, {size})")
    if arr.dtype.kind not in "biuf":
        raise InvalidParameterError(f"layout must be numeric 0/1, got dtype {arr.dtype}")
    if not np.isin(arr, (0, 1)).all():
        raise InvalidParameterError("layout values must be 0 (free) or 1 (obstacle)")
    return np.ascontiguousarray(arr, dtype=np.uint8)


class MarsExplorerEnv(gym.Env):
    """The MarsExplorer grid world; see the module docs.

    Args:
        level: one of the paper's levels, 1 (20 x 20), 5 (30 x 30) or 10
            (40 x 40), with the original levels' grid layouts (3 x 3
            anchors; noise 1, 2, 3; blocks 1 x 1, 1 x 1, 1..3 x 1..3).
            Default 1 when ``size`` is not given either.
        size: any other map side (cells), random layout; exclusive with
            ``level``.
        layout: ``"random"`` (uniform anchors, the original's default
            mode) or ``"grid"`` (the original's level mode); default: the
            level's grid, or random with ``size``.
        grid: ``(rows, cols)`` anchors of the grid layout.
        noise: anchor offsets of the grid layout, uniform in
            ``{-noise, ..., noise - 1}`` per axis.
        n_blocks: obstacle blocks of the random layout; default keeps about
            10% of the cells blocked (the original's 12 blocks on 21 x 21,
            scaled with the area).
        block_size: ``(min, max)`` block side in cells, inclusive; default
            the level's, ``(2, 2)`` for the random layout.
        margin: block anchors lie in ``[margin, N - 1 - margin)`` (random)
            or span ``margin .. N - 1 - margin`` (grid).
        n_rays: LiDAR rays over 360 degrees.
        lidar_range: LiDAR range in cells.
        start: the agent's start cell ``(ix, iy)``; never blocked.
        max_steps: truncation limit; default ``N**2``.
        reward: ``"paper"`` or ``"original"`` constants.
        render_mode: ``None`` or ``"rgb_array"``.
        cell_pixels: side of one cell in the rendered image.

    Raises:
        spikemap.InvalidParameterError: for invalid settings.

    ``reset(options={"layout": array})`` starts on a given layout (``(N, N)``
    of 0 = free, 1 = obstacle) instead of a random one.

    Errors follow one rule: bad input raises before anything changes.
    ``step`` takes an integer action in 0..3 (Python or numpy integer, or a
    one-element integer array); floats, bools and anything out of range
    raise :class:`spikemap.InvalidParameterError`, as does stepping an
    ended episode. A layout of the wrong shape raises
    :class:`spikemap.ShapeError`; values other than 0/1 or a blocked start
    cell raise :class:`spikemap.InvalidParameterError`.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 8}

    def __init__(
        self,
        level: Optional[int] = None,
        size: Optional[int] = None,
        layout: Optional[str] = None,
        grid: Optional[Sequence[int]] = None,
        noise: Optional[int] = None,
        n_blocks: Optional[int] = None,
        block_size: Optional[Sequence[int]] = None,
        margin: int = DEFAULTS["margin"],
        n_rays: int = DEFAULTS["n_rays"],
        lidar_range: float = DEFAULTS["lidar_range"],
        start: Sequence[int] = DEFAULTS["start"],
        max_steps: Optional[int] = None,
        reward: str = DEFAULTS["reward"],
        render_mode: Optional[str] = None,
        cell_pixels: int = 16,
    ) -> None:
        from spikemap import InvalidParameterError

        if level is not None and size is not None:
            raise InvalidParameterError("pass either level or size, not both")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise InvalidParameterError(
                f"render_mode must be None or 'rgb_array', got {render_mode!r}"
            )
        if integer(cell_pixels, "cell_pixels") < 1:
            raise InvalidParameterError(f"cell_pixels must be >= 1, got {cell_pixels}")
        self.level = level if level is not None or size is not None else 1
        self._core_args: dict[str, Any] = dict(
            size=None if size is None else integer(size, "size"),
            level=None if level is None else integer(level, "level"),
            layout=layout,
            grid=None if grid is None else pair(grid, "grid"),
            noise=None if noise is None else integer(noise, "noise"),
            n_blocks=None if n_blocks is None else integer(n_blocks, "n_blocks"),
            block_size=None if block_size is None else pair(block_size, "block_size"),
            margin=integer(margin, "margin"),
            n_rays=integer(n_rays, "n_rays"),
            lidar_range=number(lidar_range, "lidar_range"),
            start=pair(start, "start"),
            max_steps=None if max_steps is None else integer(max_steps, "max_steps"),
            reward=reward,
        )
        self._core = MarsExplorerCore(**self._core_args)
        n = self._core.size
        self.size = n
        self.render_mode = render_mode
        self.cell_pixels = int(cell_pixels)
        self.observation_space = spaces.Box(0.0, 1.0, shape=(1, n, n), dtype=np.float32)
        self.action_space = spaces.Discrete(4)
        # The LidarEnv interface: one 1 m cell per grid cell, M = 1 as in the paper.
        self.world_bounds = (0.0, float(n), 0.0, float(n))
        self.map_resolution = 1.0
        self.lidar_interpolation = 1
        self._angles = self._core.angles()

    def __getstate__(self) -> dict[str, Any]:
        """Pickles mid-episode: the core's layout, explored map, agent,
        steps and ``done`` with the env's other attributes (its
        ``np_random`` included), so an unpickled copy continues the episode
        exactly (training checkpoints rely on it)."""
        state = {k: v for k, v in self.__dict__.items() if k != "_core"}
        c = self._core
        state["_episode"] = (c.obstacles(), c.explored_map(), c.agent_cell(), c.steps, c.done)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        state = dict(state)
        obstacles, explored, agent, steps, done = state.pop("_episode")
        self.__dict__.update(state)
        self._core = MarsExplorerCore(**self._core_args)
        self._core.restore_episode(obstacles, explored, agent, steps, done)

    @property
    def max_steps(self) -> int:
        """Steps after which an episode is truncated."""
        return self._core.max_steps

    def _info(self) -> dict[str, Any]:
        return {
            "explored_cells": self._core.explored_cells,
            "coverage": self._core.coverage,
            "agent_cell": self._core.agent_cell(),
        }

    def reset(
        self, *, seed: Optional[int] = None, options: Optional[dict[str, Any]] = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Starts an episode on a new random layout drawn from the env's
        seeded generator (or on ``options["layout"]``)."""
        layout = None
        if options and options.get("layout") is not None:
            layout = _layout_array(options["layout"], self.size)
        super().reset(seed=seed)
        if layout is not None:
            self._core.reset_with_layout(layout)
        else:
            self._core.reset(int(self.np_random.integers(0, 2**63 - 1)))
        return self._core.observation(), self._info()

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Moves one cell; see the module docs for the reward."""
        reward, terminated, truncated, new_cells, collision, out_of_bounds = self._core.step(
            _action_index(action)
        )
        info = self._info()
        info.update(new_cells=new_cells, collision=collision, out_of_bounds=out_of_bounds)
        return self._core.observation(), float(reward), terminated, truncated, info

    # -- LidarEnv -------------------------------------------------------

    def lidar_scan(self) -> LidarScan:
        """The scan taken after the last reset/step (ranges in cells = m)."""
        return LidarScan(
            ranges=self._core.ranges(),
            angles=self._angles,
            max_range=self._core.lidar_range,
            pose=self._core.agent_pose(),
        )

    def agent_cell(self) -> tuple[int, int]:
        """The agent's cell ``(ix, iy)``."""
        return self._core.agent_cell()

    def valid_actions(self) -> list[int]:
        """The actions that neither hit an obstacle nor leave the map from
        the agent's cell (read from the true layout: for baselines and
        masks, not an observation).

        Example:
            >>> env = MarsExplorerEnv(level=1)
            >>> _ = env.reset(options={"layout": np.zeros((20, 20))})
            >>> env.valid_actions()  # at the corner (0, 0): +x and +y
            [0, 2]
        """
        blocked = self._core.obstacles()
        ix, iy = self._core.agent_cell()
        n = self.size
        out = []
        for a, (dx, dy) in enumerate(_MOVES):
            tx, ty = ix + dx, iy + dy
            if 0 <= tx < n and 0 <= ty < n and not blocked[tx, ty]:
                out.append(a)
        return out

    def obstacles(self) -> np.ndarray:
        """The current layout, uint8 ``(N, N)`` indexed ``[ix, iy]``, 1 = obstacle."""
        return self._core.obstacles()

    # -- rendering --------------------------------------------------------

    def render(self) -> Optional[np.ndarray]:
        """With ``render_mode="rgb_array"``: an RGB uint8 image of the map
        (y up), explored cells bright, unexplored dim, the agent blue."""
        if self.render_mode != "rgb_array":
            return None
        obs = self._core.observation()[0]
        blocked = self._core.obstacles() != 0
        img = np.empty(obs.shape + (3,), dtype=np.uint8)
        img[...] = _UNKNOWN
        img[(obs == 0.0) & blocked] = _UNKNOWN_OBSTACLE
        img[np.isclose(obs, 0.3)] = _FREE
        img[obs == 1.0] = _OBSTACLE
        img[np.isclose(obs, 0.6)] = _AGENT
        # [ix, iy] -> image rows top to bottom = iy descending, columns = ix.
        img = np.transpose(img, (1, 0, 2))[::-1]
        k = self.cell_pixels
        return np.ascontiguousarray(np.repeat(np.repeat(img, k, axis=0), k, axis=1))
