"""Scenario test on the paper's truth: JAD without DA fails the way the paper describes (UE runs
into the jam, OE leaves a gap), with DA both end proper and closer to the true end time."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from jadsumo.runner import jad_metrics, run_scenario
from jadsumo.scenario import load_scenario

pytestmark = pytest.mark.sumo


@pytest.fixture(scope="module")
def twin(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("paper") / "paper-nojad"
    run_scenario(load_scenario("paper-nojad"), out, progress=False)
    return out


@pytest.fixture(scope="module")
def cases(twin: Path) -> dict[str, dict[str, Any]]:
    """The four failure cases, each scored against the shared no-JAD twin."""
    out: dict[str, dict[str, Any]] = {}
    for case in ("ue-noda", "ue-da", "oe-noda", "oe-da"):
        s = load_scenario(f"paper-{case}", ["jad.twin=false"])
        run = twin.parent / case
        m = run_scenario(s, run, progress=False)
        assert m["collisions"] == 0
        out[case] = jad_metrics(s, run, twin)
    return out


def test_without_da_ue_runs_into_the_jam_and_oe_leaves_a_gap(
    cases: dict[str, dict[str, Any]],
) -> None:
    assert cases["ue-noda"]["outcome"] == "under"
    assert cases["ue-noda"]["abv_min_speed_mps"] < 5.0  # braked in the jam
    assert cases["oe-noda"]["outcome"] == "over"
    assert cases["oe-noda"]["arrival_error_s"] > 120.0  # minutes late: a long gap
    assert cases["oe-noda"]["delta_att_s"] < -6.0  # a significant deterioration


def test_with_da_both_end_proper_and_closer(cases: dict[str, dict[str, Any]]) -> None:
    for case in ("ue", "oe"):
        da = cases[f"{case}-da"]
        assert da["outcome"] == "proper", (case, da)
        assert abs(da["arrival_error_s"]) <= 30.0
        assert da["abv_min_speed_mps"] >= 5.0  # never braked in the jam
    # on one lane an early AbV cannot arrive early, it queues (UE shows as braking, above);
    # a late one arrives late: OE's arrival error shrinks from minutes to seconds with DA
    assert abs(cases["oe-da"]["arrival_error_s"]) < abs(cases["oe-noda"]["arrival_error_s"])
    # OE: DA removes the deterioration; UE: neither deteriorates significantly (the paper: UE
    # keeps or slightly improves traffic, DA's better end point costs a little ATT there)
    assert cases["oe-da"]["delta_att_s"] > cases["oe-noda"]["delta_att_s"] + 50.0
    assert cases["ue-da"]["delta_att_s"] > -6.0 and cases["ue-noda"]["delta_att_s"] > -6.0
