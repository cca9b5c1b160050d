"""The ``jadsumo`` console command: single-threaded BLAS for this process (and the worker
processes it starts), then the command line.

The EKF's matrices are small (~100 x 100): multi-threaded BLAS only adds overhead there, and
parallel runs use one process per simulation. The variables are set here, before numpy is
imported, and only where the user has not set them; importing :mod:`jadsumo` from Python sets
nothing.
"""

from __future__ import annotations

import os

BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def main() -> int:
    for var in BLAS_THREAD_VARIABLES:
        os.environ.setdefault(var, "1")
    from jadsumo.cli.commands import main as run_command

    return run_command()
