"""Sequential JAD (``jad.mode = "sequential"``) and the oracle, without SUMO: the controller
dispatches the next AbV only after the last one has passed ``jad.release_m``, at most
``jad.max_abvs``, each with its own plan; the oracle's shadow is the twin's vehicle."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from jadsumo.analysis.outcome import sequence_outcome
from jadsumo.analysis.travel import abv_vehicles
from jadsumo.control.controller import JADController
from jadsumo.control.oracle import TwinOracle
from jadsumo.estimation.base import OpenLoopEstimator
from jadsumo.estimation.config import EstimationConfig
from jadsumo.estimation.periodic import PeriodicEstimation
from jadsumo.scenario.errors import ScenarioError
from jadsumo.scenario.schema import Scenario
from jadsumo.units import veh_h_to_si, veh_km_to_si

SEQ = {"jad.abv": True, "jad.enabled": True, "jad.dispatch": "trigger", "jad.mode": "sequential"}


def jammed_open_loop(s: Scenario) -> PeriodicEstimation:
    """An open-loop estimate of ``s`` holding a jam of 80 veh/km in the cells 6 000-8 600 m (10
    veh/km elsewhere) and an entrance flow of 1 000 veh/h."""
    est = PeriodicEstimation(s, "open-loop")
    rho = np.full(est.grid.n_cells, veh_km_to_si(10.0))
    rho[60:86] = veh_km_to_si(80.0)
    est.estimator = OpenLoopEstimator(
        est.grid, est.grid.theta_ini, est.layout, EstimationConfig.from_scenario(s), rho0=rho
    )
    est.last_inflow_vps = veh_h_to_si(1000.0)
    return est


def controller(oracle: TwinOracle | None = None, **jad: object) -> JADController:
    """A sequential controller over an open-loop estimate that holds a jam of 80 veh/km in the
    cells 6 000-8 600 m and an entrance flow of 1 000 veh/h: the trigger fires whenever it is
    checked (the estimate is never advanced here)."""
    s = Scenario().replace({**SEQ, **{f"jad.{k}": v for k, v in jad.items()}})
    est = jammed_open_loop(s)
    return JADController(s, est, oracle)


def drive(jad: JADController, vehicle: str, t0: float) -> float:
    """The current AbV enters, starts at 100 m, and passes p_jen and then 9 000 m; returns
    the time of the last period."""
    jad.assign(vehicle)
    jad.on_period(t0, 100.0, 20.0)
    assert jad.started and jad.t_ep is not None
    jad.on_period(t0 + 60.0, 8950.0, 20.0)  # past p_jen = 8 900: finished
    assert jad.plan is not None and jad.plan.finished
    return t0 + 60.0


def test_the_next_abv_goes_only_after_the_last_has_passed_release_m() -> None:
    jad = controller(release_m=9100.0, max_abvs=3)
    jad.on_period(600.0, None)
    assert len(jad.plans) == 1 and jad.awaiting_vehicle and jad.dispatched_s == 600.0
    jad.on_period(660.0, None)  # dispatched, no vehicle in yet: nothing new
    assert len(jad.plans) == 1 and len(jad.trigger_rows) == 1
    t = drive(jad, "v00010", 720.0)
    jad.on_period(t + 60.0, 9050.0)  # finished, but short of release_m = 9 100
    assert len(jad.plans) == 1
    jad.on_period(t + 120.0, 9150.0)  # past it: the trigger is checked again and fires
    assert len(jad.plans) == 2 and jad.plans[1].dispatched_s == t + 120.0
    assert jad.plans[1].number == 2 and jad.awaiting_vehicle
    assert jad.dispatched_s == 600.0  # the first AbV's, as in single mode
    # a plan of its own: the second AbV's shadow starts from its own position
    jad.assign("v00020")
    jad.on_period(t + 180.0, 300.0, 20.0)
    assert jad.plans[1].predictions[0].shadow_pos_m == 300.0
    assert jad.plans[0].predictions[-1].abv == 1 and jad.plans[1].predictions[-1].abv == 2


def test_an_abv_that_left_the_road_releases_the_next() -> None:
    jad = controller(release_m=10000.0)
    jad.on_period(600.0, None)
    t = drive(jad, "v00010", 660.0)
    jad.on_period(t + 60.0, 9990.0)
    assert len(jad.plans) == 1
    jad.on_period(t + 120.0, None)  # it left the road
    assert len(jad.plans) == 2


def test_at_most_max_abvs_and_one_in_single_mode() -> None:
    jad = controller(max_abvs=2)
    t = 600.0
    for k in range(4):
        jad.on_period(t, None)
        if jad.awaiting_vehicle:
            t = drive(jad, f"v{k:05d}", t + 60.0)
        t += 60.0
    assert [p.number for p in jad.plans] == [1, 2]
    single = controller(mode="single", max_abvs=5)
    single.on_period(600.0, None)
    drive(single, "v00001", 660.0)
    for t in (780.0, 840.0, 900.0):
        single.on_period(t, None)
    assert len(single.plans) == 1 and single.jad.n_abvs_max == 1


def test_the_tables_have_one_row_block_per_abv() -> None:
    jad = controller()
    jad.on_period(600.0, None)
    t = drive(jad, "v00010", 660.0)
    jad.record(700.0, 100.0, 20.0, 19.9, "slow-in")
    jad.on_period(t + 60.0, None)
    jad.assign("v00020")
    jad.record(900.0, 50.0, 20.0, 19.9, "slow-in")
    pred, abv, disp = jad.predictions_table(), jad.abv_table(), jad.dispatch_table()
    assert list(pred.columns) == ["abv", "t_s", "shadow_pos_m", "shadow_speed_mps", "t_ep_s"]
    assert set(pred["abv"]) == {1}
    assert abv[["abv", "vehicle", "t_s"]].values.tolist() == [
        [1, "v00010", 700.0], [2, "v00020", 900.0]
    ]  # fmt: skip
    assert disp["vehicle"].tolist() == ["v00010", "v00020"]
    assert disp["dispatch_s"].tolist() == [600.0, t + 60.0]
    empty = controller().abv_table()
    assert list(empty.columns) == list(abv.columns) and len(empty) == 0


V = 27.0  # the twin's speed: the driver's desired speed, which the oracle's trigger uses


def twin_tables() -> tuple[pd.DataFrame, pd.DataFrame]:
    """A twin of three vehicles at 27 m/s entering at 10, 70, 130 s; the second is held up
    by 30 s at 5 400 m."""
    rows = []
    for k, d in enumerate((10.0, 70.0, 130.0)):
        for t in np.arange(d, d + 800.0, 1.0):
            x = V * (t - d)
            if k == 1:
                x = min(x, 5400.0) if t < d + 230.0 else V * (t - d - 30.0)
            rows.append((float(t), f"v{k}", float(x)))
    traj = pd.DataFrame(rows, columns=["t_s", "vehicle", "pos_m"])
    travel = pd.DataFrame({"vehicle": ["v0", "v1", "v2"], "depart_s": [10.0, 70.0, 130.0]})
    return travel, traj


def test_the_oracle_reads_the_twins_vehicles() -> None:
    oracle = TwinOracle(*twin_tables(), p_ep_m=9180.0)
    free = 9180.0 / V  # 340 s
    assert oracle.next_vehicle(0.0) == "v0" and oracle.next_vehicle(10.0) == "v1"
    assert oracle.next_vehicle(130.0) is None
    assert oracle.crossing_s("v0", 9180.0) == pytest.approx(10.0 + free)
    assert oracle.crossing_s("v1", 9180.0) == pytest.approx(70.0 + free + 30.0)
    assert oracle.crossing_s("v0", 1e6) is None and oracle.crossing_s("x", 0.0) is None
    # delay against V: the 10 s to its entry for v0, plus the 30 s hold-up for v1
    assert oracle.delay_s(0.0, V) == pytest.approx(10.0)
    assert oracle.delay_s(60.0, V) == pytest.approx(10.0 + 30.0)
    res = oracle.shadow("v1", 100.0, 60.0)
    assert res.positions_m.tolist() == pytest.approx([V * 30.0, V * 90.0])
    assert res.carried_m == pytest.approx(V * 90.0)
    assert res.t_ep_s == pytest.approx(70.0 + free + 30.0)
    assert oracle.shadow("v1", 600.0, 60.0).t_ep_s is None  # passed p_ep already


def test_the_oracle_controller_steers_for_the_twins_end_time() -> None:
    oracle = TwinOracle(*twin_tables(), p_ep_m=9180.0)
    jad = controller(oracle, prediction="oracle", trigger_delay_s=20.0, p_ep_m=9180.0)
    jad.on_period(0.0, None)  # v0 would be delayed 10 s (< 20): no dispatch
    assert jad.plans == [] and jad.trigger_rows[0][1] == pytest.approx(10.0)
    jad.on_period(60.0, None)  # v1 would be held up: fire
    assert len(jad.plans) == 1
    jad.assign("v1")
    jad.on_period(120.0, 1000.0, 20.0)
    assert jad.t_ep == pytest.approx(70.0 + 9180.0 / V + 30.0)
    assert jad.plans[0].predictions[0].shadow_pos_m == 1000.0
    jad.on_period(180.0, 2000.0, 20.0)  # carried along the twin's vehicle: at 180 s
    assert jad.plans[0].predictions[1].shadow_pos_m == pytest.approx(V * 110.0)
    with pytest.raises(ValueError, match="oracle"):
        controller(prediction="oracle")


def test_the_oracle_split_takes_either_the_trigger_or_the_end_time_from_the_twin() -> None:
    """ "oracle-end": the estimate's trigger (the jammed estimate fires at once), the twin's
    t_ep; "oracle-dispatch": the twin's trigger (not before v1 is held up), the estimate's t_ep."""
    twin_t_ep = 70.0 + 9180.0 / V + 30.0
    end = controller(TwinOracle(*twin_tables(), p_ep_m=9180.0), prediction="oracle-end",
                     trigger_delay_s=20.0, p_ep_m=9180.0)  # fmt: skip
    end.on_period(0.0, None)
    assert len(end.plans) == 1 and end.trigger_rows[0][1] > 100.0  # the estimate's delay
    end.assign("v1")
    end.on_period(120.0, 1000.0, 20.0)
    assert end.t_ep == pytest.approx(twin_t_ep)
    disp = controller(TwinOracle(*twin_tables(), p_ep_m=9180.0), prediction="oracle-dispatch",
                      trigger_delay_s=20.0, p_ep_m=9180.0)  # fmt: skip
    disp.on_period(0.0, None)
    assert disp.plans == [] and disp.trigger_rows[0][1] == pytest.approx(10.0)
    disp.on_period(60.0, None)
    assert len(disp.plans) == 1
    disp.assign("v1")
    disp.on_period(120.0, 1000.0, 20.0)
    estimate = controller(trigger_delay_s=20.0, p_ep_m=9180.0)
    estimate.on_period(60.0, None)
    estimate.assign("v1")
    estimate.on_period(120.0, 1000.0, 20.0)
    assert disp.t_ep == estimate.t_ep != pytest.approx(twin_t_ep)  # the estimate's end time
    for mode in ("oracle-end", "oracle-dispatch"):
        with pytest.raises(ValueError, match=mode):
            controller(prediction=mode)


def test_sequential_fields_are_validated() -> None:
    s = Scenario()
    with pytest.raises(ScenarioError, match=r"jad\.mode = 'sequential': needs jad\.dispatch"):
        s.replace({"jad.mode": "sequential"})
    with pytest.raises(ScenarioError, match=r"jad\.max_abvs = 0: must be an integer in \[1, 100\]"):
        s.replace({"jad.max_abvs": 0})
    with pytest.raises(
        ScenarioError,
        match=r"jad\.release_m = 8000\.0: must be 0 \(= jad\.p_jen_m\) or in \[jad\.p_jen_m",
    ):
        s.replace({"jad.release_m": 8000.0})
    for mode in ("oracle", "oracle-end", "oracle-dispatch"):
        with pytest.raises(ScenarioError, match=rf"jad\.prediction = '{mode}': needs jad\.twin"):
            s.replace({**SEQ, "jad.prediction": mode, "jad.twin": False})
    with pytest.raises(ScenarioError, match=r"jad\.mode"):
        s.replace({"jad.mode": "several"})


def test_abv_vehicles_in_the_order_they_entered() -> None:
    traj = pd.DataFrame(
        {
            "t_s": [5.0, 6.0, 1.0, 2.0, 3.0],
            "vehicle": ["v2", "v2", "v9", "v9", "v1"],
            "is_abv": [True, True, True, True, False],
        }
    )
    assert abv_vehicles(traj) == ["v9", "v2"]
    assert abv_vehicles(traj.assign(is_abv=False)) == []
    assert abv_vehicles(pd.DataFrame({"t_s": [1.0], "vehicle": ["abv"]})) == ["abv"]


def test_a_sequence_fails_if_any_abv_fails() -> None:
    assert sequence_outcome(["proper", "under", "over"]) == "under"
    assert sequence_outcome(["proper", "over", "no-jam"]) == "over"
    assert sequence_outcome(["no-jam", "proper"]) == "proper"
    assert sequence_outcome(["no-jam", "not-engaged"]) == "no-jam"
    assert Scenario().jad.release_point_m == Scenario().jad.p_jen_m  # release_m = 0: p_jen
    assert math.isfinite(Scenario().replace({"jad.release_m": 9000.0}).jad.release_point_m)
