"""The Python API: one run, an existing run directory, a sweep, with the results as pandas
DataFrames instead of files to open.

::

    import jadsumo

    r = jadsumo.run("paper-proper-da", seed=3)          # a preset, a TOML file or a Scenario
    r.metrics["delta_att_s"], r.trajectories.head()
    r.twin.travel_times                                  # the no-JAD twin of a JAD run
    again = jadsumo.open_run(r.path)
    summary = jadsumo.sweep({"base": "ci-breakdown", "grid": {"seed": [1, 2, 3]}}, "runs/s")

Overrides are keyword arguments with ``__`` for the section dot (``driver__T_s=1.3``,
``seed=3``) or a dict of dotted keys (``overrides={"driver.T_s": 1.3}``); every scenario is
validated exactly as on the command line (:class:`~jadsumo.scenario.errors.ScenarioError`,
the same one-line messages). Output directories follow the command line's rules
(:mod:`jadsumo.rundir`: a user's folder is never written).
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pandas as pd

from jadsumo.experiments.executors import make_executor
from jadsumo.experiments.grid import MAX_RUNS, expand_grid, plan
from jadsumo.experiments.report import run_figures
from jadsumo.experiments.run import kept_result, run_scenario
from jadsumo.experiments.sweep import execute, summarise, write_summary
from jadsumo.rundir import read_metrics, read_table, require_run_dir
from jadsumo.scenario.loading import load_scenario
from jadsumo.scenario.schema import Scenario

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["Run", "open_run", "run", "sweep"]


def _scenario(source: str | Path | Scenario, overrides: dict[str, Any]) -> Scenario:
    if isinstance(source, Scenario):
        return source.replace(overrides) if overrides else source.replace({})
    return load_scenario(source).replace(overrides) if overrides else load_scenario(source)


def _dotted(kwargs: dict[str, Any]) -> dict[str, Any]:
    return {k.replace("__", "."): v for k, v in kwargs.items()}


@dataclass
class Run:
    """A finished run directory, read lazily: :attr:`metrics`, :attr:`scenario` and one
    DataFrame per table (``None`` where a run has no such table, e.g. ``abv`` without JAD)."""

    path: Path
    _keep: Any = field(default=None, repr=False)  # a temporary directory that lives with us

    @cached_property
    def scenario(self) -> Scenario:
        return load_scenario(self.path / "scenario.toml")

    @cached_property
    def metrics(self) -> dict[str, Any]:
        return read_metrics(self.path / "metrics.json")

    def _table(self, name: str) -> pd.DataFrame | None:
        f = self.path / f"{name}.parquet"
        return read_table(f) if f.is_file() else None

    @property
    def trajectories(self) -> pd.DataFrame | None:
        return self._table("trajectories")

    @property
    def detectors(self) -> pd.DataFrame | None:
        return self._table("detectors")

    @property
    def estimates(self) -> pd.DataFrame | None:
        return self._table("estimates")

    @property
    def parameters(self) -> pd.DataFrame | None:
        return self._table("parameters")

    @property
    def travel_times(self) -> pd.DataFrame | None:
        return self._table("travel_times")

    @property
    def predictions(self) -> pd.DataFrame | None:
        return self._table("predictions")

    @property
    def abv(self) -> pd.DataFrame | None:
        return self._table("abv")

    @cached_property
    def twin(self) -> Run | None:
        """The no-JAD twin of a JAD run (``twin/``), or None."""
        t = self.path / "twin"
        return Run(t, self._keep) if (t / "metrics.json").is_file() else None

    def figures(self) -> dict[str, Figure]:
        """The figures ``jadsumo plot`` saves, by file name, as matplotlib figures (nothing
        is written)."""
        return run_figures(self.path)


def open_run(path: str | Path) -> Run:
    """A finished run directory as a :class:`Run` (``FileNotFoundError`` if it is none)."""
    return Run(require_run_dir(Path(path), ("scenario.toml", "metrics.json")))


def run(
    scenario: str | Path | Scenario = "default",
    out: str | Path | None = None,
    *,
    overrides: dict[str, Any] | None = None,
    force: bool = False,
    progress: bool = False,
    **fields: Any,
) -> Run:
    """Run a scenario (a preset name, a TOML file or a :class:`Scenario`) and return it.

    ``out=None`` runs into a temporary directory that is removed when the returned
    :class:`Run` (and every object taken from it) is gone; otherwise ``out`` follows the
    command line's rules: new, empty, or a jadsumo run (one of the same resolved scenario is
    kept and returned, not rerun, unless ``force``).
    """
    s = _scenario(scenario, {**(overrides or {}), **_dotted(fields)})
    if out is None:
        keep = tempfile.TemporaryDirectory(prefix="jadsumo-run-")
        target = Path(keep.name) / s.name
        run_scenario(s, target, progress=progress)
        return Run(target, keep)
    target = Path(out)
    if force or kept_result(target, "run", s) is None:
        run_scenario(s, target, progress=progress, force=force)
    return Run(target)


def sweep(
    grid: dict[str, Any],
    out: str | Path,
    *,
    jobs: int = 2,
    backend: str = "local",
    address: str | None = None,
    max_runs: int = MAX_RUNS,
    run_timeout_s: float | None = None,
    progress: bool = False,
) -> pd.DataFrame:
    """Run a grid (the same keys as a grid file: ``base``, ``set``, ``grid`` or ``cases``)
    into ``out`` (resumable, as ``jadsumo sweep``) and return its summary table."""
    out = Path(out)
    p = plan(expand_grid(grid, Path.cwd(), "grid", max_runs))
    executor = make_executor(backend, jobs, address, run_timeout_s=run_timeout_s)
    results = execute(p, out, executor, progress=progress)
    summary = summarise(out, p, results)
    write_summary(out, summary, results)
    return summary
