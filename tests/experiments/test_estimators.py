"""``jadsumo estimators``: the summary over seeds, and bad input refused before any run."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from jadsumo.cli.commands import main
from jadsumo.experiments.estimators import SCORES, compare_estimators, summary
from jadsumo.scenario.errors import ScenarioError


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
