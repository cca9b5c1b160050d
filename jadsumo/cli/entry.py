"""The ``jadsumo`` console command: single-threaded BLAS for this process (and the worker
processes it starts), then the command line.

The estimators' matrices are small: multi-threaded BLAS only adds overhead there
(:mod:`jadsumo.threads`). The variables are set here, before numpy is imported, and only where
the user has not set them; importing :mod:`jadsumo` from Python sets nothing.
"""

from __future__ import annotations

import os

from jadsumo.threads import BLAS_THREAD_VARIABLES


def main() -> int:
    for var in BLAS_THREAD_VARIABLES:
        os.environ.setdefault(var, "1")
    from jadsumo.cli.commands import main as run_command

    return run_command()
