"""An estimator that breaks down (NaN or infinite estimates) fails the run loudly, naming the
period and the quantity; it never finishes as a normal run with exit status 0."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from jadsumo.cli.commands import main
from jadsumo.estimation.ekf import EKFEstimator
from jadsumo.estimation.periodic import EstimatorFailed, PeriodicEstimation
from jadsumo.scenario.loading import load_scenario


def _poison_after(n: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """Make the EKF's analysis turn cell 7's density into NaN from its n-th call on (a
    stand-in for a filter that diverges)."""
    original = EKFEstimator.analyse
    calls = {"n": 0}

    def analyse(self: EKFEstimator, y: np.ndarray, mask: np.ndarray) -> None:
        original(self, y, mask)
        calls["n"] += 1
        if calls["n"] >= n:
            self._x[7] = np.nan

    monkeypatch.setattr(EKFEstimator, "analyse", analyse)


def test_a_nan_estimate_raises_naming_the_period_and_the_cell(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    s = load_scenario("ci-breakdown")
    est = PeriodicEstimation(s)
    _poison_after(3, monkeypatch)
    flows = np.full(len(s.loop_positions_m), 1200.0)
    occ = np.full(len(s.loop_positions_m), 6.0)
    est.period(60.0, flows, occ)
    est.period(120.0, flows, occ)
    with pytest.raises(EstimatorFailed, match=r"ekf estimator broke down at t = 180 s: cell "
                       r"density \[7\] is nan \(1 values not finite\)"):  # fmt: skip
        est.period(180.0, flows, occ)


@pytest.mark.filterwarnings("ignore:invalid value encountered in multiply:RuntimeWarning")
def test_the_open_loop_is_checked_too(monkeypatch: pytest.MonkeyPatch) -> None:  # inf·0 = NaN
    s = load_scenario("ci-breakdown", ["estimation.method='open-loop'"])
    est = PeriodicEstimation(s)
    est.estimator._x[-3] = np.inf  # v_fr: the forecast turns every density into NaN
    n = len(s.loop_positions_m)
    with pytest.raises(
        EstimatorFailed, match=r"open-loop estimator broke down at t = 60 s: cell density \[0\]"
    ):
        est.period(60.0, np.full(n, 1200.0), np.full(n, 6.0))


@pytest.mark.sumo
def test_a_run_whose_estimator_breaks_down_fails_and_leaves_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    _poison_after(2, monkeypatch)
    out = tmp_path / "r"
    argv = ["run", "ci-breakdown", "--set", "duration_s=300.0", "--out", str(out),
            "--no-progress"]  # fmt: skip
    assert main(argv) == 1
    err = capsys.readouterr().err.strip()
    assert err == (
        "jadsumo run: failed: EstimatorFailed: the ekf estimator broke down at t = 120 s: "
        "cell density [7] is nan (1 values not finite); the run is not scored"
    )
    assert list(tmp_path.iterdir()) == []
