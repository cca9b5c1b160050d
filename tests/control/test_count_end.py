"""The end time from the loops' counts (jad.end_time = "count"): Newell's cumulative count in
closed form, the CTM flux it reads, and the cases where it gives none."""

from __future__ import annotations

import math

import numpy as np
import pytest

from jadsumo.control.count_end import (
    HALF_VEHICLE,
    boundary_flows,
    count_end_time,
    count_loop,
    count_warnings,
    end_time_from_counts,
    plan_end_time,
)
from jadsumo.control.forecast import equilibrium_speed, predict_states
from jadsumo.estimation.ctm import CTMGrid, fluxes
from jadsumo.scenario.errors import ScenarioError
from jadsumo.scenario.loading import load_scenario
from jadsumo.scenario.schema import Scenario

GRID = CTMGrid.from_scenario(Scenario())
THETA = np.array(GRID.theta_ini)
Q_SAG = THETA[0] * THETA[2]  # the sag cells' capacity [veh/s]


def test_a_constant_flow_carries_n_vehicles_in_n_over_q() -> None:
    assert count_end_time(np.full(100, 0.5), 3.0, 1000.0, 7.25) == pytest.approx(1014.5)
    assert count_end_time(np.full(100, 0.5), 3.0, 1000.0, 0.0) == 1000.0
    assert count_end_time(np.full(100, 0.5), 3.0, 1000.0, -2.0) == 1000.0


def test_the_time_is_linear_within_the_step_that_completes_the_count() -> None:
    q = np.array([0.0, 0.2, 1.0, 0.5])  # 0, 0.6, 3.6, 5.1 vehicles by the ends of the steps
    assert count_end_time(q, 3.0, 0.0, 0.6) == pytest.approx(6.0)
    assert count_end_time(q, 3.0, 0.0, 2.1) == pytest.approx(6.0 + 1.5 / 1.0)
    assert count_end_time(q, 3.0, 0.0, 5.1) == pytest.approx(12.0)
    assert count_end_time(q, 3.0, 0.0, 5.2) is None  # beyond the steps given
    with pytest.raises(ValueError, match="n_veh"):
        count_end_time(q, 3.0, 0.0, math.nan)


def test_the_boundary_flow_is_the_ctms_flux_there() -> None:
    rng = np.random.default_rng(7)
    states = rng.uniform(0.0, GRID.rho_jam_vpm, size=(6, GRID.n_cells))
    for b in (1, 45, GRID.sag_from_cell, GRID.n_cells - 1):
        want = [fluxes(row, THETA, GRID, 0.3)[b] for row in states]
        np.testing.assert_allclose(boundary_flows(states, THETA, GRID, b), want, rtol=0, atol=0)
    with pytest.raises(ValueError, match="interior"):
        boundary_flows(states, THETA, GRID, 0)


def _queue_at_the_sag() -> np.ndarray:
    """A standing queue on the 29 cells before the sag, the sag cells empty."""
    rho = np.zeros(GRID.n_cells)
    rho[60 : GRID.sag_from_cell] = 0.08  # congested: above ρ_cr,nor, holds 232 vehicles
    return predict_states(rho, THETA, GRID, 0.0, 200)


def test_a_queue_at_the_sag_discharges_the_vehicles_ahead_at_the_sag_capacity() -> None:
    states = _queue_at_the_sag()
    b = GRID.sag_from_cell
    np.testing.assert_allclose(boundary_flows(states[:100], THETA, GRID, b), Q_SAG, rtol=1e-12)
    got = end_time_from_counts(
        states, THETA, GRID, 500.0, loop_boundary=b, ahead_veh=20.0, tail_m=300.0,
        tail_speed_mps=15.0,
    )  # fmt: skip
    assert got == pytest.approx(500.0 + (20.0 + HALF_VEHICLE) / Q_SAG + 300.0 / 15.0, rel=1e-12)


def test_the_count_loop_is_the_last_loop_at_or_before_p_ep() -> None:
    b = np.arange(0, GRID.n_cells + 1, 5)  # every 500 m
    assert count_loop(b, GRID, 9200.0) == 18  # the loop at 9 000 m
    assert count_loop(b, GRID, 9500.0) == 19  # on p_ep itself
    assert count_loop(np.array([0, 100]), GRID, 9200.0) is None  # the entrance only


def _plan(**kw: object) -> float | None:
    """plan_end_time on the sag queue, a loop at every sag-cell boundary 85..95."""
    b = np.array([0, 85, 89, 92, 95])
    args: dict[str, object] = dict(
        p_ep_m=8900.0, boundaries=b, cumulative_veh=np.array([500.0, 450.0, 430.0, 0, 0]),
        rank_veh=450.0, flow_vps=np.full(5, 0.5), occupancy=np.full(5, 0.1), l_eff_m=5.0,
    )  # fmt: skip
    args.update(kw)
    return plan_end_time(_queue_at_the_sag(), THETA, GRID, 500.0, 8000.0, **args)  # type: ignore[arg-type]


def test_the_plan_counts_at_the_loop_and_never_beats_free_flow() -> None:
    # the loop at 8 900 m = p_ep: 20 vehicles ahead of the AbV still to pass it, no tail
    assert _plan() == pytest.approx(500.0 + 20.5 / Q_SAG, rel=1e-12)
    # nothing ahead: half a vehicle at the loop, but the shadow at 8 000 m is 900 m away
    assert _plan(rank_veh=430.0) == pytest.approx(500.0 + 900.0 / THETA[0], rel=1e-12)
    # p_ep between two loops: counted at 8 900 m, then 200 m at the loop's speed
    # q·L/o = 0.5·5/0.1 = 25 m/s
    b = np.array([0, 85, 89, 95, 99])
    tail = _plan(p_ep_m=9100.0, boundaries=b)
    assert tail == pytest.approx(500.0 + 20.5 / Q_SAG + 200.0 / 25.0, rel=1e-12)
    # the loop shows no speed (o = 0): the estimate's speed of the cell after it
    v = float(equilibrium_speed(_queue_at_the_sag()[0], THETA, GRID)[89])
    none = _plan(p_ep_m=9100.0, boundaries=b, occupancy=np.zeros(5))
    assert none == pytest.approx(500.0 + 20.5 / Q_SAG + 200.0 / v, rel=1e-12)


def test_the_plan_gives_none_where_the_counts_cannot_say() -> None:
    assert _plan(cumulative_veh=np.array([500.0, 450.0, math.nan, 0, 0])) is None  # a gap
    assert _plan(rank_veh=420.0) is None  # the AbV would be past the loop already
    assert _plan(p_ep_m=100.0) is None  # no loop between the entrance and p_ep


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        (["jad.end_time='count'"], "needs jad.dispatch = 'trigger'"),
        (
            ["jad.end_time='count'", "jad.dispatch='trigger'", "jad.prediction='oracle-end'"],
            "the end time is the twin's",
        ),
        (["jad.end_time='bogus'", "jad.dispatch='trigger'"], "jad.end_time"),
    ],
)
def test_a_count_end_time_it_cannot_use_is_refused(overrides: list[str], match: str) -> None:
    with pytest.raises(ScenarioError, match=match) as err:
        load_scenario("default", overrides)
    assert "jad.end_time" in str(err.value)


def test_the_count_end_time_with_the_trigger_dispatch_is_valid() -> None:
    s = load_scenario("default", ["jad.end_time='count'", "jad.dispatch='trigger'"])
    assert s.jad.end_time == "count"


def test_loops_that_do_not_count_exactly_are_warned_of() -> None:
    trig = ["jad.end_time='count'", "jad.dispatch='trigger'"]
    assert count_warnings(load_scenario("default", trig)) == []
    assert count_warnings(load_scenario("default", ["jad.dispatch='trigger'",
                                                    "detectors.flow_noise_sd_veh_h=150"])) == []  # fmt: skip
    (noise,) = count_warnings(
        load_scenario("default", [*trig, "detectors.flow_noise_sd_veh_h=150"])
    )
    assert "detectors.flow_noise_sd_veh_h = 150" in noise and "random walk" in noise
    stuck = [*trig, "detectors.fault='stuck'", "detectors.fault_loops_m=[9000.0]",
             "detectors.fault_from_s=100.0", "detectors.fault_until_s=200.0"]  # fmt: skip
    (msg,) = count_warnings(load_scenario("default", stuck))
    assert "detectors.fault = 'stuck'" in msg
