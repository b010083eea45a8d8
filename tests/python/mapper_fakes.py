"""Test doubles for the mapping wrapper: a counting mapper with the
spikemap mapper interface, and a small env with a Dict observation.

Kept in the tests only; the real mappers are `spikemap.VsaOgm` and
`spikemap.Bhm`.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from spikemap.envs.base import LidarScan


class CountingMapper:
    """Per cell: P(occupied) = (hits + 1) / (hits + frees + 2) once seen,
    0.5 while unseen. Remembers the last batch it received."""

    def __init__(self, world_bounds, resolution=1.0):
        self.world_bounds = tuple(world_bounds)
        self.resolution = float(resolution)
        x0, x1, y0, y1 = self.world_bounds
        self.shape = (
            int(math.ceil((x1 - x0) / resolution)),
            int(math.ceil((y1 - y0) / resolution)),
        )
        self.reset_calls = 0
        self.reset()
        self.reset_calls = 0

    def reset(self):
        self.hits = np.zeros(self.shape)
        self.frees = np.zeros(self.shape)
        self.dropped_points = 0
        self.last_points = None
        self.last_labels = None
        self.reset_calls += 1

    def update(self, points, labels):
        points = np.asarray(points, dtype=np.float64)
        labels = np.asarray(labels)
        self.last_points, self.last_labels = points.copy(), labels.copy()
        x0, _, y0, _ = self.world_bounds
        ix = np.floor((points[:, 0] - x0) / self.resolution).astype(int)
        iy = np.floor((points[:, 1] - y0) / self.resolution).astype(int)
        inside = (ix >= 0) & (iy >= 0) & (ix < self.shape[0]) & (iy < self.shape[1])
        self.dropped_points += int((~inside).sum())
        np.add.at(self.hits, (ix[inside], iy[inside]), labels[inside] == 1)
        np.add.at(self.frees, (ix[inside], iy[inside]), labels[inside] == 0)

    def grid(self):
        return (self.hits + 1.0) / (self.hits + self.frees + 2.0)

    def heatmaps(self):
        return self.hits.copy(), self.frees.copy()

    def memory_bytes(self):
        return self.hits.nbytes + self.frees.nbytes


class DictLidarEnv(gym.Env):
    """A 10 m x 6 m room with a wall at x = 6; the agent drives along x.
    Dict observation (like the race car): its pose."""

    def __init__(self):
        self.observation_space = spaces.Dict(
            {"pose": spaces.Box(-np.inf, np.inf, shape=(3,), dtype=np.float64)}
        )
        self.action_space = spaces.Discrete(2)
        self.world_bounds = (0.0, 10.0, 0.0, 6.0)
        self.map_resolution = 1.0
        self.lidar_interpolation = 3
        self.x = 2.5

    def _obs(self):
        return {"pose": np.array([self.x, 3.0, 0.0])}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = 2.5
        return self._obs(), {}

    def step(self, action):
        self.x = min(self.x + 0.5 * int(action), 5.5)
        return self._obs(), 0.0, False, False, {}

    def lidar_scan(self):
        angles = np.array([0.0, np.pi / 2, np.pi])
        ranges = np.array([6.0 - self.x, 4.0, 4.0])  # wall at x = 6 ahead, nothing else in range
        return LidarScan(ranges, angles, 4.0, (self.x, 3.0, 0.0))

    def agent_cell(self):
        return int(self.x), 3

