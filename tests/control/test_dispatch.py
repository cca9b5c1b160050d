"""The trigger dispatch (``jad.dispatch = "trigger"``): the estimate decides when the AbV goes.

The rule (module docstring of :mod:`jadsumo.control.controller`): after an analysis, fire when
the estimate shows a jam between p_jst and p_ep and a shadow launched at the entrance reaches
p_ep within the horizon, delayed by at least ``jad.trigger_delay_s`` against free flow.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from jadsumo.control.controller import JADController
from jadsumo.control.forecast import equilibrium_speed, predict_states
from jadsumo.control.shadow_bounded import bounded_shadow
from jadsumo.estimation.base import OpenLoopEstimator
from jadsumo.estimation.config import EstimationConfig
from jadsumo.estimation.periodic import PeriodicEstimation
from jadsumo.scenario.schema import Scenario
from jadsumo.units import veh_h_to_si, veh_km_to_si

TRIGGER = {"jad.abv": True, "jad.enabled": True, "jad.dispatch": "trigger"}


def controller(
    jam_veh_km: float, inflow_veh_h: float, **jad: object
) -> tuple[JADController, PeriodicEstimation]:
    """A trigger-dispatch controller over an open-loop estimate holding a jam of
    ``jam_veh_km`` in the cells 6 000-8 600 m (none if 0) and the entrance flow given."""
    s = Scenario().replace({**TRIGGER, **{f"jad.{k}": v for k, v in jad.items()}})
    est = PeriodicEstimation(s, "open-loop")
    rho = np.full(est.grid.n_cells, veh_km_to_si(10.0))
    if jam_veh_km:
        rho[60:86] = veh_km_to_si(jam_veh_km)
    est.estimator = OpenLoopEstimator(
        est.grid, est.grid.theta_ini, est.layout, EstimationConfig.from_scenario(s), rho0=rho
    )
    est.last_inflow_vps = veh_h_to_si(inflow_veh_h)
    return JADController(s, est), est


def expected_delay(jad: JADController, est: PeriodicEstimation, t_s: float) -> float | None:
    """The predicted delay of a vehicle entering at ``t_s``, computed directly."""
    e, g = est.estimator, est.grid
    n = math.ceil(jad.jad.horizon_s / g.step_s)
    states = predict_states(e.densities, e.theta, g, est.last_inflow_vps, n)
    v = equilibrium_speed(states, e.theta, g)  # the bounded shadow (jad.shadow's default)
    s = jad.scenario
    res = bounded_shadow(0.0, v[0, 0], t_s, v, g, e.theta[0], s.jad.p_ep_m, s.driver, s.road)
    if res.t_ep_s is None:
        return None
    return res.t_ep_s - t_s - jad.jad.p_ep_m / float(e.theta[0])


def test_no_jam_in_the_estimate_never_fires() -> None:
    jad, _ = controller(0.0, 1000.0)
    for t in (60.0, 120.0, 180.0):
        jad.on_period(t, None)
    assert jad.dispatched_s is None and jad.dispatch_delay_s is None
    assert [r[0] for r in jad.trigger_rows] == [60.0, 120.0, 180.0]
    assert all(math.isnan(d) for _, d in jad.trigger_rows)
    assert jad.predictions == []  # nothing to predict for before an AbV exists


def test_a_jam_that_clears_fires_with_the_shadows_delay() -> None:
    jad, est = controller(80.0, 1000.0)
    want = expected_delay(jad, est, 600.0)
    assert want is not None and want >= jad.jad.trigger_delay_s  # the jam delays a vehicle
    jad.on_period(600.0, None)
    assert jad.dispatched_s == 600.0
    assert jad.dispatch_delay_s == pytest.approx(want, abs=1e-9)
    jad.on_period(660.0, None)  # fired once: the next periods are the AbV's predictions
    assert jad.dispatched_s == 600.0 and len(jad.trigger_rows) == 1


def test_a_delay_below_the_threshold_does_not_fire() -> None:
    probe, est = controller(80.0, 1000.0)
    delay = expected_delay(probe, est, 600.0)
    assert delay is not None
    jad, _ = controller(80.0, 1000.0, trigger_delay_s=delay + 1.0)
    jad.on_period(600.0, None)
    assert jad.dispatched_s is None
    assert jad.trigger_rows[0][1] == pytest.approx(delay, abs=1e-9)
    jad, _ = controller(80.0, 1000.0, trigger_delay_s=delay - 1.0)
    jad.on_period(600.0, None)
    assert jad.dispatched_s == 600.0


def test_a_jam_that_does_not_clear_within_the_horizon_does_not_fire() -> None:
    # inflow far above the sag's capacity (18 veh/km x 27 m/s = 1 750 veh/h): the predicted
    # queue only grows, a shadow from the entrance does not reach p_ep in a short horizon
    jad, est = controller(120.0, 2400.0, horizon_s=600.0)
    assert expected_delay(jad, est, 600.0) is None
    jad.on_period(600.0, None)
    assert jad.dispatched_s is None and math.isnan(jad.trigger_rows[0][1])


def test_a_fixed_dispatch_is_its_departure() -> None:
    s = Scenario().replace({"jad.abv": True, "jad.enabled": True, "jad.abv_depart_s": 900.0})
    jad = JADController(s, PeriodicEstimation(s, "open-loop"))
    assert jad.dispatched_s == 900.0 and jad.dispatch_delay_s is None
    jad.on_period(60.0, None)
    assert jad.trigger_rows == []


def test_the_trigger_dispatch_adds_no_vehicle() -> None:
    s = Scenario().replace(TRIGGER)
    assert s.jad.abv and not s.jad.extra_vehicle
    assert Scenario().replace({"jad.abv": True}).jad.extra_vehicle
    # the departure of a trigger dispatch is not checked against the run: it is not used
    Scenario().replace({**TRIGGER, "jad.abv_depart_s": 1e9})
