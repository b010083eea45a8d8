"""LiDAR scans to labelled point clouds, and the grid convention.

Grid convention (shared by every mapper, env and wrapper): the world is
``[x_min, x_max) x [y_min, y_max)`` in metres, cut into square cells of side
``resolution``; ``nx = ceil((x_max - x_min) / resolution)``. Grids are arrays
indexed ``grid[ix, iy]`` of shape ``(nx, ny)``, ``ix`` running along x from
``x_min``. Cell ``(ix, iy)`` covers ``[x_min + ix*res, x_min + (ix+1)*res)``
along x (likewise along y). To draw a grid with y up use
``plt.imshow(grid.T, origin="lower")``.

Scan conversion (the paper's Algorithm 1 and what follows it): each ray's end
point gets label 1, or 0 where the ray returned ``max_range``; ``M =
interpolation`` free points (label 0) lie evenly along each ray at fractions
``j / (M + 1)``; everything is moved to the world frame by the pose
``(x, y, yaw)``. Angle conventions: ``"standard"`` (default) puts a ray at
``(r cos t, r sin t)``, counter-clockwise from the sensor's forward axis as in
ROS; ``"paper"`` is Algorithm 1 as printed, ``(r sin t, r cos t)``.

Example:
    >>> import numpy as np
    >>> from spikemap.geometry import scan_to_points, full_circle_angles
    >>> angles = full_circle_angles(4)
    >>> points, labels = scan_to_points([1.0, 6.0, 2.0, 6.0], angles, max_range=6.0,
    ...                                 interpolation=1, pose=(10.0, 10.0, 0.0))
    >>> points.shape, labels.tolist()
    ((8, 2), [1, 0, 1, 0, 0, 0, 0, 0])
    >>> points[0].tolist(), points[4].tolist()
    ([11.0, 10.0], [10.5, 10.0])
"""

from __future__ import annotations

from spikemap._core import cell_of as _cell_of
from spikemap._core import fov_angles, full_circle_angles, scan_to_points

__all__ = ["scan_to_points", "full_circle_angles", "fov_angles", "cell_of"]


def cell_of(
    x: float, y: float, world_bounds: tuple[float, float, float, float], resolution: float
) -> tuple[int, int] | None:
    """The cell ``(ix, iy)`` holding ``(x, y)``, or ``None`` outside the world:
    the cell the mappers put the point in (``floor((x - x_min) / resolution)``,
    the last cell for a point in the world's last partial cell).

    Raises:
        InvalidParameterError: bounds or resolution no mapper takes.

    Example:
        >>> cell_of(2.5, 0.2, (0.0, 10.0, 0.0, 5.0), 1.0)
        (2, 0)
        >>> cell_of(1.0, 1.0, (0.0, 2.0, 0.0, 2.0), 0.1)
        (10, 10)
        >>> cell_of(10.0, 0.2, (0.0, 10.0, 0.0, 5.0), 1.0) is None
        True
    """
    return _cell_of(x, y, world_bounds, resolution)
