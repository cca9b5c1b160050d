"""A JAD run's outcome says what happened: a controller that never engaged, or an AbV with no
jam to absorb, is never reported (or counted) as a success."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from jadsumo.analysis.outcome import SUCCESS, run_outcome
from jadsumo.control.forecast import JAM_SPEED_MPS
from jadsumo.experiments.run import run_scenario
from jadsumo.scenario.loading import load_scenario

JAM = JAM_SPEED_MPS - 10.0  # the twin's AbV met a queue


@pytest.mark.parametrize(
    ("kwargs", "expected"),
    [
        ({"engaged": False, "twin_min_speed": JAM}, "not-engaged"),
        ({"engaged": False, "twin_min_speed": 27.0}, "not-engaged"),
        ({"engaged": True, "twin_min_speed": 25.2}, "no-jam"),
        ({"engaged": True, "twin_min_speed": JAM_SPEED_MPS}, "no-jam"),
        ({"engaged": True, "twin_min_speed": None}, "no-jam"),
        # no jam, and the AbV still came 30 s + late: it slowed for a jam that was not there
        ({"engaged": True, "twin_min_speed": 25.2, "t_arr": 1031.0}, "over"),
        ({"engaged": True, "twin_min_speed": 25.2, "t_arr": 1030.0}, "no-jam"),  # band edge
        ({"engaged": True, "twin_min_speed": 25.2, "t_arr": 1031.0, "tolerance_s": 40.0}, "no-jam"),
        ({"engaged": True, "twin_min_speed": None, "t_arr": None}, "no-jam"),
        ({"engaged": True, "twin_min_speed": 25.2, "t_arr": 950.0}, "no-jam"),  # no jam to meet
        ({"engaged": True, "twin_min_speed": JAM, "t_arr": None}, "none"),
        ({"engaged": True, "twin_min_speed": JAM}, "proper"),
        ({"engaged": True, "twin_min_speed": JAM, "t_arr": 1031.0}, "over"),
        ({"engaged": True, "twin_min_speed": JAM, "t_arr": 969.0}, "under"),
    ],
)
def test_run_outcome(kwargs: dict, expected: str) -> None:
    args = {"t_arr": 1000.0, "t_true": 1000.0} | kwargs
    t_arr, t_true = args.pop("t_arr"), args.pop("t_true")
    assert run_outcome(t_arr, t_true, **args) == expected


def test_only_proper_is_a_success() -> None:
    assert SUCCESS == ("proper",)


SHORT = [
    "duration_s=900.0", "demand.time_s=[0.0]", "demand.flow_veh_h=[1800.0]",
    "jad.abv=true", "jad.enabled=true", "jad.abv_depart_s=30.0",
]  # fmt: skip


@pytest.mark.sumo
@pytest.mark.parametrize(
    ("overrides", "outcome", "engaged"),
    [
        # JAD ends at 500 m, passed before the first prediction at 60 s: never slow-in
        (["jad.p_jen_m=500.0", "jad.p_ep_m=1000.0"], "not-engaged", False),
        # 800 veh/h never breaks down: the twin's AbV drives at 25-27 m/s throughout
        (["demand.flow_veh_h=[800.0]"], "no-jam", True),
    ],
)
def test_a_run_with_nothing_to_control_is_not_proper(
    overrides: list[str], outcome: str, engaged: bool, tmp_path: Path
) -> None:
    m = run_scenario(load_scenario("default", [*SHORT, *overrides]), tmp_path / "r", progress=False)
    assert m["outcome"] == outcome and m["controller_engaged"] is engaged
    assert m["abv_min_speed_nj_mps"] > 20.0  # no queue in the twin either way
    assert json.loads((tmp_path / "r" / "metrics.json").read_text())["outcome"] == outcome
