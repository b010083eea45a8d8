"""The mappers and a factory that builds one by name.

Every mapper has the same interface: ``update(points, labels)``,
``update_scan(ranges, angles, max_range, interpolation, pose)``, ``grid()``
(occupancy probability in [0, 1], shape ``(nx, ny)``, 0.5 unknown),
``heatmaps()``, ``reset()``, ``memory_bytes()``, ``dropped_points``,
``save(path)`` / ``load(path)``, and pickling.

Example:
    >>> import numpy as np
    >>> from spikemap import make_mapper
    >>> m = make_mapper("vsa", world_bounds=(0.0, 8.0, 0.0, 8.0), dim=512, length_scale=1.0, tiles=2)
    >>> m.update(np.array([[2.5, 2.5], [6.5, 1.5]]), np.array([1, 0]))
    2
    >>> g = m.grid()
    >>> g.shape, bool(g[2, 2] > 0.5)
    ((8, 8), True)
"""

from __future__ import annotations

from typing import Any, Union

from spikemap._core import Bhm, InvalidParameterError, SpikingVsaOgm, VsaOgm

MapperLike = Union[VsaOgm, Bhm, SpikingVsaOgm]

MAPPERS: dict[str, type] = {"vsa": VsaOgm, "bhm": Bhm, "spiking": SpikingVsaOgm}
"""Mapper classes by the names the wrappers accept."""


def make_mapper(
    mapper: str | Any,
    world_bounds: tuple[float, float, float, float],
    resolution: float = 1.0,
    **kwargs: Any,
) -> Any:
    """Builds a mapper from its name (``"vsa"``, ``"bhm"``, ``"spiking"``), or
    checks and returns a mapper instance.

    Raises:
        InvalidParameterError: unknown name, or an instance whose world does
            not match ``world_bounds`` / ``resolution``, or keyword arguments
            given together with an instance.

    Example:
        >>> m = make_mapper("bhm", world_bounds=(0.0, 4.0, 0.0, 4.0))
        >>> m.name, m.shape
        ('bhm', (4, 4))
    """
    if isinstance(mapper, str):
        key = mapper.lower()
        if key not in MAPPERS:
            raise InvalidParameterError(
                f"unknown mapper {mapper!r}; choose one of {sorted(MAPPERS)} or pass a mapper instance"
            )
        return MAPPERS[key](world_bounds=world_bounds, resolution=resolution, **kwargs)
    for attr in ("update", "grid", "reset"):
        if not callable(getattr(mapper, attr, None)):
            raise InvalidParameterError(f"{mapper!r} is not a mapper (no {attr}() method)")
    if kwargs:
        raise InvalidParameterError("mapper keyword arguments cannot be applied to a mapper instance")
    bounds = getattr(mapper, "world_bounds", None)
    if bounds is not None and (
        tuple(float(b) for b in bounds) != tuple(float(b) for b in world_bounds)
        or float(getattr(mapper, "resolution", resolution)) != float(resolution)
    ):
        raise InvalidParameterError(
            f"mapper covers {tuple(bounds)} at {mapper.resolution} m, "
            f"but the environment needs {tuple(world_bounds)} at {resolution} m"
        )
    return mapper
