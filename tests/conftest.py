"""Test session set-up: single-threaded BLAS, as the ``jadsumo`` command sets for itself
(:mod:`jadsumo.cli.entry`), before anything imports numpy."""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
