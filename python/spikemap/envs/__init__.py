"""Environments with LiDAR, rebuilt with their dynamics in Rust.

Importing :mod:`spikemap` (or this package) registers the gymnasium ids,
each with its time limit (``max_episode_steps``, from the Rust defaults):

=====================================  ==========================  ==================
id                                     env                         max_episode_steps
=====================================  ==========================  ==================
``spikemap/MarsExplorer-v0``           level 1, 20 x 20            400
``spikemap/MarsExplorer-Level5-v0``    level 5, 30 x 30            900
``spikemap/MarsExplorer-Level10-v0``   level 10, 40 x 40           1600
``spikemap/RaceCar-v0``                race car, 120 s of 10 ms    12000
=====================================  ==========================  ==================

Under :func:`gymnasium.make` the ``TimeLimit`` wrapper is the one step limit
(the env's own ``max_steps`` / ``time_limit_s`` is switched off), so
``gym.make(id, max_episode_steps=n)`` changes it. Each MarsExplorer id fixes
its level; a ``level`` other than the id's, a ``size``, or the env's own
limit (``max_steps``, ``time_limit_s``) is refused with a pointer to the
right id or to the env class, which takes any size and truncates itself.

Example:
    >>> import gymnasium as gym
    >>> import spikemap
    >>> gym.register_envs(spikemap)
    >>> env = gym.make("spikemap/MarsExplorer-Level5-v0")
    >>> env.spec.max_episode_steps, env.unwrapped.size
    (900, 30)
"""

from __future__ import annotations

from typing import Any, Callable

import gymnasium

from spikemap._core import mars_defaults, racecar_defaults
from spikemap.envs.base import LidarEnv, LidarScan

__all__ = ["LidarEnv", "LidarScan", "MARS_LEVEL_IDS", "RACECAR_ID"]

#: The MarsExplorer id of each paper level.
MARS_LEVEL_IDS: dict[int, str] = {
    1: "spikemap/MarsExplorer-v0",
    5: "spikemap/MarsExplorer-Level5-v0",
    10: "spikemap/MarsExplorer-Level10-v0",
}
#: The race car's id.
RACECAR_ID = "spikemap/RaceCar-v0"

# The env's own limit under gym.make: never reached, TimeLimit truncates.
_NO_STEP_LIMIT = 2**62
_NO_TIME_LIMIT_S = 1e300


def _refuse(env_id: str, key: str, hint: str) -> None:
    from spikemap import InvalidParameterError

    raise InvalidParameterError(f"{env_id} does not take {key}=: {hint}")


def _mars_entry(level: int) -> Callable[..., gymnasium.Env]:
    env_id = MARS_LEVEL_IDS[level]

    def make(**kwargs: Any) -> gymnasium.Env:
        from spikemap.envs.mars import MarsExplorerEnv

        from spikemap._typed import integer

        # Typed first: level=True or 5.0 would pass `!=` as 1 or 5.
        other = integer(kwargs.pop("level", level), "level")
        if other != level:
            hint = (
                f"use {MARS_LEVEL_IDS[other]!r}" if other in MARS_LEVEL_IDS
                else "the paper's levels are 1, 5 and 10"
            )
            _refuse(env_id, "level", f"it is level {level}; {hint}")
        if "size" in kwargs:
            _refuse(env_id, "size", "build spikemap.envs.mars.MarsExplorerEnv(size=N) for "
                    "other map sides (it truncates after N**2 steps itself)")
        if "max_steps" in kwargs:
            _refuse(env_id, "max_steps", "pass max_episode_steps= to gymnasium.make")
        return MarsExplorerEnv(level=level, max_steps=_NO_STEP_LIMIT, **kwargs)

    make.__name__ = make.__qualname__ = f"make_mars_explorer_level{level}"
    make.__doc__ = f"Entry point of {env_id}: MarsExplorerEnv(level={level}) without its own limit."
    return make


def _make_racecar(**kwargs: Any) -> gymnasium.Env:
    """Entry point of ``spikemap/RaceCar-v0``: RaceCarEnv without its own time limit."""
    from spikemap.envs.racecar import RaceCarEnv

    if "time_limit_s" in kwargs:
        _refuse(RACECAR_ID, "time_limit_s",
                "pass max_episode_steps= (10 ms steps) to gymnasium.make")
    return RaceCarEnv(time_limit_s=_NO_TIME_LIMIT_S, **kwargs)


make_mars_explorer_level1 = _mars_entry(1)
make_mars_explorer_level5 = _mars_entry(5)
make_mars_explorer_level10 = _mars_entry(10)
make_racecar = _make_racecar

for _level, _id in MARS_LEVEL_IDS.items():
    gymnasium.register(
        id=_id,
        entry_point=f"spikemap.envs:make_mars_explorer_level{_level}",
        max_episode_steps=mars_defaults(level=_level)["max_steps"],
    )

_RACECAR = racecar_defaults()
gymnasium.register(
    id=RACECAR_ID,
    entry_point="spikemap.envs:make_racecar",
    max_episode_steps=round(_RACECAR["time_limit_s"] / _RACECAR["dt_s"]),
)
