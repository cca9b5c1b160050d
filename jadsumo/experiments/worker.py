"""One run of a sweep in its worker process: what to run (:class:`Run`), the worker that runs it
into the sweep's folder (:func:`run_one`, the same for every backend) and the clean-up of what
an interrupted worker left. Errors come back as a :data:`Result`, never raised: one failed run
does not stop the others.
"""

from __future__ import annotations

import shutil
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from jadsumo.scenario.schema import Scenario

__all__ = ["CHECKPOINTS", "Result", "Run", "Worker", "remove_unfinished", "run_one"]

Result = dict[str, Any]


@dataclass(frozen=True)
class Run:
    """One simulation to execute: its directory name under the sweep's folder and its scenario.

    ``replace``: the directory exists but is broken (e.g. an unreadable ``metrics.json``); the
    run replaces it instead of being skipped as complete. ``checkpoints``: a twin other runs
    start from writes its checkpoints (:data:`CHECKPOINTS`/<name>); ``start_from``: the name of
    the twin this JAD run may start from (:mod:`jadsumo.experiments.prefix`).
    """

    name: str
    scenario: Scenario
    replace: bool = False
    checkpoints: bool = False
    start_from: str | None = None


CHECKPOINTS = ".checkpoints"
"""The folder of a sweep that holds its twins' checkpoints while it runs (removed after)."""


Worker = Callable[[Run, str], Result]


def run_one(run: Run, out_dir: str) -> Result:
    """Worker: run ``run`` into ``out_dir/run.name`` unless it is complete already.

    Errors come back as plain text (libsumo's exceptions do not pickle), never raised.
    """
    from jadsumo.experiments.prefix import TwinStart
    from jadsumo.experiments.run import run_scenario

    base = Path(out_dir)
    out = base / run.name
    if not run.replace and (out / "metrics.json").is_file():
        return {"case": run.name, "status": "skipped (complete)"}
    t0 = time.perf_counter()
    ckpt = base / CHECKPOINTS / run.name if run.checkpoints else None
    start = None
    if run.start_from is not None:
        start = TwinStart(base / run.start_from, base / CHECKPOINTS / run.start_from)
    try:
        run_scenario(
            run.scenario, out, progress=False, force=run.replace, checkpoints=ckpt, start=start
        )
    except Exception as exc:  # reported, not raised: the other runs go on
        return {
            "case": run.name,
            "status": "failed",
            "error": f"{type(exc).__name__}: {exc}",
            "traceback": traceback.format_exc(limit=5),
        }
    return {"case": run.name, "status": "done", "wall_s": round(time.perf_counter() - t0, 2)}


def remove_unfinished(out_dir: Path, name: str) -> None:
    """Remove what an interrupted or killed worker left of run ``name``: its temporary dirs."""
    for tmp in out_dir.glob(f".{name}.tmp-*"):
        shutil.rmtree(tmp, ignore_errors=True)
