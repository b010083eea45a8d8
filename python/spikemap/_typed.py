"""Typed readers of settings that come from files or keyword arguments
(protocols, training settings, evaluations): a value of the wrong type is
refused with :class:`WrongTypeError` instead of converted, because the
conversions Python offers lose data without a word (``int(1000.5)`` drops
half a step, ``bool("false")`` is true, ``int(True)`` is 1).

Example:
    >>> from spikemap._typed import integer, number
    >>> integer(3, "steps"), number(1, "gamma")
    (3, 1.0)
    >>> integer(2.5, "steps")
    Traceback (most recent call last):
    ...
    spikemap._typed.WrongTypeError: steps must be an integer, got 2.5
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from typing import Any

import numpy as np

from spikemap._core import InvalidParameterError


class WrongTypeError(InvalidParameterError, TypeError):
    """A setting of the wrong type: an :class:`~spikemap.InvalidParameterError`
    (so a ``ValueError``, like every bad input) that is also a ``TypeError``,
    Python's convention for a value of the wrong type."""


def integer(value: Any, what: str) -> int:
    """``value`` as an int if it is an integer (numpy's too), not a bool."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise WrongTypeError(f"{what} must be an integer, got {value!r}")
    return int(value)


def number(value: Any, what: str) -> float:
    """``value`` as a float if it is a finite real number, not a bool."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise WrongTypeError(f"{what} must be a finite number, got {value!r}")
    return float(value)


def flag(value: Any, what: str) -> bool:
    """``value`` if it is a bool (numpy's too)."""
    if not isinstance(value, (bool, np.bool_)):
        raise WrongTypeError(f"{what} must be true or false, got {value!r}")
    return bool(value)


def text(value: Any, what: str) -> str:
    """``value`` if it is a str."""
    if not isinstance(value, str):
        raise WrongTypeError(f"{what} must be a string, got {value!r}")
    return value


#: The largest seed: numpy's legacy seeding (which stable-baselines3 uses)
#: takes 32-bit seeds only.
MAX_SEED = 2**32 - 1


def seed(value: Any, what: str) -> int:
    """``value`` as an int if it is an integer seed in ``[0, MAX_SEED]``
    (:class:`WrongTypeError` for another type, else
    :class:`~spikemap.InvalidParameterError` out of range)."""
    value = integer(value, what)
    if value < 0:
        raise InvalidParameterError(f"{what} must be >= 0, got {value}")
    if value > MAX_SEED:
        raise InvalidParameterError(f"{what} must be <= {MAX_SEED} (2^32 - 1), got {value}")
    return value


def pair(value: Any, what: str) -> tuple[int, int]:
    """``value`` as two ints if it is a sequence (or 1-d array) of two
    integers: a shape, block sizes, a cell."""
    if isinstance(value, np.ndarray) and value.ndim == 1:
        value = tuple(value)
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or len(value) != 2:
        raise WrongTypeError(f"{what} must be two integers, got {value!r}")
    try:
        return integer(value[0], what), integer(value[1], what)
    except WrongTypeError:
        raise WrongTypeError(f"{what} must be two integers, got {value!r}") from None
