"""spikemap: spiking-neural-network occupancy grid mapping.

The compiled core is :mod:`spikemap._core`; this package re-exports its
classes and adds the pure-Python parts (geometry helpers, envs, wrappers,
training, plots).
"""

from spikemap._core import (
    __version__,
    SpikemapError,
    InvalidInputError,
    InvalidParameterError,
    ShapeError,
    NonFiniteError,
    InvalidLabelError,
    IndexOutOfRangeError,
    StateFileError,
)

__all__ = [
    "__version__",
    "SpikemapError",
    "InvalidInputError",
    "InvalidParameterError",
    "ShapeError",
    "NonFiniteError",
    "InvalidLabelError",
    "IndexOutOfRangeError",
    "StateFileError",
]
