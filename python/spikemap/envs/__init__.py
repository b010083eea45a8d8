"""Environments with LiDAR, rebuilt with their dynamics in Rust.

Importing this package registers the gymnasium ids (``spikemap/...``).
"""

from spikemap.envs.base import LidarEnv, LidarScan

__all__ = ["LidarEnv", "LidarScan"]
