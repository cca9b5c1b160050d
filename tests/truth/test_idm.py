"""Tests for jadsumo.truth.idm and jadsumo.truth.road: road geometry and the IDM+ truth model (paper eqs. 1-6).

Expected values are worked out by hand in the comments (defaults: α = 1.25, β = 2.09, δ = 4,
s0 = 3, T = 1.2, v_des = 27, θ = 9.81, λ = 2e-4; 27^4 = 531441, 2 sqrt(αβ) = 2 sqrt(2.6125)
= 3.2326459750489227).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jadsumo.scenario.errors import ScenarioError
from jadsumo.scenario.loading import load_scenario
from jadsumo.scenario.schema import Driver, Road
from jadsumo.truth.idm import (
    compensate_gradient,
    desired_accel,
    desired_gap,
    gradient_accel,
    idm_accel,
    idm_plus_accel,
    step_speeds,
)
from jadsumo.truth.road import elevation, grade

P = Driver()
P_IDM = replace(P, model="idm")
ROAD = Road()
TWO_SQRT_AB = 3.2326459750489227  # 2 * sqrt(1.25 * 2.09) = 2 * sqrt(2.6125)
INF = np.inf
NAN = np.nan


# --------------------------------------------------------------------------------------------
# Geometry (eq. 1)
# --------------------------------------------------------------------------------------------


def test_grade_values() -> None:
    # downhill up to p_sb, linear in the sag, uphill after p_se
    assert grade(0.0, ROAD) == -0.005
    assert grade(8600.0, ROAD) == -0.005
    # midpoint: -0.005 + (0.03 - (-0.005)) * 150/300 = -0.005 + 0.0175 = 0.0125
    assert float(grade(8750.0, ROAD)) == pytest.approx(0.0125, abs=1e-15)
    # a quarter into the sag: -0.005 + 0.035 * 75/300 = 0.00375
    assert float(grade(8675.0, ROAD)) == pytest.approx(0.00375, abs=1e-15)
    assert grade(8900.0, ROAD) == 0.03  # end values are exact
    assert grade(9500.0, ROAD) == 0.03


def test_grade_vectorised_matches_scalar() -> None:
    pos = np.array([-10.0, 0.0, 8600.0, 8700.0, 8750.0, 8899.0, 8900.0, 9500.0, 12000.0])
    g = grade(pos, ROAD)
    assert g.dtype == np.float64
    assert g.shape == pos.shape
    assert np.array_equal(g, [float(grade(float(x), ROAD)) for x in pos])
    assert grade(1.0, ROAD).shape == ()  # scalar in -> 0-d float64 array out


def test_elevation_values() -> None:
    k = 0.035 / 300.0  # (G_u - G_d)/(p_se - p_sb) [1/m]
    assert elevation(0.0, ROAD) == 0.0
    # -0.005 * 8600 = -43
    assert float(elevation(8600.0, ROAD)) == pytest.approx(-43.0, abs=1e-12)
    # -0.005 * 8750 + k/2 * 150^2 = -43.75 + 1.3125 = -42.4375
    assert float(elevation(8750.0, ROAD)) == pytest.approx(-43.75 + 0.5 * k * 150.0**2, abs=1e-12)
    assert float(elevation(8750.0, ROAD)) == pytest.approx(-42.4375, abs=1e-12)
    # -0.005 * 8900 + k/2 * 300^2 = -44.5 + 5.25 = -39.25
    assert float(elevation(8900.0, ROAD)) == pytest.approx(-39.25, abs=1e-12)
    # -0.005 * 10000 + 0.035 * 300/2 + 0.035 * (10000 - 8900) = -50 + 5.25 + 38.5 = -6.25
    assert float(elevation(10000.0, ROAD)) == pytest.approx(-6.25, abs=1e-12)


def test_elevation_continuous_at_kinks() -> None:
    for p_kink in (ROAD.sag_begin_m, ROAD.sag_end_m):
        z = elevation(np.array([p_kink - 1e-7, p_kink, p_kink + 1e-7]), ROAD)
        # |dz| <= max|G| * 1e-7 = 3e-9 on either side of the node
        assert np.all(np.abs(np.diff(z)) < 4e-9)


def test_elevation_derivative_is_grade() -> None:
    h = 1e-3
    pos = np.linspace(1.0, 9999.0, 20001)
    # central differences are exact for a piecewise quadratic away from the nodes
    away = (np.abs(pos - ROAD.sag_begin_m) > 2 * h) & (np.abs(pos - ROAD.sag_end_m) > 2 * h)
    pos = pos[away]
    assert np.count_nonzero((pos > 8600.0) & (pos < 8900.0)) > 500  # the sag is sampled
    dz = (elevation(pos + h, ROAD) - elevation(pos - h, ROAD)) / (2 * h)
    assert np.max(np.abs(dz - grade(pos, ROAD))) < 1e-9


def test_road_validation() -> None:
    # the truth model takes the scenario's [road], validated once with the scenario
    with pytest.raises(ScenarioError):
        load_scenario("default", ["road.sag_begin_m=8900.0", "road.sag_end_m=8600.0"])
    with pytest.raises(ScenarioError):
        load_scenario("default", ["road.sag_end_m=12000.0"])


# --------------------------------------------------------------------------------------------
# Desired acceleration (eqs. 3-4)
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("accel", [idm_plus_accel, idm_accel])
def test_free_road_acceleration(accel: Callable[..., np.ndarray]) -> None:
    f = accel  # gap = inf: interaction term vanishes in both models
    assert f(0.0, INF, NAN, P) == 1.25  # alpha * (1 - 0)
    assert f(27.0, INF, NAN, P) == 0.0  # alpha * (1 - 1)
    # 1.25 * (1 - (20/27)^4) = 1.25 * (1 - 160000/531441) = 1.25 * 371441/531441
    #                        = 1857205/2125764 = 0.8736647153682...
    assert float(f(20.0, INF, NAN, P)) == pytest.approx(1857205 / 2125764, rel=1e-14)
    assert float(f(20.0, INF, NAN, P)) == pytest.approx(0.8736647153682159, rel=1e-14)
    # dv is irrelevant with no leader
    assert f(20.0, INF, 5.0, P) == f(20.0, INF, NAN, P)


@pytest.mark.parametrize(
    ("v", "idm_expected"),
    [
        (10.0, -0.023520955289486504),  # -1.25 * 10^4/27^4 = -12500/531441
        (20.0, -0.37633528463178406),  # -1.25 * 20^4/27^4 = -200000/531441
    ],
)
def test_equilibrium(v: float, idm_expected: float) -> None:
    gap = P.s0_m + v * P.T_s  # congested equilibrium s = s0 + vT (15 m, 27 m), dv = 0
    # IDM+: min{1 - (v/27)^4 > 0, 1 - (s*/s)^2 = 0} = 0 exactly
    assert idm_plus_accel(v, gap, 0.0, P) == 0.0
    # IDM: alpha * (1 - (v/27)^4 - 1) = -alpha (v/27)^4
    assert float(idm_accel(v, gap, 0.0, P)) == pytest.approx(idm_expected, rel=1e-13)
    assert float(idm_accel(v, gap, 0.0, P)) == pytest.approx(-1.25 * (v / 27.0) ** 4, rel=1e-13)


def test_min_form_free_term_binds() -> None:
    # v = 25, s = 200, dv = 0: s* = 3 + 25*1.2 = 33, (33/200)^2 = 0.027225
    # free = 1 - 25^4/27^4 = 1 - 390625/531441 = 140816/531441 = 0.2649701472
    # IDM+ = 1.25 * min(0.2649701472, 0.972775) = 0.3312126840
    # IDM  = 1.25 * (0.2649701472 - 0.027225) = 1.25 * 0.2377451472 = 0.2971814340
    assert float(idm_plus_accel(25.0, 200.0, 0.0, P)) == pytest.approx(0.3312126840, abs=1e-10)
    assert float(idm_plus_accel(25.0, 200.0, 0.0, P)) == pytest.approx(
        1.25 * 140816 / 531441, rel=1e-14
    )
    assert float(idm_accel(25.0, 200.0, 0.0, P)) == pytest.approx(0.2971814340, abs=1e-10)
    assert float(idm_accel(25.0, 200.0, 0.0, P)) == pytest.approx(
        1.25 * (140816 / 531441 - 0.027225), rel=1e-14
    )


def test_min_form_interaction_term_binds() -> None:
    # v = 10, s = 10, dv = +2 (closing): s* = 3 + 12 + 10*2/3.2326459750 = 21.1868822489
    # (s*/s)^2 = 2.11868822489^2 = 4.4888397943; free = 1 - 10^4/27^4 = 0.9811832358
    # IDM+ = 1.25 * min(0.9811832358, 1 - 4.4888397943) = 1.25 * -3.4888397943 = -4.3610497429
    # IDM  = 1.25 * (0.9811832358 - 4.4888397943) = 1.25 * -3.5076565585 = -4.3845706981
    s_star = 3.0 + 12.0 + 20.0 / TWO_SQRT_AB
    assert s_star == pytest.approx(21.1868822489, abs=1e-10)
    assert float(desired_gap(10.0, 2.0, P)) == pytest.approx(s_star, rel=1e-14)
    assert float(idm_plus_accel(10.0, 10.0, 2.0, P)) == pytest.approx(-4.3610497429, abs=1e-10)
    assert float(idm_accel(10.0, 10.0, 2.0, P)) == pytest.approx(-4.3845706981, abs=1e-10)
    # IDM+ is never below IDM (min of two terms <= 1 vs their sum minus 1)
    assert idm_plus_accel(10.0, 10.0, 2.0, P) > idm_accel(10.0, 10.0, 2.0, P)


def test_desired_gap_values_and_clamp() -> None:
    # v = 20, dv = +2: 3 + 20*1.2 + 20*2/3.2326459750 = 3 + 24 + 12.3737644978 = 39.3737644978
    assert float(desired_gap(20.0, 2.0, P)) == pytest.approx(39.3737644978, abs=1e-10)
    # v = 20, dv = 0: 3 + 24 = 27
    assert float(desired_gap(20.0, 0.0, P)) == pytest.approx(27.0, abs=1e-12)
    # closing fast negative (leader 30 m/s faster): 24 + 20*(-30)/3.2326 = 24 - 185.6 < 0 -> s0
    assert desired_gap(20.0, -30.0, P) == 3.0
    # standstill: 3 + max(0, 0) = s0
    assert desired_gap(0.0, -5.0, P) == 3.0
    # no leader (dv = nan): dynamic part dropped
    assert desired_gap(20.0, NAN, P) == 3.0
    # vectorised
    s = desired_gap(np.array([20.0, 20.0, 0.0]), np.array([0.0, -30.0, 1.0]), P)
    assert s.shape == (3,)
    assert s[1] == 3.0
    assert s[2] == 3.0


def test_desired_accel_dispatch() -> None:
    args = (np.array([10.0, 25.0]), np.array([10.0, 200.0]), np.array([2.0, 0.0]))
    assert np.array_equal(desired_accel(*args, P), idm_plus_accel(*args, P))
    assert np.array_equal(desired_accel(*args, P_IDM), idm_accel(*args, P_IDM))
    # the explicit functions ignore p.model
    assert np.array_equal(idm_plus_accel(*args, P_IDM), idm_plus_accel(*args, P))
    assert np.array_equal(idm_accel(*args, P), idm_accel(*args, P_IDM))


def test_zero_gap_gives_minus_inf_without_warnings() -> None:
    with np.errstate(all="raise"):
        assert idm_plus_accel(20.0, 0.0, 0.0, P) == -np.inf
        assert idm_accel(0.0, 0.0, 0.0, P) == -np.inf
        v_next, _, accel, n_clipped = step_speeds(
            np.array([20.0, 20.0]), np.array([INF, 0.0]), np.array([NAN, 0.0]), 0.0, 0.0, P, 0.1
        )
    assert v_next[1] == 0.0
    assert accel[1] == pytest.approx(-200.0)  # (0 - 20)/0.1
    assert n_clipped == 0  # the Euler step already gave 0


def test_driver_validation() -> None:
    # the truth model takes the scenario's [driver], validated once with the scenario
    with pytest.raises(ScenarioError):
        load_scenario("default", ["driver.alpha_mps2=0.0"])
    with pytest.raises(ScenarioError):
        load_scenario("default", ["driver.model='krauss'"])


# --------------------------------------------------------------------------------------------
# Gradient term (eqs. 5-6)
# --------------------------------------------------------------------------------------------


def test_gradient_accel_uphill() -> None:
    # -9.81 * (0.03 - (-0.005)) = -9.81 * 0.035 = -0.34335
    assert float(gradient_accel(0.03, -0.005, 9.81)) == pytest.approx(-0.34335, abs=1e-14)
    assert gradient_accel(0.03, 0.03, 9.81) == 0.0


def test_compensation_rate_and_saturation() -> None:
    lam, dt = 2e-4, 0.1  # lambda*dt = 2e-5 per step
    gc = np.asarray(-0.005)
    history = []
    for _ in range(2500):
        gc = compensate_gradient(0.03, gc, lam, dt)
        history.append(float(gc))
    h = np.array(history)
    # after 100 s = 1000 steps: -0.005 + 1000 * 2e-5 = -0.005 + 0.02 = 0.015
    assert h[999] == pytest.approx(0.015, abs=1e-14)
    # 0.035 / 2e-4 = 175 s = 1750 steps to close the deficit; summing 2e-5 1750 times leaves
    # gc ~1e-15 short of 0.03, so the exact value 0.03 is set at step 1750 or 1751
    assert h[1749] == pytest.approx(0.03, abs=1e-13)
    first_exact = int(np.argmax(h == 0.03)) + 1  # 1-based step count
    assert first_exact in (1750, 1751)
    assert np.all(h[first_exact - 1 :] == 0.03)  # ... then stays there
    assert np.all(np.diff(h) >= 0.0)
    assert np.all(np.diff(h[: first_exact - 1]) == pytest.approx(2e-5, abs=1e-15))
    assert np.all(h <= 0.03)


def test_compensation_decrease_is_immediate() -> None:
    # gradient drops below gc: gc = G at once
    assert compensate_gradient(0.01, 0.03, 2e-4, 0.1) == 0.01
    assert compensate_gradient(-0.005, 0.03, 2e-4, 0.1) == -0.005
    # increase smaller than lambda*dt: fully compensated in one step
    assert compensate_gradient(0.01, 0.00999, 2e-4, 0.1) == 0.01
    # vectorised mix of the two branches
    gc = compensate_gradient(np.array([0.03, 0.01]), np.array([0.0, 0.03]), 2e-4, 0.1)
    assert gc[0] == pytest.approx(2e-5, abs=1e-18)
    assert gc[1] == 0.01


@settings(derandomize=True, max_examples=200)
@given(
    g=st.floats(-0.1, 0.1),
    gc_prev=st.floats(-0.1, 0.1),
    lam=st.floats(0.0, 1e-2),
    dt=st.floats(1e-3, 1.0),
)
def test_compensation_is_eq6_and_a_g_nonpositive(
    g: float, gc_prev: float, lam: float, dt: float
) -> None:
    gc = compensate_gradient(g, gc_prev, lam, dt)
    inc = gc_prev + lam * dt
    assert gc == (inc if g > inc else g)  # eq. 6, both branches literally
    assert gc <= g
    assert gradient_accel(g, gc, 9.81) <= 0.0


# --------------------------------------------------------------------------------------------
# step_speeds
# --------------------------------------------------------------------------------------------


def test_step_speeds_euler_free_road() -> None:
    # leader on the downhill, gc = G: a = 0.8736647153682159 (free-road value at 20 m/s)
    v_next, gc, accel, n_clipped = step_speeds(20.0, INF, NAN, -0.005, -0.005, P, 0.1)
    assert float(v_next) == pytest.approx(20.0 + 0.1 * 0.8736647153682159, rel=1e-14)
    assert float(accel) == pytest.approx(0.8736647153682159, rel=1e-12)
    assert gc == -0.005  # min(-0.005, -0.005 + 2e-5)
    assert n_clipped == 0
    assert v_next.dtype == np.float64
    assert v_next.shape == ()


def test_step_speeds_uphill_step() -> None:
    # first step on +3 % with gc(t-dt) = -0.5 %: gc = -0.005 + 2e-5 = -0.00498
    # a_G = -9.81 * (0.03 + 0.00498) = -0.3431538; a = 0.8736647153682 - 0.3431538 = 0.5305109154
    v_next, gc, accel, _ = step_speeds(20.0, INF, NAN, 0.03, -0.005, P, 0.1)
    assert float(gc) == pytest.approx(-0.00498, abs=1e-16)
    assert float(accel) == pytest.approx(0.5305109153682, abs=1e-11)
    assert float(v_next) == pytest.approx(20.05305109153682, abs=1e-12)


def test_step_speeds_nonnegative() -> None:
    # v = 5 at 1 m behind a stopped leader: s* = 3 + 6 + 25/3.2326 = 16.7336, (s*/1)^2 = 280.0
    # a = 1.25 * (1 - 280.0) = -348.8; v + a dt = 5 - 34.9 < 0 -> v_next = 0
    v_next, _, accel, n_clipped = step_speeds(
        np.array([0.0, 5.0]), np.array([INF, 1.0]), np.array([NAN, 0.0]), 0.0, 0.0, P, 0.1
    )
    assert float(desired_accel(5.0, 1.0, 5.0, P)) == pytest.approx(
        1.25 * (1 - (9.0 + 25.0 / TWO_SQRT_AB) ** 2), rel=1e-13
    )
    assert v_next[1] == 0.0
    assert accel[1] == pytest.approx(-50.0)  # (0 - 5)/0.1
    assert n_clipped == 0  # gap/dt = 10 m/s does not bind: the max(0, .) did it
    assert v_next[0] == pytest.approx(0.1 * 1.25)  # standing leader accelerates at alpha


def test_step_speeds_safety_clip() -> None:
    # vehicle 1: v = 27 at 2 m behind a leader at 35 m/s (dv = -8):
    #   27*1.2 - 27*8/3.2326 = 32.4 - 66.8 < 0 -> s* = s0 = 3; (3/2)^2 = 2.25
    #   IDM+ = 1.25 * min(1 - 1, 1 - 2.25) = -1.5625; v + a dt = 27 - 0.15625 = 26.84375
    #   gap/dt = 2/0.1 = 20 < 26.84375 -> clipped to 20
    # vehicle 2: v = 20 at 200 m behind 27 m/s: s* = 3, (3/200)^2 = 0.000225, free term binds
    #   a = 0.8736647153682 -> not clipped
    # leader: v = 35 > v_des: a = 1.25 * (1 - 35^4/27^4) = 1.25 * (1 - 1500625/531441)
    #   = -2.2796... -> 35 - 0.22796 = 34.772
    v = np.array([35.0, 27.0, 20.0])
    gap = np.array([INF, 2.0, 200.0])
    v_leader = np.array([NAN, 35.0, 27.0])
    assert float(desired_accel(27.0, 2.0, -8.0, P)) == pytest.approx(-1.5625, abs=1e-14)
    v_next, _, accel, n_clipped = step_speeds(v, gap, v_leader, 0.0, 0.0, P, 0.1)
    assert n_clipped == 1
    assert v_next[1] == 2.0 / 0.1
    assert v_next[1] == 20.0
    assert accel[1] == pytest.approx(-70.0)  # (20 - 27)/0.1
    assert v_next[2] == pytest.approx(20.0 + 0.1 * 0.8736647153682159, rel=1e-14)
    assert v_next[0] == pytest.approx(35.0 + 0.1 * 1.25 * (1 - 1500625 / 531441), rel=1e-14)
    # with dt = 1 s even a 20 m/s follower at the IDM gap 10 m is clipped:
    # s* = 27, a = 1.25 * (1 - 2.7^2) = -7.8625, 20 - 7.8625 = 12.1375 > 10/1
    v_next, _, _, n_clipped = step_speeds(20.0, 10.0, 20.0, 0.0, 0.0, P, 1.0)
    assert n_clipped == 1
    assert v_next == 10.0
    # a negative gap (already overlapping) gives a full stop
    v_next, _, _, _ = step_speeds(20.0, -1.0, 20.0, 0.0, 0.0, P, 0.1)
    assert v_next == 0.0


@pytest.mark.parametrize("params", [P, P_IDM, replace(P, delta=3.5)])
def test_step_speeds_matches_public_functions(params: Driver) -> None:
    rng = np.random.default_rng(7)
    n, dt = 300, 0.1
    v = rng.uniform(0.0, 27.0, n)
    gap = rng.uniform(0.5, 200.0, n)
    v_leader = rng.uniform(0.0, 27.0, n)
    gap[0], v_leader[0] = INF, NAN
    # five states where the clip binds (see test_step_speeds_safety_clip)
    v[1:6], gap[1:6], v_leader[1:6] = 27.0, 2.0, 35.0
    g = grade(rng.uniform(8000.0, 9500.0, n), ROAD)
    gc_prev = g - rng.uniform(-0.01, 0.04, n)
    v_next, gc, accel, n_clipped = step_speeds(v, gap, v_leader, g, gc_prev, params, dt)

    gc_ref = compensate_gradient(g, gc_prev, params.lambda_per_s, dt)
    a_ref = desired_accel(v, gap, v - v_leader, params) + gradient_accel(
        g, gc_ref, params.theta_mps2
    )
    v_free = np.maximum(0.0, v + a_ref * dt)
    v_ref = np.minimum(v_free, np.maximum(0.0, gap / dt))
    assert np.array_equal(gc, gc_ref)
    np.testing.assert_allclose(v_next, v_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(accel, (v_ref - v) / dt, rtol=0, atol=1e-10)
    assert n_clipped == np.count_nonzero(v_ref < v_free - 1e-12)
    assert n_clipped >= 5


def test_step_speeds_leaves_inputs_untouched() -> None:
    v = np.array([20.0, 15.0, 10.0])
    gap = np.array([INF, 5.0, 50.0])
    v_leader = np.array([NAN, 20.0, 15.0])
    g = np.array([0.03, 0.01, -0.005])
    gc_prev = np.array([0.0, 0.0, 0.0])
    copies = [x.copy() for x in (v, gap, v_leader, g, gc_prev)]
    step_speeds(v, gap, v_leader, g, gc_prev, P, 0.1)
    for x, c in zip((v, gap, v_leader, g, gc_prev), copies, strict=True):
        np.testing.assert_array_equal(x, c)


def test_step_speeds_rejects_bad_dt() -> None:
    with pytest.raises(ValueError):
        step_speeds(20.0, INF, NAN, 0.0, 0.0, P, 0.0)


@settings(derandomize=True, max_examples=300)
@given(
    v=st.floats(0.0, 35.0),
    gap=st.floats(0.0, 200.0),
    v_leader=st.floats(0.0, 35.0),
    v_leader_next=st.floats(0.0, 35.0),
    g=st.floats(-0.05, 0.05),
    gc_prev=st.floats(-0.05, 0.05),
    dt=st.sampled_from([0.01, 0.1, 0.5, 1.0]),
)
def test_one_step_never_overlaps(
    v: float, gap: float, v_leader: float, v_leader_next: float, g: float, gc_prev: float, dt: float
) -> None:
    # any state, any (even instantaneous) leader speed change: the gap after the move is >= 0
    v_next, _, accel, n_clipped = step_speeds(v, gap, v_leader, g, gc_prev, P, dt)
    v_euler = max(
        0.0,
        v
        + dt * float(desired_accel(v, gap, v - v_leader, P))
        - dt * 9.81 * (g - min(g, gc_prev + 2e-4 * dt)),
    )
    assert 0.0 <= v_next <= max(0.0, gap / dt)
    assert gap + v_leader_next * dt - v_next * dt >= -1e-12
    assert accel == pytest.approx((v_next - v) / dt)
    if n_clipped:
        assert v_next == gap / dt  # the clip binds exactly at gap/dt
        assert v_euler > gap / dt - 1e-12
    else:
        assert v_next == pytest.approx(v_euler, abs=1e-12)


# --------------------------------------------------------------------------------------------
# Platoon simulations
# --------------------------------------------------------------------------------------------


def _gaps(pos: np.ndarray, length: float) -> np.ndarray:
    return pos[:-1] - length - pos[1:]


@settings(derandomize=True, max_examples=100, deadline=None)
@given(data=st.data())
def test_platoon_gaps_never_negative(data: st.DataObject) -> None:
    n = data.draw(st.integers(5, 30), label="n")
    dt = data.draw(st.sampled_from([0.01, 0.1]), label="dt")
    v = np.array(data.draw(st.lists(st.floats(0.0, 27.0), min_size=n, max_size=n), label="v"))
    # gaps in 0.5-200 m, half of them drawn from the short end
    gap_st = st.floats(0.5, 5.0) | st.floats(0.5, 200.0)
    gaps0 = data.draw(st.lists(gap_st, min_size=n - 1, max_size=n - 1), label="gaps")
    lead_pos = data.draw(st.floats(0.0, 9500.0), label="lead_pos")
    # leader profile: segments of constant acceleration [m/s^2], each optionally starting with
    # an instantaneous speed jump (an impossible "teleport" brake/boost that stresses the clip:
    # with physical leader decelerations IDM+ alone never collides at these time steps)
    segments = data.draw(
        st.lists(
            st.tuples(
                st.integers(1, 300),
                st.floats(-9.0, 2.0),
                st.none() | st.floats(0.0, 35.0),
            ),
            min_size=1,
            max_size=6,
        ),
        label="segments",
    )
    a_lead = np.zeros(300)
    jump = np.full(300, NAN)
    k0 = 0
    for steps, acc, v_jump in segments:
        if k0 >= 300:
            break
        a_lead[k0 : k0 + steps] = acc
        if v_jump is not None:
            jump[k0] = v_jump
        k0 += steps

    length = P.length_m
    pos = lead_pos - np.concatenate([[0.0], np.cumsum(np.asarray(gaps0) + length)])
    gc = grade(pos, ROAD)
    gap = np.empty(n)
    v_leader = np.empty(n)
    gap[0], v_leader[0] = INF, NAN
    for k in range(300):
        gap[1:] = _gaps(pos, length)
        v_leader[1:] = v[:-1]
        v_next, gc, _, _ = step_speeds(v, gap, v_leader, grade(pos, ROAD), gc, P, dt)
        # the leader's speed is imposed
        v_next[0] = max(0.0, v[0] + a_lead[k] * dt) if np.isnan(jump[k]) else jump[k]
        assert np.all(v_next >= 0.0)
        v = v_next
        pos = pos + v * dt
        # the clip guarantees gap >= 0 up to rounding of positions ~1e4 m (ulp ~2e-12)
        assert _gaps(pos, length).min() >= -1e-9, f"step {k}"


def test_platoon_through_sag() -> None:
    n, dt = 50, 0.1
    gap0 = P.s0_m + P.v_des_mps * P.T_s  # 35.4 m: equilibrium at v_des (a = 0 exactly)
    pos = 8000.0 - np.arange(n) * (gap0 + P.length_m)  # leader at 8000 m, tail at 6069.4 m
    v = np.full(n, P.v_des_mps)
    gc = grade(pos, ROAD)  # G_c(0) = G(p(0)) (paper)
    gap = np.empty(n)
    v_leader = np.empty(n)
    gap[0], v_leader[0] = INF, NAN
    v_min = v.copy()
    checked = 0
    for k in range(1200):  # 120 s; the leader ends past the exit (grade extrapolated +3 %)
        gap[1:] = _gaps(pos, P.length_m)
        v_leader[1:] = v[:-1]
        v, gc, _, n_clipped = step_speeds(v, gap, v_leader, grade(pos, ROAD), gc, P, dt)
        assert n_clipped == 0
        pos = pos + v * dt
        assert _gaps(pos, P.length_m).min() > 10.0  # no collision, not even close (min ~19.5 m)
        v_min = np.minimum(v_min, v)
        if k % 100 == 99 and k >= 399:  # t = 40, 50, ..., 120 s
            uphill = (pos > ROAD.sag_end_m) & (gc < grade(pos, ROAD))
            assert np.count_nonzero(uphill) >= 5
            assert v[uphill].mean() < P.v_des_mps - 1.0
            checked += 1
    assert checked == 9
    assert np.all(pos[-1] > ROAD.sag_end_m)  # everybody went through the sag
    assert np.all(v_min < P.v_des_mps - 1.0)  # every vehicle slowed on the uphill
    # the slow-down amplifies upstream (sag bottleneck wave): tail slows much more than head
    assert v_min[-1] < v_min[0] - 5.0
