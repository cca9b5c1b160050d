"""The Python API: runs and sweeps from a notebook, results as DataFrames, the same validation
and the same output rules as the command line."""

from __future__ import annotations

import dataclasses
import gc
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

import jadsumo
from jadsumo.scenario.errors import ScenarioError
from jadsumo.scenario.schema import Scenario

SHORT = {"duration_s": 300.0}


def test_importing_jadsumo_changes_no_environment_variable() -> None:
    code = (
        "import os; before = dict(os.environ); import jadsumo; "
        "jadsumo.Scenario; jadsumo.run; assert dict(os.environ) == before, "
        "set(os.environ) ^ set(before); print('ok')"
    )
    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.strip() == "ok", out.stderr


def test_the_public_names() -> None:
    assert {"run", "open_run", "sweep", "Run", "Scenario", "load_scenario", "ScenarioError"} <= set(
        dir(jadsumo)
    )
    assert jadsumo.Scenario is Scenario and jadsumo.ScenarioError is ScenarioError
    proper = jadsumo.Scenario.preset("paper-proper-da", {"seed": 7})
    assert proper == jadsumo.load_scenario("paper-proper-da", ["seed=7"])
    assert proper.jad.enabled and proper.seed == 7
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        jadsumo.nope  # noqa: B018


def test_a_scenario_built_in_python_is_validated() -> None:
    with pytest.raises(ScenarioError, match=r"duration_s = -5.0: must be in \(0, 86400\]"):
        Scenario(duration_s=-5.0)  # at construction, not only when it runs
    with pytest.raises(ScenarioError, match=r"seed = -1: must be in \[0, "):
        dataclasses.replace(Scenario(), seed=-1)
    with pytest.raises(ScenarioError, match=r"driver\.T_s = -1\.0: must be in"):
        Scenario.preset("default", {"driver.T_s": -1.0})
    with pytest.raises(ScenarioError, match="unknown preset 'nope'"):
        Scenario.preset("nope")
    with pytest.raises(ScenarioError, match=r"driver\.T_s = -1\.0: must be in"):
        jadsumo.run("ci-breakdown", driver__T_s=-1.0)


@pytest.mark.sumo
def test_run_into_a_temporary_directory_returns_dataframes() -> None:
    r = jadsumo.run("ci-breakdown", driver__T_s=1.3, **SHORT)
    assert r.scenario.driver.T_s == 1.3 and r.scenario.duration_s == 300.0
    assert r.metrics["collisions"] == 0 and r.metrics["max_sync_error_m"] == 0.0
    traj = r.trajectories
    assert isinstance(traj, pd.DataFrame) and len(traj) > 1000
    assert {"t_s", "vehicle", "pos_m", "speed_mps"} <= set(traj.columns)
    assert traj["t_s"].max() == 300.0
    assert r.detectors is not None and r.detectors["t_s"].max() == 300.0
    assert r.abv is None and r.predictions is None and r.twin is None  # no JAD in this run
    assert set(r.figures()) == {"time_space.png", "loop_speeds.png", "densities.png",
                                "parameters.png"}  # fmt: skip
    where = r.path
    assert where.is_dir()
    del r, traj
    gc.collect()
    assert not where.exists()  # the temporary directory went with the Run


@pytest.mark.sumo
def test_run_into_a_folder_then_open_it_and_keep_it(tmp_path: Path) -> None:
    out = tmp_path / "r"
    r = jadsumo.run("ci-breakdown", out, overrides={"duration_s": 300.0})
    stamp = (out / "trajectories.parquet").stat().st_mtime_ns
    again = jadsumo.run("ci-breakdown", out, **SHORT)  # the same scenario: kept, not rerun
    assert (out / "trajectories.parquet").stat().st_mtime_ns == stamp
    opened = jadsumo.open_run(out)
    assert opened.metrics == r.metrics == again.metrics
    pd.testing.assert_frame_equal(opened.travel_times, r.travel_times)
    with pytest.raises(FileNotFoundError, match="not a directory"):
        jadsumo.open_run(tmp_path / "nowhere")


@pytest.mark.sumo
def test_a_jad_run_has_its_twin_and_controller_tables(tmp_path: Path) -> None:
    r = jadsumo.run(
        "default", tmp_path / "jad", duration_s=900.0, demand__time_s=[0.0],
        demand__flow_veh_h=[1800.0], jad__abv=True, jad__enabled=True, jad__abv_depart_s=30.0,
    )  # fmt: skip
    assert r.twin is not None and r.twin.abv is None
    assert r.abv is not None and set(r.abv["mode"]) >= {"slow-in"}
    assert r.predictions is not None and len(r.predictions) >= 5  # one per period on the road
    assert r.metrics["outcome"] == "no-jam"  # 1800 veh/h for 15 min does not break down here


@pytest.mark.sumo
def test_sweep_returns_the_summary(tmp_path: Path) -> None:
    grid = {"base": "ci-breakdown", "set": ["duration_s=300.0"], "grid": {"seed": [1, 2]}}
    summary = jadsumo.sweep(grid, tmp_path / "sw", jobs=2)
    assert list(summary["case"]) == ["seed-1", "seed-2"]
    assert list(summary["status"]) == ["complete", "complete"]
    assert (tmp_path / "sw" / "summary.csv").is_file()
