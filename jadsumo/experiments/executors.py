"""Where runs execute: one SUMO simulation per process, locally or as Ray tasks.

Both backends run the same worker, :func:`run_one`, on the same :class:`Run` objects (a name and
a resolved, validated :class:`~jadsumo.scenario.schema.Scenario`), so they give the same results.

* ``local``: one fresh process per run (libsumo is one simulation per process), at most ``jobs``
  at a time, forked from a server that imported a run's modules once (``start_method.py``). A
  worker that dies (killed, out of memory) fails only its own run.
* ``ray``: one Ray task per run with one CPU and ``max_calls=1`` (a fresh worker process per
  run), on an existing cluster (``address``) or a local one started for the sweep.

A run whose directory is already complete is skipped by the worker (resume); a run directory is
complete or absent (:func:`jadsumo.rundir.atomic_dir`), so an interrupted sweep loses no
completed run: Ctrl-C stops the workers, removes their unfinished temporary directories and
raises :class:`KeyboardInterrupt` to the caller.
"""

from __future__ import annotations

import math
import os
import signal
import sys
import time
from collections.abc import Iterable
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any, Protocol

from tqdm import tqdm

from jadsumo.experiments.start_method import worker_context
from jadsumo.experiments.worker import Result, Run, Worker, remove_unfinished, run_one

BACKENDS = ("local", "ray")


class Progress:
    """Runs done / total with an ETA: a tqdm bar on a terminal, one line per run otherwise."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.total, self.done, self.enabled = total, 0, enabled
        self.t0 = time.monotonic()
        self.tty = enabled and sys.stderr.isatty()
        self.bar = tqdm(total=total, unit="run", desc="runs", disable=not self.tty)

    def eta_s(self) -> float:
        """Seconds left at the pace so far (NaN before the first run finished)."""
        if self.done == 0:
            return math.nan
        return (time.monotonic() - self.t0) / self.done * (self.total - self.done)

    def update(self, result: Result) -> None:
        self.done += 1
        if self.tty:
            self.bar.update(1)
        elif self.enabled:
            eta = self.eta_s()
            left = "" if math.isnan(eta) else f", ETA {eta / 60:.1f} min"
            error = f": {result['error']}" if "error" in result else ""
            print(
                f"[{self.done}/{self.total}] {result['case']} {result['status']}{error}{left}",
                file=sys.stderr,
                flush=True,
            )

    def close(self) -> None:
        self.bar.close()


class Executor(Protocol):
    """Runs a list of :class:`Run` and returns one result dict per run, in any order."""

    def map(self, runs: list[Run], out_dir: Path, progress: bool = True) -> list[Result]: ...


# --------------------------------------------------------------------------- local


def _child(conn: Connection, worker: Worker, run: Run, out_dir: str) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides what Ctrl-C stops
    try:
        result = worker(run, out_dir)
    except BaseException as exc:  # a worker that raises instead of reporting
        result = {"case": run.name, "status": "failed", "error": f"{type(exc).__name__}: {exc}"}
    conn.send(result)
    conn.close()


def _death(exitcode: int | None) -> str:
    if exitcode is not None and exitcode < 0:
        return f"worker process died: killed by {signal.Signals(-exitcode).name}"
    return f"worker process died: exit status {exitcode}"


def _stop(proc: Any) -> None:
    """Terminate a worker process (SIGTERM, then SIGKILL after 10 s) and reap it."""
    proc.terminate()
    proc.join(timeout=10)
    if proc.is_alive():
        proc.kill()
        proc.join()


def _timed_out(run: Run, timeout_s: float) -> Result:
    return {
        "case": run.name,
        "status": "failed",
        "error": f"timed out after {timeout_s:g} s (--run-timeout); the run was stopped",
    }


@dataclass
class LocalExecutor:
    """One fresh process per run, at most ``jobs`` at a time; a run still going after
    ``run_timeout_s`` [s] is stopped and fails alone (None: no limit)."""

    jobs: int = 2
    worker: Worker = run_one
    run_timeout_s: float | None = None

    def map(self, runs: list[Run], out_dir: Path, progress: bool = True) -> list[Result]:
        out_dir.mkdir(parents=True, exist_ok=True)
        ctx = worker_context()
        pending = list(reversed(runs))
        running: dict[int, tuple[Any, Connection, Run]] = {}
        started: dict[int, float] = {}
        results: list[Result] = []
        bar = Progress(len(runs), progress)
        limit = self.run_timeout_s
        try:
            while pending or running:
                while pending and len(running) < self.jobs:
                    run = pending.pop()
                    recv, send = ctx.Pipe(duplex=False)
                    proc = ctx.Process(
                        target=_child, args=(send, self.worker, run, str(out_dir)), daemon=True
                    )
                    proc.start()
                    send.close()
                    running[proc.sentinel] = (proc, recv, run)
                    started[proc.sentinel] = time.monotonic()
                timeout = None
                if limit is not None:
                    first = min(started[s] for s in running)
                    timeout = max(0.0, first + limit - time.monotonic())
                ready = [s for s in wait(list(running), timeout=timeout) if isinstance(s, int)]
                if not ready and limit is not None:
                    now = time.monotonic()
                    for sentinel in [s for s in running if now - started[s] >= limit]:
                        proc, recv, run = running.pop(sentinel)
                        _stop(proc)
                        recv.close()
                        remove_unfinished(out_dir, run.name)
                        results.append(_timed_out(run, limit))
                        bar.update(results[-1])
                    continue
                for sentinel in ready:
                    proc, recv, run = running.pop(sentinel)
                    result: Result | None = None
                    if recv.poll():
                        try:
                            result = recv.recv()
                        except EOFError:
                            result = None
                    proc.join()
                    recv.close()
                    if result is None:
                        remove_unfinished(out_dir, run.name)
                        died = _death(proc.exitcode)
                        result = {"case": run.name, "status": "failed", "error": died}
                    results.append(result)
                    bar.update(result)
        except BaseException:
            for proc, _recv, _run in running.values():
                proc.terminate()
            for proc, recv, run in running.values():
                _stop(proc)
                recv.close()
                remove_unfinished(out_dir, run.name)
            raise
        finally:
            bar.close()
        return results


# --------------------------------------------------------------------------- Ray


def _import_ray() -> Any:
    """Ray, imported with its ``uv run`` hook off: workers then use this interpreter and the
    installed jadsumo (with its compiled numba cache), not an environment Ray would build from
    a copy of the working directory (without the ``ray`` extra, so its workers die). Ray reads
    the switch when it is imported, so it is set just before, and only for the Ray backend."""
    os.environ.setdefault("RAY_ENABLE_UV_RUN_RUNTIME_ENV", "0")
    import ray

    return ray


def ray_available() -> bool:
    try:
        _import_ray()
    except ImportError:
        return False
    return True


@dataclass
class RayExecutor:
    """One Ray task per run (one CPU, ``max_calls=1``), on ``address`` or a local cluster.

    ``address=None`` starts a local cluster with ``jobs`` CPUs for the sweep and stops it
    afterwards; otherwise the sweep connects to the existing cluster (``"auto"``,
    ``"HOST:PORT"`` or ``"ray://HOST:10001"``), which must see the same ``out_dir`` (a shared
    file system) and have jadsumo installed.
    """

    jobs: int = 2
    address: str | None = None
    worker: Worker = run_one
    run_timeout_s: float | None = None

    def map(self, runs: list[Run], out_dir: Path, progress: bool = True) -> list[Result]:
        try:
            ray = _import_ray()
        except ImportError:  # pragma: no cover - depends on the install
            raise RuntimeError("the Ray backend needs Ray: pip install 'jadsumo[ray]'") from None
        out_dir.mkdir(parents=True, exist_ok=True)
        started = not ray.is_initialized()
        if started:
            kwargs: dict[str, Any] = {"log_to_driver": False, "include_dashboard": False}
            if self.address is None:
                kwargs["num_cpus"] = self.jobs
            else:
                kwargs["address"] = self.address
            ray.init(**kwargs)
        remote = ray.remote(num_cpus=1, max_calls=1, max_retries=0)(self.worker)
        out = str(out_dir.resolve())
        # without a time limit every task is submitted at once and the cluster schedules them;
        # with one, at most ``jobs`` are in flight, so a task's clock starts when it is sent
        limit = self.run_timeout_s
        pending = list(reversed(runs))
        refs: dict[Any, Run] = {}
        sent: dict[Any, float] = {}
        results: list[Result] = []
        bar = Progress(len(runs), progress)
        waiting: list[Any] = []
        try:
            while pending or waiting:
                while pending and (limit is None or len(waiting) < self.jobs):
                    run = pending.pop()
                    ref = remote.remote(run, out)
                    refs[ref], sent[ref] = run, time.monotonic()
                    waiting.append(ref)
                timeout = None
                if limit is not None:
                    timeout = max(0.0, min(sent[r] for r in waiting) + limit - time.monotonic())
                ready, waiting = ray.wait(waiting, num_returns=1, timeout=timeout)
                if not ready and limit is not None:
                    now = time.monotonic()
                    for ref in [r for r in waiting if now - sent[r] >= limit]:
                        ray.cancel(ref, force=True)
                        remove_unfinished(out_dir, refs[ref].name)
                        results.append(_timed_out(refs[ref], limit))
                        bar.update(results[-1])
                        waiting.remove(ref)
                    continue
                for ref in ready:
                    run = refs[ref]
                    try:
                        result = ray.get(ref)
                    except Exception as exc:  # the worker died (killed, out of memory)
                        remove_unfinished(out_dir, run.name)
                        died = f"worker process died: {type(exc).__name__}"
                        result = {"case": run.name, "status": "failed", "error": died}
                    results.append(result)
                    bar.update(result)
        except BaseException:
            for ref in waiting:
                ray.cancel(ref, force=True)
            for ref in waiting:
                remove_unfinished(out_dir, refs[ref].name)
            raise
        finally:
            bar.close()
            if started:
                ray.shutdown()
        return results


def make_executor(
    backend: str,
    jobs: int,
    address: str | None = None,
    worker: Worker = run_one,
    run_timeout_s: float | None = None,
) -> Executor:
    """The executor for ``backend`` (``local`` or ``ray``)."""
    if backend == "local":
        return LocalExecutor(jobs, worker, run_timeout_s)
    if backend == "ray":
        return RayExecutor(jobs, address, worker, run_timeout_s)
    raise ValueError(f"--backend {backend!r}: allowed: {', '.join(BACKENDS)}")


def by_name(results: Iterable[Result]) -> list[Result]:
    """Results sorted by run name (backends finish in any order)."""
    return sorted(results, key=lambda r: str(r["case"]))
