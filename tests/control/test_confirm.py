"""The loops' confirmation of the trigger's jam (``jad.trigger_confirm = "loop"``), without
SUMO: a loop's speed q·L_eff/o from the period's flow and occupancy, the jam below 15 m/s at a
loop between p_jst and p_ep, and the trigger that waits for it (single and sequential)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from jadsumo.control.confirm import loop_speeds, loops_show_jam
from jadsumo.control.controller import JADController
from jadsumo.control.forecast import JAM_SPEED_MPS
from jadsumo.estimation.periodic import PeriodicEstimation
from jadsumo.scenario.errors import ScenarioError
from jadsumo.scenario.schema import Scenario
from jadsumo.units import veh_h_to_si
from tests.control.test_sequential import jammed_open_loop

TRIGGER = {"jad.abv": True, "jad.enabled": True, "jad.dispatch": "trigger"}
L = 4.0  # the default vehicle length, the observation model's L_eff


def test_a_loops_speed_is_flow_over_the_density_its_occupancy_gives() -> None:
    q = np.array([0.5, 0.5, 0.0, 0.2, math.nan, 0.3, 0.4])  # veh/s
    o = np.array([0.08, 0.2, 0.9, 0.0, 0.1, math.nan, 1.0])  # fraction of the period
    v = loop_speeds(q, o, L)
    # k = o/L veh/m, v = q/k: 0.5 veh/s over 0.02 veh/m = 25 m/s; over 0.05 veh/m = 10 m/s
    assert v[:3].tolist() == pytest.approx([25.0, 10.0, 0.0])
    assert np.isnan(v[3:6]).all()  # nobody over the loop, or a value missing: no speed
    assert v[6] == pytest.approx(0.4 * L / 1.0)
    # free flow at the default FD: ρ = 1 000 veh/h / 27 m/s, o = L·ρ, reads back 27 m/s
    q_ff = veh_h_to_si(1000.0)
    assert loop_speeds([q_ff], [L * q_ff / 27.0], L)[0] == pytest.approx(27.0)


def test_a_jam_is_a_loop_below_the_jam_speed() -> None:
    q = 0.5
    at = q * L / JAM_SPEED_MPS  # the occupancy at which the loop reads exactly 15 m/s
    assert not loops_show_jam([q], [at], L)  # 15 m/s is not below 15
    assert loops_show_jam([q], [at * 1.001], L)
    assert loops_show_jam([0.6, q], [0.02, at * 1.001], L)  # any loop will do
    assert not loops_show_jam([0.6, math.nan, 0.1], [0.02, 0.5, 0.0], L)
    assert not loops_show_jam([], [], L)
    assert loops_show_jam([0.0], [0.95], L)  # standing over the loop, nobody crossing it


@pytest.mark.parametrize(
    ("q", "o", "l_eff", "match"),
    [
        ([0.5, 0.5], [0.1], L, "shapes"),
        ([-0.1], [0.1], L, "flow_vps >= 0"),
        ([0.5], [1.5], L, r"occupancy in \[0, 1\]"),  # percent passed as a fraction
        ([0.5], [-0.01], L, r"occupancy in \[0, 1\]"),
        ([0.5], [0.1], 0.0, "l_eff_m"),
        ([0.5], [0.1], math.nan, "l_eff_m"),
    ],
)
def test_bad_loop_data_are_refused(
    q: list[float], o: list[float], l_eff: float, match: str
) -> None:
    with pytest.raises(ValueError, match=match):
        loop_speeds(q, o, l_eff)


def controller(**jad: object) -> tuple[JADController, PeriodicEstimation]:
    """A trigger-dispatch controller over an open-loop estimate holding a jam of 80 veh/km in
    the cells 6 000-8 600 m and an entrance flow of 1 000 veh/h: the estimate alone fires."""
    s = Scenario().replace({**TRIGGER, **{f"jad.{k}": v for k, v in jad.items()}})
    est = jammed_open_loop(s)
    return JADController(s, est), est


def loops(est: PeriodicEstimation, jam_at_m: tuple[float, ...] = ()) -> None:
    """The latest period's loop data: free flow at 27 m/s everywhere (1 000 veh/h), 8 m/s at
    the loops at ``jam_at_m``."""
    pos = est.layout.boundary_index * est.grid.cell_m
    q = np.full(pos.size, veh_h_to_si(1000.0))
    v = np.where(np.isin(pos, jam_at_m), 8.0, 27.0)
    est.last_flow_vps, est.last_occupancy = q, L * q / v


def test_without_confirmation_the_estimate_alone_fires() -> None:
    jad, est = controller()
    assert jad.jad.trigger_confirm == "none"  # the default: the rule of earlier versions
    assert est.last_flow_vps is None  # no loop data at all
    jad.on_period(600.0, None)
    assert jad.dispatched_s == 600.0


def test_with_confirmation_the_trigger_waits_for_a_loop_that_shows_the_jam() -> None:
    jad, est = controller(trigger_confirm="loop")
    jad.on_period(600.0, None)  # no loop data yet
    loops(est)
    jad.on_period(660.0, None)  # the loops show free flow
    loops(est, (9500.0, 10000.0))  # a jam, but beyond p_ep = 9 200 m
    jad.on_period(720.0, None)
    assert jad.dispatched_s is None and len(jad.trigger_rows) == 3
    assert all(d >= jad.jad.trigger_delay_s for _, d in jad.trigger_rows)  # the estimate fired
    loops(est, (8500.0,))
    jad.on_period(780.0, None)
    assert jad.dispatched_s == 780.0 and jad.dispatch_delay_s == jad.trigger_rows[-1][1]


@pytest.mark.parametrize(("where", "fires"), [(0.0, True), (9000.0, True), (9500.0, False)])
def test_the_loops_that_count_measure_the_estimates_cells(where: float, fires: bool) -> None:
    """p_jst = 0 to p_ep = 9 200 m: the cells 0-9 300 m, read by the loops at 0 … 9 000 m (each
    measures the cell downstream); the 9 500-m loop is beyond."""
    jad, est = controller(trigger_confirm="loop")
    loops(est, (where,))
    jad.on_period(600.0, None)
    assert (jad.dispatched_s is not None) is fires


def test_the_loops_do_not_fire_a_trigger_the_estimate_does_not() -> None:
    jad, est = controller(trigger_confirm="loop", trigger_delay_s=1000.0)
    loops(est, (8500.0,))
    jad.on_period(600.0, None)
    assert jad.dispatched_s is None


def test_the_loop_data_are_the_fed_ones_in_si() -> None:
    s = Scenario().replace(TRIGGER)
    est = PeriodicEstimation(s, "open-loop")
    n = est.layout.n_loops
    flow, occ = np.full(n, 1800.0), np.full(n, 5.0)
    flow[3], occ[4] = math.nan, math.nan  # dropouts stay missing
    est.period(60.0, flow, occ)
    assert est.last_flow_vps is not None and est.last_occupancy is not None
    assert est.last_flow_vps[0] == pytest.approx(0.5) and est.last_occupancy[0] == 0.05
    assert np.isnan(est.last_flow_vps[3]) and np.isnan(est.last_occupancy[4])


def test_sequential_abvs_each_wait_for_the_loops() -> None:
    jad, est = controller(trigger_confirm="loop", mode="sequential", max_abvs=3)
    loops(est, (8500.0,))
    jad.on_period(600.0, None)
    assert len(jad.plans) == 1
    jad.assign("v00010")
    jad.on_period(660.0, 100.0, 20.0)
    jad.on_period(720.0, 9100.0, 20.0)  # past p_jen: finished and released
    loops(est)  # the jam has gone from the loops
    jad.on_period(780.0, 9500.0)
    assert len(jad.plans) == 1 and len(jad.trigger_rows) == 2
    loops(est, (9000.0,))
    jad.on_period(840.0, 9900.0)
    assert len(jad.plans) == 2 and jad.plans[1].dispatched_s == 840.0


def test_confirmation_needs_the_trigger_dispatch() -> None:
    s = Scenario().replace({"jad.abv": True, "jad.enabled": True})
    with pytest.raises(
        ScenarioError, match=r"jad\.trigger_confirm = 'loop': needs jad\.dispatch = 'trigger'"
    ):
        s.replace({"jad.trigger_confirm": "loop"})
    with pytest.raises(ScenarioError, match=r"jad\.trigger_confirm: 'loops' is not allowed"):
        Scenario().replace({**TRIGGER, "jad.trigger_confirm": "loops"})
