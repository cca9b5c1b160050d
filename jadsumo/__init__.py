"""jadsumo: jam-absorption driving with data assimilation, co-simulated with Eclipse SUMO."""

import os

# The EKF's matrices are small (~100 x 100): multi-threaded BLAS only adds overhead there, and
# parallel runs use one process per simulation. Single-threaded unless the user says otherwise
# (effective when jadsumo is imported before numpy, as the command line does).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

__version__ = "0.1.0"
