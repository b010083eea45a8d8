"""Environments with LiDAR, rebuilt with their dynamics in Rust.

Importing this package registers the gymnasium ids (``spikemap/...``).
"""

from spikemap.envs.base import LidarEnv, LidarScan

__all__ = ["LidarEnv", "LidarScan"]

import gymnasium as _gym

_gym.register(
    id="spikemap/RaceCar-v0",
    entry_point="spikemap.envs.racecar:RaceCarEnv",
    disable_env_checker=False,
)
