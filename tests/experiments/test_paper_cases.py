"""Scenario test on the paper's truth (Fig. 5, Fig. 6): proper JAD without DA is proper, UE
without DA runs into the jam, OE without DA leaves a gap, and with DA all three end proper.

The seven runs (the shared no-JAD run and the six cases, AbV departing at 1830 s, see the
calibration note in ``paper-nojad.toml``) go two at a time, one process each (libsumo is one
simulation per process). The numbers in the comments are this truth's (seed 1).
"""

from __future__ import annotations

import multiprocessing as mp
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import pytest

from jadsumo.analysis.outcome import OUTCOME_TOLERANCE_S, jad_metrics
from jadsumo.experiments.run import run_scenario
from jadsumo.scenario.loading import load_scenario

pytestmark = pytest.mark.sumo

CASES = ("proper-noda", "proper-da", "ue-noda", "ue-da", "oe-noda", "oe-da")
TOL = OUTCOME_TOLERANCE_S  # 30 s
SIGNIFICANT = -6.0  # the paper's "significant deterioration" of ΔATT [s]


def _run(preset: str, out: str) -> int:
    """One run in a fresh process; returns its collision count."""
    overrides = [] if preset == "paper-nojad" else ["jad.twin=false"]
    m = run_scenario(load_scenario(preset, overrides), Path(out), progress=False)
    return int(m["collisions"])


@pytest.fixture(scope="module")
def cases(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    """The six cases, each scored against the shared no-JAD twin."""
    root = tmp_path_factory.mktemp("paper")
    presets = ["paper-nojad", *(f"paper-{c}" for c in CASES)]
    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(max_workers=2, mp_context=ctx, max_tasks_per_child=1) as pool:
        futures = [pool.submit(_run, p, str(root / p)) for p in presets]
        assert [f.result() for f in futures] == [0] * len(presets)  # no collisions
    twin = root / "paper-nojad"
    return {
        c: jad_metrics(
            load_scenario(root / f"paper-{c}" / "scenario.toml"), root / f"paper-{c}", twin
        )
        for c in CASES
    }


def test_the_cases_share_one_truth_and_departure() -> None:
    departs = {load_scenario(f"paper-{c}").jad.abv_depart_s for c in CASES}
    assert departs == {load_scenario("paper-nojad").jad.abv_depart_s} == {1830.0}


def test_proper_without_da_is_proper(cases: dict[str, dict[str, Any]]) -> None:
    """Fig. 5(a)-ii. The open loop's sag capacity (1 750 veh/h) is below the truth's discharge
    (~1 960 veh/h), so it arrives late, but inside the band (+26.9 s), never queueing."""
    m = cases["proper-noda"]
    assert m["outcome"] == "proper", m
    assert 0.0 < m["arrival_error_s"] <= TOL
    assert m["abv_held_up_s"] == 0.0  # never braked by the traffic ahead
    assert m["abv_min_speed_mps"] > 20.0  # 22.5 m/s: a slow-in, not a stop


def test_without_da_ue_runs_into_the_jam_and_oe_leaves_a_gap(
    cases: dict[str, dict[str, Any]],
) -> None:
    ue, oe = cases["ue-noda"], cases["oe-noda"]
    # UE (v_fr,ini = 30 m/s): steers for an end time 37 s early, so it reaches the queue before
    # it has discharged; on one lane it cannot pass, it queues (its own IDM+ brakes it ~11 s
    # beyond what slow-in does, down to 5.7 m/s) and arrives on time, not early
    assert ue["outcome"] == "under", ue
    assert ue["plan_error_s"] < -TOL
    assert ue["abv_held_up_s"] > 5.0
    assert abs(ue["arrival_error_s"]) < 1.0
    # OE: minutes late (+256 s), a long gap behind the jam, a significant deterioration (−90 s)
    assert oe["outcome"] == "over", oe
    assert oe["arrival_error_s"] > 120.0
    assert oe["delta_att_s"] < SIGNIFICANT


def test_with_da_all_end_proper_and_closer(cases: dict[str, dict[str, Any]]) -> None:
    for case in ("proper", "ue", "oe"):
        da = cases[f"{case}-da"]
        assert da["outcome"] == "proper", (case, da)
        assert abs(da["arrival_error_s"]) <= TOL
        assert abs(da["plan_error_s"]) <= TOL  # the plan is 19-20 s early: the queue's tail
        assert da["abv_min_speed_mps"] >= 5.0  # never crawled in the jam
        # no significant deterioration with DA (ΔATT +0.1..+0.3 s here)
        assert da["delta_att_s"] > SIGNIFICANT
    # DA corrects the end point: UE's plan from −37 s to −19 s, OE's arrival from +256 s to 0
    assert abs(cases["ue-da"]["plan_error_s"]) < abs(cases["ue-noda"]["plan_error_s"]) - 10.0
    assert abs(cases["oe-da"]["arrival_error_s"]) < abs(cases["oe-noda"]["arrival_error_s"])
    assert cases["oe-da"]["delta_att_s"] > cases["oe-noda"]["delta_att_s"] + 50.0
    assert cases["oe-da"]["delta_afc_ml"] > cases["oe-noda"]["delta_afc_ml"] + 30.0
    # UE keeps traffic as it was with and without DA (the paper: UE maintains or slightly
    # improves traffic performance)
    assert cases["ue-noda"]["delta_att_s"] > SIGNIFICANT
