"""Numeric building blocks shared by every layer: the float-array types and the numba wrapper.

Nothing here knows about traffic; it only keeps one definition of what several modules need.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["FloatArray", "FloatLike", "as_f64", "njit"]

FloatArray = NDArray[np.float64]
"""A float64 numpy array."""

FloatLike = ArrayLike
"""Input values: a float or a float array (anything ``np.asarray(x, np.float64)`` accepts)."""

_F = TypeVar("_F", bound=Callable[..., Any])


def as_f64(x: FloatLike) -> FloatArray:
    """``x`` as a float64 array, without copying when it already is one."""
    return np.asarray(x, dtype=np.float64)


def njit(fn: _F) -> _F:
    """``numba.njit(cache=True, error_model="numpy")`` that keeps the Python signature for type
    checkers.

    ``error_model="numpy"``: float division by zero gives ``inf``/``nan`` as in numpy instead
    of raising ``ZeroDivisionError``; no effect on any other result. ``cache=True`` stores the
    machine code beside the module (or in ``$NUMBA_CACHE_DIR``).
    """
    return cast(_F, numba.njit(cache=True, error_model="numpy")(fn))
