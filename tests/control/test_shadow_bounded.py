"""The bounded-acceleration shadow (``jad.shadow = "bounded"``) against closed forms, an ODE
solver and the paper's shadow."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from jadsumo.control.shadow import shadow_from_speeds
from jadsumo.control.shadow_bounded import SUBSTEPS, bounded_shadow, free_road_accel
from jadsumo.estimation.ctm import CTMGrid
from jadsumo.scenario.schema import Driver, Road

GRID = CTMGrid(100.0, n_cells=20, step_s=3.0, sag_from_cell=20, rho_jam_vpm=0.1429,
               theta_ini=(27.0, 0.023, 0.018))  # fmt: skip
FLAT = Road(length_m=2000.0, sag_begin_m=1500.0, sag_end_m=1800.0, grade_down=0.0, grade_up=0.0)
DRIVER = Driver()
K = 200  # rows: 600 s


def speeds(v: float | np.ndarray) -> np.ndarray:
    return np.broadcast_to(np.asarray(v, dtype=float), (K + 1, GRID.n_cells)).copy()


def test_free_road_accel_is_idm_plus_free_term_with_the_grade() -> None:
    road = Road()
    a = free_road_accel(20.0, 5000.0, DRIVER, road)
    want = DRIVER.alpha_mps2 * (1 - (20.0 / DRIVER.v_des_mps) ** DRIVER.delta)
    assert a == pytest.approx(want - DRIVER.theta_mps2 * road.grade_down, abs=1e-12)
    mid = 0.5 * (road.sag_begin_m + road.sag_end_m)
    g_mid = 0.5 * (road.grade_down + road.grade_up)
    assert free_road_accel(0.0, mid, DRIVER, road) == pytest.approx(
        DRIVER.alpha_mps2 - DRIVER.theta_mps2 * g_mid, abs=1e-12
    )
    assert free_road_accel(DRIVER.v_des_mps, 9500.0, DRIVER, road) == pytest.approx(
        -DRIVER.theta_mps2 * road.grade_up, abs=1e-12
    )


def test_at_a_constant_cell_speed_it_is_the_papers_shadow() -> None:
    v = 25.0  # below v_des: the free-road term is positive, the cell's speed caps it
    res = bounded_shadow(130.0, v, 60.0, speeds(v), GRID, v, 1850.0, DRIVER, FLAT, carry_s=60.0)
    paper = shadow_from_speeds(130.0, 60.0, speeds(v), GRID, v, 1850.0, carry_s=60.0)
    assert res.t_ep_s == pytest.approx(60.0 + (1850.0 - 130.0) / v, abs=1e-9)
    assert res.t_ep_s == pytest.approx(paper.t_ep_s, abs=1e-9)
    assert res.carried_m == pytest.approx(130.0 + 60.0 * v, abs=1e-9)
    assert res.carried_v_mps == v
    np.testing.assert_allclose(res.positions_m, paper.positions_m, atol=1e-9)


def test_from_standstill_it_follows_the_free_road_ode() -> None:
    """v' = α(1 − (v/v_des)^δ) on a flat road, capped at the cell speed: against solve_ivp."""
    cap = 26.0
    res = bounded_shadow(0.0, 0.0, 0.0, speeds(cap), GRID, cap, 1500.0, DRIVER, FLAT)

    def rhs(_t: float, y: np.ndarray) -> list[float]:
        a = DRIVER.alpha_mps2 * (1 - (y[1] / DRIVER.v_des_mps) ** DRIVER.delta)
        return [y[1], a if y[1] < cap else 0.0]

    def reach(_t: float, y: np.ndarray) -> float:
        return y[0] - 1500.0

    reach.terminal = True  # type: ignore[attr-defined]
    sol = solve_ivp(rhs, (0.0, 600.0), [0.0, 0.0], events=reach, max_step=0.01, rtol=1e-9)
    t_true = float(sol.t_events[0][0])
    assert res.t_ep_s is not None
    h = GRID.step_s / SUBSTEPS
    assert abs(res.t_ep_s - t_true) < 2.5 * h  # explicit in the speed: first order in h
    assert res.t_ep_s > 1500.0 / cap + 5.0  # the start from rest costs time


def test_it_brakes_at_once_into_a_slow_cell() -> None:
    v = speeds(25.0)
    v[:, 10:] = 5.0  # a queue from 1 000 m
    res = bounded_shadow(0.0, 25.0, 0.0, v, GRID, 25.0, 1500.0, DRIVER, FLAT)
    paper = shadow_from_speeds(0.0, 0.0, v, GRID, 25.0, 1500.0)
    # it reaches the queue as the paper's shadow does and crawls through it at 5 m/s
    assert res.t_ep_s == pytest.approx(paper.t_ep_s, abs=GRID.step_s / SUBSTEPS * 1.01)


def test_it_leaves_a_queue_later_than_the_papers_shadow() -> None:
    v = speeds(25.0)
    v[:, :10] = 3.0  # queued up to 1 000 m, free flow after it
    res = bounded_shadow(
        500.0,
        3.0,
        0.0,
        v,
        GRID,
        25.0,
        1900.0,
        DRIVER,
        Road(length_m=2000.0, sag_begin_m=900.0, sag_end_m=1000.0, grade_down=0.0, grade_up=0.03),
    )
    paper = shadow_from_speeds(500.0, 0.0, v, GRID, 25.0, 1900.0)
    assert res.t_ep_s is not None and paper.t_ep_s is not None
    # uphill from the queue's head: α(1 − (v/v_des)^4) − θ·0.03 < 1 m/s², 22 m/s to gain
    assert res.t_ep_s - paper.t_ep_s > 5.0


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.floats(0.5, 30.0), min_size=GRID.n_cells, max_size=GRID.n_cells),
    st.floats(0.0, 1000.0),
)
def test_never_ahead_of_the_papers_shadow(cells: list[float], p0: float) -> None:
    """Its speed never exceeds its cell's, so it never arrives before the paper's shadow (to
    the sub-step's resolution)."""
    v = speeds(np.array(cells))
    v0 = float(v[0, int(p0 // GRID.cell_m)])
    res = bounded_shadow(p0, v0, 0.0, v, GRID, 25.0, 1900.0, DRIVER, FLAT)
    paper = shadow_from_speeds(p0, 0.0, v, GRID, 25.0, 1900.0)
    if paper.t_ep_s is None:
        assert res.t_ep_s is None
        return
    assert res.t_ep_s is None or res.t_ep_s >= paper.t_ep_s - GRID.step_s / SUBSTEPS


def test_carrying_and_walking_on_is_one_walk() -> None:
    """Carried (position, speed) after 60 s, then a walk from there through the same field
    (rows shifted by 60 s) gives the same end time."""
    rng = np.random.default_rng(3)
    v = speeds(25.0)
    v[:, 8:12] = rng.uniform(2.0, 8.0, size=(K + 1, 4))
    road = dataclasses.replace(FLAT, grade_up=0.03)
    a = bounded_shadow(0.0, 25.0, 0.0, v, GRID, 25.0, 1900.0, DRIVER, road, carry_s=60.0)
    assert a.carried_m is not None and a.carried_v_mps is not None
    b = bounded_shadow(a.carried_m, a.carried_v_mps, 60.0, v[20:], GRID, 25.0, 1900.0, DRIVER,
                       road)  # fmt: skip
    assert a.t_ep_s is not None and b.t_ep_s == pytest.approx(a.t_ep_s, abs=1e-6)


def test_bad_input_is_refused() -> None:
    with pytest.raises(ValueError, match="speeds"):
        bounded_shadow(0.0, 0.0, 0.0, np.zeros((3, 2)), GRID, 25.0, 1900.0, DRIVER, FLAT)
    with pytest.raises(ValueError, match="p0_m, v0_mps"):
        bounded_shadow(-1.0, 0.0, 0.0, speeds(20.0), GRID, 25.0, 1900.0, DRIVER, FLAT)
    with pytest.raises(ValueError, match="carry_s"):
        bounded_shadow(0.0, 0.0, 0.0, speeds(20.0)[:3], GRID, 25.0, 1900.0, DRIVER, FLAT,
                       carry_s=60.0)  # fmt: skip
