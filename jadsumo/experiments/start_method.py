"""How the local executor starts the process of a run: a fresh process per run, without paying
the imports again.

With ``spawn`` every run's process is a new interpreter that imports numpy, pandas, scipy, numba
and jadsumo before it simulates: about 1.3 s of CPU per run, and 4 s where the environment has
no compiled bytecode (``uv sync`` compiles none unless asked, ``uv sync --compile-bytecode``
as ``.ci/run`` does, and ``PYTHONDONTWRITEBYTECODE`` keeps Python from caching it), against
14-18 s of a 7 200-s paper run. With ``forkserver`` a
server process, started once, imports :data:`PRELOAD` and then only forks: each run still gets
a fresh process of its own, forked from a server that has run no simulation and holds no run's
state, with the modules already imported (each run then loads numba's cached kernels itself).
The server is a new interpreter, not a fork of the caller, so nothing of the caller (threads,
a running SUMO, open files) reaches the runs.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from typing import Any, TypeVar

__all__ = ["PRELOAD", "process_map", "worker_context"]

R = TypeVar("R")

PRELOAD = ["jadsumo.experiments.run"]
"""The modules the server imports once (:func:`jadsumo.experiments.worker.run_one` imports
this one; it brings every layer a run needs)."""


def worker_context() -> Any:
    """The multiprocessing context of the local workers: ``forkserver`` with :data:`PRELOAD`
    where the platform has it, ``spawn`` elsewhere (Windows)."""
    if "forkserver" not in mp.get_all_start_methods():
        return mp.get_context("spawn")
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(PRELOAD)
    return ctx


def process_map(fn: Callable[..., R], *iterables: Iterable[Any], jobs: int = 1) -> list[R]:
    """``[fn(*args) for args in zip(*iterables)]``, ``jobs`` processes at a time
    (:func:`worker_context`); in this process when ``jobs`` <= 1 or there is at most one call.
    ``fn`` must be importable (a module-level function), its arguments and result picklable.
    The results keep the order of the arguments; the first exception raised is re-raised."""
    calls = list(zip(*iterables, strict=True))
    if jobs <= 1 or len(calls) <= 1:
        return [fn(*args) for args in calls]
    with ProcessPoolExecutor(min(jobs, len(calls)), mp_context=worker_context()) as pool:
        return list(pool.map(fn, *zip(*calls, strict=True)))
