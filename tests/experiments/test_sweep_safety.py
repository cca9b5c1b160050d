"""Sweeps that cannot run away or wedge: grids are counted before they are expanded, case names
cannot collide with the sweep's own files, a broken run is re-run by name while the others are
kept, and a run that hangs is stopped by its time limit and fails alone."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from jadsumo.experiments.executors import LocalExecutor
from jadsumo.experiments.grid import (
    MAX_RUNS,
    RESERVED_NAMES,
    SweepError,
    check_case_name,
    expand_grid,
    grid_size,
    plan,
)
from jadsumo.experiments.sweep import execute, summarise
from jadsumo.experiments.worker import Result, Run, run_one
from jadsumo.scenario.loading import load_scenario

SHORT = ["duration_s=300.0", "demand.time_s=[0.0]", "demand.flow_veh_h=[1500.0]"]


def test_a_huge_grid_is_refused_before_it_is_expanded() -> None:
    grid = {f"k{i}": list(range(10)) for i in range(8)}  # 10^8 cases, never built
    assert grid_size({"grid": grid}) == 100_000_000
    t0 = time.perf_counter()
    with pytest.raises(SweepError, match=r"holds 100000000 cases, more than --max-runs 500; pass"):
        expand_grid({"grid": grid}, Path("."))
    assert time.perf_counter() - t0 < 1.0  # counted, not expanded
    assert MAX_RUNS == 500


def test_max_runs_lets_a_big_grid_through() -> None:
    grid = {"grid": {"seed": list(range(1, 13))}, "set": SHORT}
    with pytest.raises(SweepError, match="holds 12 cases, more than --max-runs 10"):
        expand_grid(grid, Path("."), max_runs=10)
    assert len(expand_grid(grid, Path("."), max_runs=12)) == 12


@pytest.mark.parametrize(
    "name",
    ["summary.csv", "runs.json", "summary.parquet", "RESULTS.md", "fig5_x.png", "twin", "a.lock"],
)
def test_names_of_the_sweeps_own_files_are_reserved(name: str) -> None:
    assert check_case_name(name) is not None
    with pytest.raises(SweepError, match="is reserved for the files a sweep writes"):
        expand_grid({"cases": [{"name": name, "seed": 2}], "set": SHORT}, Path("."))


@pytest.mark.parametrize(
    ("name", "why"),
    [("a" * 121, "at most 120 characters"), (".hidden", "not starting with '.'"),
     ("a/b", "letters, digits"), ("a\nb", "letters, digits"), ("", "non-empty")],
)  # fmt: skip
def test_bad_case_names(name: str, why: str) -> None:
    assert why in (check_case_name(name) or "")


def test_generated_names_are_checked_too() -> None:
    with pytest.raises(SweepError, match="give the case a name"):
        expand_grid({"grid": {"name": ["runs.json"]}, "set": SHORT}, Path("."))
    assert check_case_name("v_fr_mps-24.0_seed-2") is None
    assert {"summary.csv", "runs.json", "RESULTS.md"} <= RESERVED_NAMES


@pytest.mark.sumo
def test_a_broken_run_is_rerun_by_name_and_the_others_are_kept(tmp_path: Path) -> None:
    p = plan(expand_grid({"grid": {"seed": [1, 2, 3]}, "set": SHORT}, tmp_path))
    out = tmp_path / "out"
    first = execute(p, out, LocalExecutor(2), progress=False)
    assert [r["status"] for r in first] == ["done"] * 3
    (out / "seed-2" / "metrics.json").write_text("{not json", encoding="utf-8")
    (out / "seed-3" / "metrics.json").write_text("[1, 2]\n", encoding="utf-8")
    kept = (out / "seed-1" / "trajectories.parquet").stat().st_mtime_ns
    again = {r["case"]: r for r in execute(p, out, LocalExecutor(2), progress=False)}
    assert again["seed-1"]["status"] == "skipped (complete)"
    assert again["seed-2"]["status"] == "done (was broken: metrics.json: not valid JSON " \
        "(JSONDecodeError))"  # fmt: skip
    assert again["seed-3"]["status"].startswith("done (was broken: metrics.json: expected a JSON")
    assert (out / "seed-1" / "trajectories.parquet").stat().st_mtime_ns == kept
    for name in ("seed-2", "seed-3"):
        assert isinstance(json.loads((out / name / "metrics.json").read_text()), dict)
    summary = summarise(out, p)
    assert list(summary["status"]) == ["complete"] * 3


def hang_on_b(run: Run, out_dir: str) -> Result:
    """A test worker: 'seed-2' hangs like a stuck SUMO."""
    if run.name == "seed-2":
        time.sleep(600)
    return run_one(run, out_dir)


@pytest.mark.sumo
def test_a_hanging_run_times_out_alone(tmp_path: Path) -> None:
    s = load_scenario("default", SHORT)
    runs = [Run(n, s.replace({"name": n})) for n in ("seed-1", "seed-2", "seed-3")]
    t0 = time.perf_counter()
    results = {
        r["case"]: r
        for r in LocalExecutor(2, hang_on_b, run_timeout_s=20.0).map(runs, tmp_path, False)
    }
    assert time.perf_counter() - t0 < 120.0
    assert results["seed-2"] == {
        "case": "seed-2",
        "status": "failed",
        "error": "timed out after 20 s (--run-timeout); the run was stopped",
    }
    assert results["seed-1"]["status"] == results["seed-3"]["status"] == "done"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seed-1", "seed-3"]  # no leftovers
