"""Scores computed from run tables: the vehicle set of the travel metrics, ATT/AFC/TTS/delay,
stops, and the same metrics on real SUMO runs (free flow against a lone-vehicle integration;
a short JAD run and its twin)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from jadsumo.analysis.estimation_scores import cell_densities
from jadsumo.analysis.travel import (
    att_set,
    att_window,
    auto_att_window,
    count_stops,
    road_totals,
    travel_scores,
)
from jadsumo.analysis.twin import twin_comparison
from jadsumo.control.abv_plan import ABV_ID
from jadsumo.experiments.run import run_scenario
from jadsumo.scenario.loading import load_scenario
from jadsumo.truth.idm import compensate_gradient, gradient_accel, idm_plus_accel
from jadsumo.truth.road import grade


def _travel(rows: list[tuple[str, float, float, float]]) -> pd.DataFrame:
    """A travel_times table from (vehicle, depart, arrive, fuel) rows (NaN arrive = on road)."""
    t = pd.DataFrame(rows, columns=["vehicle", "depart_s", "arrive_s", "fuel_ml"])
    t["travel_time_s"] = t["arrive_s"] - t["depart_s"]
    t.loc[t["arrive_s"].isna(), "fuel_ml"] = np.nan
    return t[["vehicle", "depart_s", "arrive_s", "travel_time_s", "fuel_ml"]]


NAN = math.nan
# the twin (nj): a-d left the road, e did not; the JAD run (j): d and e did not
NJ_TABLE = _travel(
    [
        ("a", 0.0, 370.0, 800.0),
        ("b", 10.0, 390.0, 820.0),
        ("c", 20.0, 420.0, 850.0),
        ("d", 30.0, 440.0, 860.0),
        ("e", 40.0, NAN, 0.0),
    ]
)
J_TABLE = _travel(
    [
        ("a", 0.0, 370.0, 800.0),
        ("b", 10.0, 385.0, 810.0),
        ("c", 20.0, 410.0, 830.0),
        ("d", 30.0, NAN, 0.0),
        ("e", 40.0, NAN, 0.0),
    ]
)


def test_automatic_window_ends_at_the_first_vehicle_that_did_not_leave() -> None:
    assert auto_att_window([NJ_TABLE], 500.0) == (0.0, 40.0)
    assert auto_att_window([NJ_TABLE, J_TABLE], 500.0) == (0.0, 30.0)  # d is still on the road in j
    done = NJ_TABLE[NJ_TABLE["arrive_s"].notna()]
    assert auto_att_window([done], 500.0) == (0.0, 500.0)  # all left: the whole run
    # a configured window wins; an empty one means automatic
    assert att_window((5.0, 25.0), [NJ_TABLE], 500.0) == (5.0, 25.0)
    assert att_window((), [NJ_TABLE, J_TABLE], 500.0) == (0.0, 30.0)


def test_the_set_is_inserted_in_the_window_and_left_in_every_run() -> None:
    ids, excluded = att_set([NJ_TABLE], (0.0, 40.0))
    assert list(ids) == ["a", "b", "c", "d"] and excluded == 0
    ids, excluded = att_set([J_TABLE, NJ_TABLE], (0.0, 30.0))
    assert list(ids) == ["a", "b", "c"] and excluded == 0
    # a stated window that holds vehicles which did not leave: they are left out, and counted
    ids, excluded = att_set([J_TABLE, NJ_TABLE], (10.0, 50.0))
    assert list(ids) == ["b", "c"] and excluded == 2  # d and e
    # the window is half-open: a departure at t1 is outside
    ids, _ = att_set([NJ_TABLE], (0.0, 20.0))
    assert list(ids) == ["a", "b"]
    # an insertion time that differs between the runs: in the window in one run only
    late = J_TABLE.copy()
    late.loc[late["vehicle"] == "c", ["depart_s", "arrive_s"]] = [31.0, 421.0]
    ids, excluded = att_set([late, NJ_TABLE], (0.0, 30.0))
    assert list(ids) == ["a", "b"] and excluded == 1


def test_tts_and_delay_by_hand() -> None:
    ids = pd.Index(["a", "b", "c", "d"])
    sc = travel_scores(NJ_TABLE, ids, free_flow_s=370.0)
    # travel times 370, 380, 400, 410
    assert sc["n"] == 4
    assert sc["tts_s"] == 370.0 + 380.0 + 400.0 + 410.0 == 1560.0
    assert sc["att_s"] == 1560.0 / 4 == 390.0
    assert sc["delay_s"] == (0.0 + 10.0 + 30.0 + 40.0) == 80.0
    assert sc["afc_ml"] == (800.0 + 820.0 + 850.0 + 860.0) / 4
    empty = travel_scores(NJ_TABLE, pd.Index([]), 370.0)
    assert math.isnan(empty["att_s"]) and empty["tts_s"] == 0.0 and empty["n"] == 0
    with pytest.raises(ValueError, match="left the road"):
        travel_scores(NJ_TABLE, pd.Index(["e"]), 370.0)


def test_road_totals_count_the_vehicles_still_on_the_road() -> None:
    """Run of 500 s on a 10 km road at v_des = 25 m/s (free-flow time 400 s).

    a..d left: time spent 370 + 380 + 400 + 410 = 1560 s, delay 1560 − 4·400 = −40 s.
    e (inserted at 40 s) is at 9 000 m at its last sample, t = 499 s, at 20 m/s: at 500 s it
    is at 9 020 m; time spent 460 s, delay 460 − 9020/25 = 99.2 s.
    """
    traj = pd.DataFrame(
        {
            "t_s": [498.0, 499.0, 499.0],
            "vehicle": ["e", "e", "d"],
            "pos_m": [8980.0, 9000.0, 0.0],
            "speed_mps": [20.0, 20.0, 0.0],
        }
    )
    tts, delay = road_totals(NJ_TABLE, traj, 500.0, 10000.0, 25.0)
    assert tts == pytest.approx(1560.0 + 460.0, abs=1e-12)
    assert delay == pytest.approx(-40.0 + 99.2, abs=1e-9)


def test_stops_of_synthetic_speed_series() -> None:
    dt = 0.1
    t = np.arange(0.0, 60.0, dt)
    # stop-and-go: 20 m/s, brake to rest, wait, go to 8 m/s, brake to rest, wait, go
    go_stop = np.interp(t, [0, 5, 10, 15, 20, 25, 30, 35, 60], [20, 20, 0, 0, 8, 8, 0, 0, 15])
    assert count_stops(go_stop) == 2
    assert count_stops(go_stop[::10]) == 2  # the same at 1-s sampling
    # creeping at 0.5 m/s: never a stop
    assert count_stops(np.full(600, 0.5)) == 0
    assert count_stops(np.r_[np.linspace(20.0, 0.5, 100), np.full(500, 0.5)]) == 0
    # one stop, then jitter around the stop speed (0.05 .. 0.6 m/s, never moving): still one
    jitter = 0.1 + 0.5 * np.abs(np.sin(np.arange(200)))
    jitter[::3] = 0.05
    assert count_stops(np.r_[np.linspace(20.0, 0.0, 50), jitter]) == 1
    # a vehicle that starts at rest stops only after it has moved
    assert count_stops(np.r_[np.zeros(10), np.linspace(0.0, 5.0, 10), np.zeros(5)]) == 1
    assert count_stops(np.zeros(10)) == 0
    assert count_stops(np.array([])) == 0


def test_common_set_delta_att_on_synthetic_tables(tmp_path: Path) -> None:
    """JAD run vs twin on files: the set is {a, b, c} (d did not leave in the JAD run).

    ATT_nj = (370 + 380 + 400)/3 = 383.33 s, ATT_j = (370 + 375 + 390)/3 = 378.33 s:
    ΔATT = +5 s; AFC_nj = 823.33 ml, AFC_j = 813.33 ml: ΔAFC = +10 ml; ΔTTS = 15 veh·s.
    """
    s = load_scenario("default", ["duration_s=500.0"])
    # at the end (500 s) e is at 9 000 m in both runs, d at 8 000 m in j (in nj it has left)
    end = {"t_s": [500.0, 500.0], "vehicle": ["e", "d"], "pos_m": [9000.0, 8000.0]}
    for name, tab in (("j", J_TABLE), ("nj", NJ_TABLE)):
        (tmp_path / name).mkdir()
        tab.to_parquet(tmp_path / name / "travel_times.parquet")
        # d accelerates in j (not in the set), e in both (not in the set either)
        accel = [1.0, 1.0] if name == "j" else [1.0, 0.0]
        pd.DataFrame(
            {**end, "speed_mps": [20.0, 0.0], "accel_mps2": accel, "is_abv": [False, False]}
        ).to_parquet(tmp_path / name / "trajectories.parquet")
    m = twin_comparison(s, tmp_path / "j", tmp_path / "nj")
    assert m["delta_att_vehicles"] == 3
    assert m["delta_att_window_s"] == [0.0, 30.0]
    assert m["att_nj_s"] == pytest.approx(1150.0 / 3, abs=1e-12)
    assert m["att_j_s"] == pytest.approx(1135.0 / 3, abs=1e-12)
    assert m["delta_att_s"] == pytest.approx(5.0, abs=1e-12)
    assert m["delta_afc_ml"] == pytest.approx(10.0, abs=1e-12)
    assert m["delta_tts_veh_h"] == pytest.approx(15.0 / 3600.0, abs=1e-15)
    # the road totals also count d and e: delay = time spent − distance covered / v_des, with
    # L/v = 10000/27 s; nj: 1560 − 4 L/v + (460 − 9000/v); j: 1135 − 3 L/v + (470 − 8000/v)
    # + (460 − 9000/v); nj − j = −45 − 2000/27 veh·s
    assert m["delta_delay_total_veh_h"] == pytest.approx((-45.0 - 2000.0 / 27.0) / 3600.0)
    assert m["abv_travel_time_nj_s"] is None and m["abv_stops_nj"] is None  # no AbV here
    assert m["accel_j_veh_h"] == m["accel_nj_veh_h"] == 0.0  # over the set {a, b, c} only
    # a stated window [10, 25): {b, c}
    s2 = s.replace({"output.att_window_s": [10.0, 25.0]})
    m2 = twin_comparison(s2, tmp_path / "j", tmp_path / "nj")
    assert m2["delta_att_vehicles"] == 2 and m2["delta_att_window_s"] == [10.0, 25.0]
    assert m2["delta_att_s"] == pytest.approx((380.0 + 400.0 - 375.0 - 390.0) / 2, abs=1e-12)


def test_cell_densities_of_a_uniform_platoon() -> None:
    """Vehicles every 40 m moving at 20 m/s: 25 veh/km in every cell, at every time."""
    rows = []
    for t in np.arange(0.0, 31.0, 1.0):
        pos = np.arange(0.0, 2000.0, 40.0) + 20.0 * t + 0.5
        pos = pos[pos < 2000.0]
        rows += [(t, f"v{i}", p) for i, p in enumerate(pos)]
    traj = pd.DataFrame(rows, columns=["t_s", "vehicle", "pos_m"])
    # a 100 m cell holds 2 or 3 vehicles by phase; over a 2 s window (one 40 m spacing at
    # 20 m/s, two samples) the time mean is exactly 100/40 = 2.5 veh
    dens = cell_densities(traj, np.array([4.0, 30.0]), 100.0, 20, 2.0)
    assert dens.shape == (2, 20)
    np.testing.assert_allclose(dens[1, 7:], 0.025, atol=1e-12)  # 30 s: tail at 600.5 m
    np.testing.assert_allclose(dens[0, 1:], 0.025, atol=1e-12)
    assert dens[1, :5].sum() == 0.0  # the first 500 m are empty by then


# --------------------------------------------------------------------------------------------
# Real SUMO runs
# --------------------------------------------------------------------------------------------

FREE = [
    "duration_s=600.0",
    "demand.time_s=[0.0]",
    "demand.flow_veh_h=[600.0]",
    "demand.arrivals='uniform'",
]


def lone_vehicle_travel_time(s_name: str, overrides: list[str]) -> float:
    """Travel time [s] of a vehicle alone on the road, integrated here with the truth model's
    public functions (IDM+ without a leader, the gradient term with its compensation, eqs.
    2-6) by explicit Euler: inserted with its front at one vehicle length (departPos="base")
    at v_des, counted in steps until the front reaches the exit."""
    s = load_scenario(s_name, overrides)
    p, road, dt = s.driver, s.road, s.driver.step_s
    x, v = s.driver.length_m, s.driver.v_des_mps
    gc = float(grade(x, road))
    n = 0
    while x < road.length_m:
        g = float(grade(x, road))
        gc = float(compensate_gradient(g, gc, p.lambda_per_s, dt))
        a = float(idm_plus_accel(v, math.inf, 0.0, p)) + float(gradient_accel(g, gc, p.theta_mps2))
        v = max(0.0, v + a * dt)
        x += v * dt
        n += 1
    return n * dt


@pytest.mark.sumo
def test_free_flow_att_and_delay(tmp_path: Path) -> None:
    """600 veh/h, evenly spaced (6 s, 162 m apart: no interaction): every vehicle takes the
    lone-vehicle travel time, 372.4 s = L/v_des (370.37 s) + 2.0 s (the +3 % upgrade slows a
    lone vehicle to 25.5 m/s; inserted 4 m in: −0.15 s). Delay ≈ 0: +2.0 s/veh."""
    out = tmp_path / "ff"
    run_scenario(load_scenario("ci-breakdown", FREE), out, progress=False)
    m = json.loads((out / "metrics.json").read_text())
    travel = pd.read_parquet(out / "travel_times.parquet")
    ref = lone_vehicle_travel_time("ci-breakdown", FREE)
    free = 10000.0 / 27.0
    assert m["free_flow_travel_time_s"] == pytest.approx(free, abs=1e-6)
    assert m["att_vehicles"] == m["n_vehicles"] == travel["arrive_s"].notna().sum() > 30
    assert m["att_excluded_vehicles"] == 0
    first_on_road = travel["depart_s"][travel["arrive_s"].isna()].min()
    assert m["att_window_s"] == [0.0, first_on_road]
    assert abs(m["att_s"] - ref) <= 0.1 + 1e-9  # within one truth step of the integration
    assert abs(m["att_s"] - free) / free < 0.01
    assert 0.0 < m["att_s"] - free < 2.5
    n = m["att_vehicles"]
    assert m["tts_veh_h"] == pytest.approx(n * m["att_s"] / 3600.0, abs=1e-5)
    assert m["delay_veh_h"] == pytest.approx(n * (m["att_s"] - free) / 3600.0, abs=1e-5)
    assert m["delay_veh_h"] / n * 3600.0 < 2.5  # s per vehicle
    # vehicles still on the road at the end: free flow too, their delay so far is small
    on_road = int(travel["arrive_s"].isna().sum())
    assert on_road > 50
    extra_delay_s = (m["delay_total_veh_h"] - m["delay_veh_h"]) * 3600.0
    assert abs(extra_delay_s) < 2.5 * on_road
    assert m["tts_total_veh_h"] > m["tts_veh_h"]
    assert "abv_stops" not in m  # no AbV in this run


JAD = ["jad.abv=true", "jad.enabled=true", "jad.abv_depart_s=900.0"]


@pytest.mark.sumo
def test_abv_metrics_in_a_jad_run_and_its_twin(tmp_path: Path) -> None:
    """The ci-breakdown jam with JAD (proper): the controlled AbV never stops; the twin's
    AbV, driving by IDM+, runs into the jam and stops."""
    out = tmp_path / "jad"
    run_scenario(load_scenario("ci-breakdown", JAD), out, progress=False)
    m = json.loads((out / "metrics.json").read_text())
    twin = json.loads((out / "twin" / "metrics.json").read_text())
    tj = pd.read_parquet(out / "travel_times.parquet").set_index("vehicle")
    tn = pd.read_parquet(out / "twin" / "travel_times.parquet").set_index("vehicle")
    for key in ("abv_travel_time_s", "abv_fuel_ml", "abv_stops"):
        assert m[key] is not None and twin[key] is not None, key
    assert m["abv_travel_time_s"] == pytest.approx(tj.loc[ABV_ID, "travel_time_s"], abs=1e-6)
    assert m["abv_fuel_ml"] == pytest.approx(tj.loc[ABV_ID, "fuel_ml"], abs=1e-6)
    # the twin's AbV, in the JAD run's metrics and in the twin's own
    assert m["abv_travel_time_nj_s"] == twin["abv_travel_time_s"]
    assert m["abv_travel_time_nj_s"] == pytest.approx(tn.loc[ABV_ID, "travel_time_s"], abs=1e-6)
    assert m["abv_stops_nj"] == twin["abv_stops"] >= 1
    assert m["abv_fuel_nj_ml"] == twin["abv_fuel_ml"]
    assert m["abv_stops"] == 0
    # the controller's own record at the control step agrees with the trajectory samples
    abv = pd.read_parquet(out / "abv.parquet")
    assert count_stops(abv["speed_mps"].to_numpy()) == m["abv_stops"]
    # the common set: both runs' own windows here, and ΔATT, ΔTTS over it
    assert m["delta_att_window_s"] == m["att_window_s"] == twin["att_window_s"]
    assert m["delta_att_vehicles"] == m["att_vehicles"] == twin["att_vehicles"] > 500
    assert m["att_j_s"] == pytest.approx(m["att_s"], abs=1e-5)
    assert m["att_nj_s"] == pytest.approx(twin["att_s"], abs=1e-5)
    assert m["delta_att_s"] == pytest.approx(twin["att_s"] - m["att_s"], abs=1e-5)
    assert m["delta_afc_ml"] == pytest.approx(twin["afc_ml"] - m["afc_ml"], abs=1e-5)
    n = m["delta_att_vehicles"]
    assert m["delta_tts_veh_h"] == pytest.approx(n * m["delta_att_s"] / 3600.0, abs=1e-9)
    assert m["delta_delay_total_veh_h"] == pytest.approx(
        twin["delay_total_veh_h"] - m["delay_total_veh_h"], abs=1e-5
    )
    assert m["delay_veh_h"] > 0.0 and twin["delay_veh_h"] > 0.0  # a jam: real delay


def test_accelerating_time_counts_the_set_s_samples_above_the_bound() -> None:
    from jadsumo.analysis.travel import ACCELERATING_MPS2, accelerating_time

    traj = pd.DataFrame(
        {
            "vehicle": ["a", "a", "a", "b", "b", "c"],
            "accel_mps2": [0.0, ACCELERATING_MPS2, 1.0, 0.31, -2.0, 1.5],
        }
    )
    # a: one sample above (0.3 itself is not), b: one; c is not in the set
    assert accelerating_time(traj, pd.Index(["a", "b"]), 0.5) == 1.0
    assert accelerating_time(traj, pd.Index([]), 1.0) == 0.0
