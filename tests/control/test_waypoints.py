"""The loops' waypoints (jad.waypoints = "loops"): the slow-in speed that reaches no waypoint
early, Newell's count at every loop ahead in closed form, the plan that carries them, and the
fields that refuse them."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jadsumo.control.abv_plan import AbVPlan
from jadsumo.control.count_end import HALF_VEHICLE, count_waypoints, plan_end_time
from jadsumo.control.forecast import predict_states
from jadsumo.control.law import abv_acceleration, slow_in_speed
from jadsumo.control.shadow import ShadowResult
from jadsumo.estimation.ctm import CTMGrid
from jadsumo.scenario.errors import ScenarioError
from jadsumo.scenario.loading import load_scenario
from jadsumo.scenario.model_sections import JAD
from jadsumo.scenario.schema import Scenario

PARAMS = JAD()  # paper values: p_ep 9 200 m, v_si_min 5 m/s
V_DES = 27.0
GRID = CTMGrid.from_scenario(Scenario())
THETA = np.array(GRID.theta_ini)
LOOPS = np.arange(0, GRID.n_cells + 1, 5)  # a loop every 500 m, the entrance's first


def test_without_waypoints_the_speed_is_eq_21() -> None:
    assert slow_in_speed(1000.0, 100.0, 500.0, 9200.0, V_DES, 5.0, ()) == 20.5


def test_a_waypoint_ahead_and_not_yet_due_bounds_the_speed() -> None:
    # (p_ep, t_ep) alone: 8 200 m in 400 s, 20.5 m/s; a jam at 5 000 m until t = 400 s:
    # 4 000 m in 300 s, 13.33 m/s
    ways = ((5000.0, 400.0), (7000.0, 300.0))  # the second: 6 000 m in 200 s, 30 m/s
    assert slow_in_speed(1000.0, 100.0, 500.0, 9200.0, V_DES, 5.0, ways) == pytest.approx(
        4000.0 / 300.0
    )
    # behind the AbV, or already due: no bound
    assert slow_in_speed(1000.0, 100.0, 500.0, 9200.0, V_DES, 5.0, ((900.0, 900.0),)) == 20.5
    assert slow_in_speed(1000.0, 100.0, 500.0, 9200.0, V_DES, 5.0, ((2000.0, 90.0),)) == 20.5
    # the bounds of eq. 21 still hold: never below v_si_min
    assert slow_in_speed(1000.0, 100.0, 500.0, 9200.0, V_DES, 5.0, ((1100.0, 200.0),)) == 5.0


@settings(derandomize=True, max_examples=300, deadline=None)
@given(
    p=st.floats(0.0, 8900.0),
    lead=st.floats(1.0, 3000.0),
    ways=st.lists(st.tuples(st.floats(0.0, 9200.0), st.floats(0.0, 3000.0)), max_size=6),
)
def test_at_the_slow_in_speed_the_abv_reaches_no_waypoint_early(
    p: float, lead: float, ways: list[tuple[float, float]]
) -> None:
    t = 100.0
    points = tuple((x, t + d) for x, d in ways)
    v = slow_in_speed(p, t, t + lead, PARAMS.p_ep_m, V_DES, PARAMS.v_si_min_mps, points)
    assert PARAMS.v_si_min_mps <= v <= V_DES
    if v > PARAMS.v_si_min_mps:  # not held up by the lower bound of eq. 21
        for x, due in ((PARAMS.p_ep_m, t + lead), *points):
            if x > p and due > t:
                assert p + v * (due - t) <= x + 1e-6 * max(x, 1.0)  # there no earlier than due


def test_the_acceleration_steers_for_the_waypoint() -> None:
    # v = 20 m/s, the waypoint's 13.33 m/s: brake at the slow-in bound, −1 m/s²
    a, mode = abv_acceleration(1000.0, 20.0, 100.0, 500.0, 0.3, PARAMS, V_DES,
                               waypoints=((5000.0, 400.0),))  # fmt: skip
    assert (a, mode) == (PARAMS.a_si_min_mps2, "slow-in")
    # without it eq. 21's 20.5 m/s: accelerate
    assert abv_acceleration(1000.0, 20.0, 100.0, 500.0, 0.3, PARAMS, V_DES)[0] > 0.0


def _free(q_vps: float) -> np.ndarray:
    """Steady free flow at q (below the sag's capacity) everywhere, the inflow q too: the flux
    across every boundary is q at every step."""
    rho = np.full(GRID.n_cells, q_vps / THETA[0])
    return predict_states(rho, THETA, GRID, q_vps, 300)


def test_each_loop_is_passed_when_its_flux_has_carried_the_vehicles_ahead() -> None:
    q, rank = 0.4, 400.0
    cum = np.full(LOOPS.size, 300.0) - np.arange(LOOPS.size) * 10.0  # 10 fewer per loop
    cum[:4] = rank + 5.0  # the AbV is past the first four loops (0 to 1 500 m)
    ways = count_waypoints(_free(q), THETA, GRID, 1000.0, p_ep_m=9200.0, boundaries=LOOPS,
                           cumulative_veh=cum, rank_veh=rank)  # fmt: skip
    xs = [x for x, _ in ways]
    assert xs == [500.0 * j for j in range(4, 19)]  # 2 000 to 9 000 m; 9 500 m is past p_ep
    for x, due in ways:
        ahead = rank - cum[int(x // 500)]
        assert due == pytest.approx(1000.0 + (ahead + HALF_VEHICLE) / q, rel=1e-12)


def test_the_waypoint_at_p_ep_is_the_count_end_time() -> None:
    q, rank = 0.4, 400.0
    cum = np.linspace(450.0, 300.0, LOOPS.size)
    states = _free(q)
    ways = dict(count_waypoints(states, THETA, GRID, 1000.0, p_ep_m=9000.0, boundaries=LOOPS,
                                cumulative_veh=cum, rank_veh=rank))  # fmt: skip
    # the shadow at 8 000 m: free flow to p_ep (37 s) is no bound on the count's 214 s
    t_ep = plan_end_time(
        states, THETA, GRID, 1000.0, 8000.0, p_ep_m=9000.0, boundaries=LOOPS,
        cumulative_veh=cum, rank_veh=rank, flow_vps=np.full(LOOPS.size, q),
        occupancy=np.full(LOOPS.size, 0.1), l_eff_m=4.0,
    )  # fmt: skip
    assert ways[9000.0] == pytest.approx(t_ep, rel=1e-12)


def test_a_broken_count_or_a_count_beyond_the_horizon_gives_no_waypoint() -> None:
    cum = np.full(LOOPS.size, 300.0)
    cum[10] = math.nan  # the loop at 5 000 m missed a period
    ways = count_waypoints(_free(0.4), THETA, GRID, 1000.0, p_ep_m=9200.0, boundaries=LOOPS,
                           cumulative_veh=cum, rank_veh=400.0)  # fmt: skip
    assert 5000.0 not in dict(ways) and len(ways) == 17
    # 100 vehicles ahead at 0.4 veh/s take 251 s; 60 steps of 3 s hold 180 s
    short = predict_states(np.full(GRID.n_cells, 0.4 / THETA[0]), THETA, GRID, 0.4, 60)
    assert count_waypoints(short, THETA, GRID, 1000.0, p_ep_m=9200.0, boundaries=LOOPS,
                           cumulative_veh=cum, rank_veh=400.0) == ()  # fmt: skip


def _walk(t_ep: float | None, ways: tuple[tuple[float, float], ...]):  # type: ignore[no-untyped-def]
    def walk(p0: float, v0: float | None, t: float, carry: float) -> ShadowResult:
        return ShadowResult(np.array([t]), np.array([p0]), t_ep, p0 + 600.0, None, ways)

    return walk


def test_the_plan_carries_the_waypoints_with_its_end_time() -> None:
    plan = AbVPlan(1, 0.0, rank_veh=10.0, vehicle="v1")
    ways = ((5000.0, 400.0),)
    plan.update(100.0, 1000.0, 20.0, PARAMS, 60.0, _walk(500.0, ways))
    assert plan.t_ep == 500.0 and plan.waypoints == ways
    # the shadow does not reach p_ep within the horizon: no end time, no waypoints
    plan.update(160.0, 2000.0, 20.0, PARAMS, 60.0, _walk(None, ways))
    assert plan.t_ep is None and plan.waypoints == ()


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        (["jad.waypoints='loops'", "jad.dispatch='trigger'"], "needs jad.end_time = 'count'"),
        (["jad.waypoints='bogus'"], "jad.waypoints"),
    ],
)
def test_waypoints_it_cannot_use_are_refused(overrides: list[str], match: str) -> None:
    with pytest.raises(ScenarioError, match=match) as err:
        load_scenario("default", overrides)
    assert "jad.waypoints" in str(err.value)


def test_the_loops_waypoints_with_the_count_end_time_are_valid() -> None:
    s = load_scenario(
        "default", ["jad.waypoints='loops'", "jad.end_time='count'", "jad.dispatch='trigger'"]
    )
    assert s.jad.waypoints == "loops" and Scenario().jad.waypoints == "end"


def test_the_diagnostic_cell_waypoints_agree_with_the_loops_and_add_the_vehicles_between() -> None:
    """``tools/cell_waypoints.py`` (docs/experiments.md, "Held up by a jam between loops"):
    at a loop its waypoint is the controller's; at a boundary between loops the vehicles
    ahead gain the estimate's vehicles past the loop, ρ·Δx a cell, at free flow q/v_fr."""
    from tools.cell_waypoints import cell_waypoints

    q, rank = 0.4, 400.0
    cum = np.full(LOOPS.size, 300.0) - np.arange(LOOPS.size) * 10.0
    states = _free(q)
    loops = dict(count_waypoints(states, THETA, GRID, 1000.0, p_ep_m=9200.0, boundaries=LOOPS,
                                 cumulative_veh=cum, rank_veh=rank))  # fmt: skip
    cells = cell_waypoints(states, THETA, GRID, 1000.0, 9200.0, [int(b) for b in LOOPS], cum,
                           rank, 1950.0)  # fmt: skip
    assert [x for x, _, _ in cells] == [100.0 * b for b in range(20, 93)]  # 2 000 to 9 200 m
    per_cell = q / THETA[0] * GRID.cell_m  # vehicles in one free-flow cell
    for x, due, at_loop in cells:
        assert at_loop == (x % 500.0 == 0.0)
        if at_loop:
            assert due == pytest.approx(loops[x], rel=1e-12)
        ahead = rank - cum[int(x // 500)] + (x % 500.0) / GRID.cell_m * per_cell
        assert due == pytest.approx(1000.0 + (ahead + HALF_VEHICLE) / q, rel=1e-9)
