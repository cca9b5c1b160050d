"""BLAS threads (jadsumo/threads.py): one thread inside a run, restored after it, and the
user's own choice kept."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from threadpoolctl import threadpool_info

import jadsumo.estimation.periodic as periodic
from jadsumo.experiments.run import run_scenario
from jadsumo.scenario.loading import load_scenario
from jadsumo.threads import BLAS_THREAD_VARIABLES, single_threaded_blas

np.ones(2) @ np.ones(2)  # BLAS loaded


def _blas_threads() -> list[int]:
    """The thread counts of numpy's and scipy's BLAS (libsumo bundles its own, for SUMO)."""
    return [
        int(p["num_threads"])
        for p in threadpool_info()
        if p["user_api"] == "blas"
        and ("/numpy.libs/" in p["filepath"] or "/scipy.libs/" in p["filepath"])
    ]


@pytest.fixture
def no_choice(monkeypatch: pytest.MonkeyPatch) -> None:
    for var in BLAS_THREAD_VARIABLES:
        monkeypatch.delenv(var, raising=False)


def test_single_threaded_blas_limits_then_restores(no_choice: None) -> None:
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=2, user_api="blas"):  # as a user's 2-thread BLAS would be
        assert _blas_threads() and set(_blas_threads()) == {2}
        with single_threaded_blas():
            assert set(_blas_threads()) == {1}
        assert set(_blas_threads()) == {2}


def test_a_thread_count_the_user_chose_is_kept(monkeypatch: pytest.MonkeyPatch) -> None:
    from threadpoolctl import threadpool_limits

    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")
    with threadpool_limits(limits=2, user_api="blas"):
        with single_threaded_blas():
            assert set(_blas_threads()) == {2}


def test_a_run_estimates_with_one_blas_thread(no_choice: None, tmp_path: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    """A run started from Python (the path of ``jadsumo.run``) holds BLAS at one thread while
    its estimator works, and gives the process back its threads afterwards."""
    from threadpoolctl import threadpool_limits

    seen: list[list[int]] = []
    period = periodic.PeriodicEstimation.period

    def spy(self: Any, *args: Any, **kwargs: Any) -> Any:
        seen.append(_blas_threads())
        return period(self, *args, **kwargs)

    monkeypatch.setattr(periodic.PeriodicEstimation, "period", spy)
    scenario = load_scenario("ci-breakdown", ["duration_s=180.0", "detectors.period_s=60.0"])
    with threadpool_limits(limits=2, user_api="blas"):
        run_scenario(scenario, tmp_path / "run", progress=False)
        assert set(_blas_threads()) == {2}
    assert seen and all(set(s) == {1} for s in seen), seen
