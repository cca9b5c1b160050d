"""Numeric building blocks shared by every layer: the float-array types and the numba wrapper.

Nothing here knows about traffic; it only keeps one definition of what several modules need.
"""

from __future__ import annotations

import functools
import hashlib
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar, cast

import numba
import numpy as np
from numba.core.caching import CompileResultCacheImpl, FunctionCache
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "COMPILED_SOURCES",
    "FloatArray",
    "FloatLike",
    "as_f64",
    "compiled_sources_digest",
    "njit",
]

FloatArray = NDArray[np.float64]
"""A float64 numpy array."""

FloatLike = ArrayLike
"""Input values: a float or a float array (anything ``np.asarray(x, np.float64)`` accepts)."""

_F = TypeVar("_F", bound=Callable[..., Any])


def as_f64(x: FloatLike) -> FloatArray:
    """``x`` as a float64 array, without copying when it already is one."""
    return np.asarray(x, dtype=np.float64)


COMPILED_SOURCES = (
    "numeric.py",
    "units.py",
    "truth/fuel.py",
    "truth/loops.py",
    "truth/kernel.py",
    "truth/substep_kernel.py",
    "estimation/ekf_kernel.py",
)
"""The package's files whose code or constants end up in compiled machine code: every module
with a compiled function, and the modules whose names those functions use (numba freezes a
global constant, and links a called compiled function, into the caller's machine code).
``tests/test_numeric.py`` checks that the list is complete."""


@functools.cache
def compiled_sources_digest() -> str:
    """SHA-256 over the contents of :data:`COMPILED_SOURCES` (read once per process)."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for name in COMPILED_SOURCES:
        h.update(name.encode() + b"\0" + (root / name).read_bytes() + b"\0")
    return h.hexdigest()


class _SourcesCacheImpl(CompileResultCacheImpl):
    """numba's cache of one function, its freshness stamped by every compiled source.

    numba keys a cached function on its own file alone: a compiled function that calls one
    of another file (the kernel calls the fuel model), or uses a constant from it, would load
    stale machine code after that file changed. The stamp here is numba's own (the content
    hash of the function's file) together with :func:`compiled_sources_digest`, so editing any
    of :data:`COMPILED_SOURCES` recompiles every cached function of the package once.
    """

    def __init__(self, py_func: Callable[..., Any]) -> None:
        super().__init__(py_func)
        stamp = (self._locator.get_source_stamp(), compiled_sources_digest())
        self._locator.get_source_stamp = lambda: stamp


class _SourcesFunctionCache(FunctionCache):
    _impl_class = _SourcesCacheImpl


def njit(fn: _F | None = None, *, fastmath: Any = False) -> Any:
    """``numba.njit(cache=True, error_model="numpy")`` that keeps the Python signature for type
    checkers, with a cache that is never stale (:class:`_SourcesCacheImpl`).

    ``error_model="numpy"``: float division by zero gives ``inf``/``nan`` as in numpy instead
    of raising ``ZeroDivisionError``; no effect on any other result. The machine code is
    stored beside the module (or in ``$NUMBA_CACHE_DIR``) and loaded by later processes until
    one of :data:`COMPILED_SOURCES` changes. ``fastmath`` as numba's (e.g. ``{"contract"}``);
    use as ``@njit`` or ``@njit(fastmath=...)``.
    """

    def wrap(f: _F) -> _F:
        dispatcher: Any = numba.njit(error_model="numpy", fastmath=fastmath)(f)
        dispatcher._cache = _SourcesFunctionCache(f)  # what cache=True sets, stamped by sources
        return cast(_F, dispatcher)

    return wrap if fn is None else wrap(fn)
