"""How many threads BLAS may use: one, for a run's own process, unless the user chose.

The estimators' matrices are small (~100 x 100, a few hundred flops per entry): a threaded BLAS
only adds synchronisation there, and much more when the CPUs are shared with other runs (the
EnKF's period went from 62 to 535 ms on the 2 shared cores of the development machine with
OpenBLAS's default threads). Parallel runs use one process per simulation instead.

* The console command sets the :data:`BLAS_THREAD_VARIABLES` to 1 for its process, and so for
  every worker it starts, before numpy is imported (:mod:`jadsumo.cli.entry`), where the user
  has not set them.
* From Python, importing :mod:`jadsumo` changes nothing. A run, an estimate or an estimator
  comparison then holds BLAS at one thread for its own duration (:func:`single_threaded_blas`,
  threadpoolctl's limit on numpy's and scipy's BLAS, restored afterwards), unless one of the
  variables is set, which is the user's choice and is kept. SUMO's own BLAS (bundled with
  libsumo, loaded when a simulation starts) is SUMO's business and left as it is.

This module imports nothing heavy, so the console command can read the names before numpy.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["BLAS_THREAD_VARIABLES", "blas_threads_chosen", "single_threaded_blas"]

BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
"""The environment variables through which a user chooses BLAS's thread count."""


def blas_threads_chosen() -> bool:
    """Whether the environment sets one of :data:`BLAS_THREAD_VARIABLES`."""
    return any(os.environ.get(var) for var in BLAS_THREAD_VARIABLES)


@contextmanager
def single_threaded_blas() -> Iterator[None]:
    """BLAS at one thread in this process for the block, then as before; nothing changes when
    the user set a thread count (see the module doc)."""
    if blas_threads_chosen():
        yield
        return
    import scipy.linalg  # noqa: F401  (loads scipy's BLAS, so that the limit covers it too)
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        yield
