"""What an environment offers to the occupancy-grid wrappers.

An environment that wants a mapper on top of it exposes, on
``env.unwrapped``, the :class:`LidarEnv` protocol: the world bounds and
resolution of the occupancy grid, the number of free points interpolated per
ray, and the latest scan. :class:`spikemap.wrappers.OccupancyGridObservation`
reads nothing else, so any env implementing it can be mapped.

Conventions (those of :mod:`spikemap.geometry`): grids are indexed
``grid[ix, iy]``, ``ix`` along x from ``x_min``; ray angles are in the sensor
frame, counter-clockwise from the sensor's forward x axis; the pose is
``(x, y, yaw)`` in the world frame, metres and radians.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class LidarScan:
    """One LiDAR scan as the mappers consume it.

    Example:
        >>> import numpy as np
        >>> scan = LidarScan(np.array([1.0, 6.0]), np.array([0.0, np.pi]), 6.0, (2.5, 3.5, 0.0))
        >>> scan.ranges.shape
        (2,)
    """

    ranges: np.ndarray
    """Range per ray (m), shape (n,); ``max_range`` where nothing was hit."""
    angles: np.ndarray
    """Ray angle per ray (rad, sensor frame), shape (n,)."""
    max_range: float
    """Sensor range (m)."""
    pose: tuple[float, float, float]
    """Sensor pose ``(x, y, yaw)`` in the world frame."""


@runtime_checkable
class LidarEnv(Protocol):
    """The interface the occupancy-grid wrappers read from ``env.unwrapped``."""

    world_bounds: tuple[float, float, float, float]
    """``(x_min, x_max, y_min, y_max)`` of the occupancy grid (m)."""
    map_resolution: float
    """Cell side of the occupancy grid (m)."""
    lidar_interpolation: int
    """Free points interpolated per ray (the paper's M)."""

    def lidar_scan(self) -> LidarScan:
        """The scan taken at the current state (after the last reset/step)."""
        ...

    def agent_cell(self) -> tuple[int, int]:
        """The agent's cell ``(ix, iy)`` in the occupancy grid."""
        ...
