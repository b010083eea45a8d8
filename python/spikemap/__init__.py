"""spikemap: spiking-neural-network occupancy grid mapping.

The compiled core is :mod:`spikemap._core`; this package re-exports its
classes and adds the pure-Python parts (geometry helpers, envs, wrappers,
training, plots). Importing it registers the gymnasium environments
(``spikemap/MarsExplorer-v0``, ``spikemap/RaceCar-v0``, ...; see
:mod:`spikemap.envs`), so ``gym.register_envs(spikemap)`` works as for other
env packages.

Example:
    >>> import spikemap
    >>> m = spikemap.VsaOgm(world_bounds=(0.0, 10.0, 0.0, 10.0), resolution=1.0, dim=256, tiles=2)
    >>> m.shape
    (10, 10)
"""

from spikemap._core import (
    Bhm,
    IndexOutOfRangeError,
    InternalError,
    InvalidInputError,
    InvalidLabelError,
    InvalidParameterError,
    NonFiniteError,
    Scene,
    ShapeError,
    SpikemapError,
    SpikingVsaOgm,
    StateFileError,
    VsaOgm,
    __version__,
    pearson,
    roc_auc,
    workload,
)
from spikemap._typed import WrongTypeError
from spikemap import envs, geometry
from spikemap.mappers import MAPPERS, make_mapper

__all__ = [
    "__version__",
    "VsaOgm",
    "Bhm",
    "SpikingVsaOgm",
    "make_mapper",
    "MAPPERS",
    "Scene",
    "workload",
    "roc_auc",
    "pearson",
    "geometry",
    "envs",
    "SpikemapError",
    "InvalidInputError",
    "InvalidParameterError",
    "ShapeError",
    "NonFiniteError",
    "InvalidLabelError",
    "IndexOutOfRangeError",
    "StateFileError",
    "WrongTypeError",
    "InternalError",
]
