"""Environments with LiDAR, rebuilt with their dynamics in Rust.

Importing this package registers the gymnasium ids (``spikemap/...``).
"""

import gymnasium

from spikemap.envs.base import LidarEnv, LidarScan

__all__ = ["LidarEnv", "LidarScan"]

gymnasium.register(
    id="spikemap/MarsExplorer-v0",
    entry_point="spikemap.envs.mars:MarsExplorerEnv",
)

gymnasium.register(
    id="spikemap/RaceCar-v0",
    entry_point="spikemap.envs.racecar:RaceCarEnv",
)
