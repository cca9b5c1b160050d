"""Scenario test: the shortened default (preset ``ci-breakdown``) breaks down at the sag like
the paper's virtual true trajectories; the same demand with evenly spaced arrivals does not."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from jadsumo.experiments.run import run_scenario
from jadsumo.scenario.loading import load_scenario

from .breakdown import breakdown_report

pytestmark = pytest.mark.sumo


@pytest.fixture(scope="module")
def ci_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("breakdown") / "ci-breakdown"
    run_scenario(load_scenario("ci-breakdown"), out, progress=False)
    return out


def test_jam_forms_at_the_sag_sits_there_dissolves_and_discharges_below_capacity(
    ci_run: Path,
) -> None:
    r = breakdown_report(ci_run)
    # 1. a loop just upstream of the sag (8000 / 8500 m) drops below 12 m/s during the peak,
    #    and the first loop ever below 12 m/s is at the sag
    assert r["upstream_min_speed_mps"] < 12.0
    assert all(8000.0 <= x <= 9400.0 for x in r["first_breakdown_loops_m"])
    assert r["jam_minutes_at_reference"] >= 5
    # 2. its head sits within 300 m of the sag end (8900 m)
    assert abs(r["jam_head_m"] - 8900.0) <= 300.0
    # 3. it dissolves: every loop above 20 m/s in the last 10 min; the tail stays off the
    #    entrance, and the jam adds no insertion delay beyond plain entrance queueing
    assert r["final_min_speed_mps"] > 20.0
    assert r["entrance_zone_min_speed_mps"] > 20.0
    assert r["excess_insertion_delay_s"] < 10.0
    # 4. the loop discharge at 9000 / 9500 m during the jam is 15-25 % below the IDM+ capacity
    #    v_des/(s0 + v_des T + L) = 27/(3 + 32.4 + 4) veh/s = 2467 veh/h
    assert r["capacity_a_veh_h"] == pytest.approx(2467.005, abs=1e-3)
    for loop, drop in r["drop_pct_by_loop"].items():
        assert 15.0 <= drop <= 25.0, (loop, drop)
    assert r["collisions"] == 0
    assert all(r["passes"].values())


def test_evenly_spaced_arrivals_do_not_break_down(tmp_path: Path) -> None:
    out = tmp_path / "uniform"
    run_scenario(load_scenario("ci-breakdown", ["demand.arrivals='uniform'"]), out, progress=False)
    det = pd.read_parquet(out / "detectors.parquet")
    # the lowest 60-s loop speed anywhere is the free speed on the +3 % uphill, well above 20
    assert det.speed_mps.min() > 20.0
