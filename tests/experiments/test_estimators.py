"""``jadsumo estimators``: the summary over seeds, seeds in parallel as in series, its RESULTS.md
section, your folders left alone, and bad input refused before any run."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from jadsumo.cli.commands import main
from jadsumo.experiments.estimators import (
    SCORES,
    compare_estimators,
    estimators_markdown,
    score_truths,
    summary,
)
from jadsumo.experiments.run import run_scenario
from jadsumo.rundir import OutputRefused
from jadsumo.scenario.errors import ScenarioError
from jadsumo.scenario.loading import load_scenario


def test_the_summary_has_mean_and_interval_per_initial_set_and_method() -> None:
    rows = [
        {"seed": s, "initial": "ue", "method": m, **dict.fromkeys(SCORES, v + s)}
        for s in (1, 2, 3)
        for m, v in (("ekf", 1.0), ("open-loop", 5.0))
    ]
    text = summary(pd.DataFrame(rows), "ci-breakdown")
    assert text.startswith("ci-breakdown, seeds 1, 2, 3: mean [95 % interval] over the seeds")
    lines = [line for line in text.splitlines() if line.startswith("| ue")]
    assert [line.split(" | ")[1] for line in lines] == ["ekf", "open-loop"]
    # 2, 3, 4: mean 3, t(0.975, 2)·1/√3 = 2.48
    assert "| 3.00 [0.52, 5.48] |" in lines[0]


def test_a_bad_method_or_initial_set_fails_before_any_run(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match=r"estimation.method = 'ukf'"):
        compare_estimators([1], tmp_path / "x", methods=["ekf", "ukf"])
    with pytest.raises(ScenarioError, match=r"--initial 'pe': must be one of proper, ue, oe"):
        compare_estimators([1], tmp_path / "x", initial=["pe"])
    assert not (tmp_path / "x").exists()
    assert main(["estimators", "--methods", "ekff", "--out", str(tmp_path / "y")]) == 2
    assert not (tmp_path / "y").exists()


@pytest.fixture(scope="module")
def truths(tmp_path_factory: pytest.TempPathFactory) -> dict[int, Path]:
    """Two short no-JAD truths (15 min of ci-breakdown, seeds 1 and 2)."""
    root = tmp_path_factory.mktemp("truths")
    out = {}
    for seed in (1, 2):
        s = load_scenario("ci-breakdown", [f"seed={seed}", "duration_s=900.0"])
        run_scenario(s, root / f"t{seed}", progress=False)
        out[seed] = root / f"t{seed}"
    return out


def test_seeds_in_parallel_give_the_serial_table(truths: dict[int, Path]) -> None:
    """Two seeds in two worker processes: the same rows, in the same order, as one after the
    other (every score but the wall time)."""
    kw = {"methods": ("ekf", "enkf", "open-loop"), "initial": ("proper", "oe"), "log": print}
    serial = score_truths(truths, jobs=1, **kw)  # type: ignore[arg-type]
    parallel = score_truths(truths, jobs=2, **kw)  # type: ignore[arg-type]
    assert len(serial) == 2 * 2 * 3
    assert list(serial["seed"]) == [1] * 6 + [2] * 6
    cols = [c for c in serial.columns if c != "cost_ms_per_period"]
    pd.testing.assert_frame_equal(serial[cols], parallel[cols])
    assert (serial["cost_ms_per_period"] > 0).all()
    text = estimators_markdown(serial, "ci-breakdown")
    assert text.startswith("## Estimators compared: EKF, EnKF and the open loop")
    oe = serial[serial["initial"] == "oe"].groupby("method")["density_rmse_veh_km"].mean()
    assert f"From the oe parameters: lowest density RMSE {oe.idxmin()} ({oe.min():.2f}" in text


def test_the_comparison_never_writes_into_a_folder_of_yours(tmp_path: Path) -> None:
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "estimators.csv").write_text("my data\n")
    with pytest.raises(OutputRefused, match="holds files that jadsumo did not write"):
        compare_estimators([1], mine, methods=["open-loop"])
    assert sorted(p.name for p in mine.iterdir()) == ["estimators.csv"]
    assert (mine / "estimators.csv").read_text() == "my data\n"
