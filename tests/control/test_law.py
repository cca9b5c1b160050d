"""JAD: shadow trajectory and t_ep (paper eqs. 13-16) and the control law (eqs. 17-21) on
hand-computed cases."""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jadsumo.analysis.outcome import OUTCOME_TOLERANCE_S, classify_outcome, held_up_time
from jadsumo.control.controller import JADController
from jadsumo.control.forecast import equilibrium_speed, persistence, predict_states
from jadsumo.control.law import abv_acceleration, jad_acceleration, slow_in_speed
from jadsumo.control.shadow import advance_shadow, shadow_from_speeds, shadow_trajectory
from jadsumo.estimation.ctm import CTMGrid, ctm_step, wave_speed
from jadsumo.estimation.periodic import PeriodicEstimation
from jadsumo.scenario.errors import ScenarioError
from jadsumo.scenario.model_sections import JAD
from jadsumo.scenario.schema import Driver, Scenario
from jadsumo.units import VEH_KM

# Paper set-up: 10 km, Δp_s = 100 m, Δt_s = 3 s, sag cells from 8600 m; θ = [27, 23, 18 veh/km].
PAPER_GRID = CTMGrid.from_scenario(Scenario())
PAPER_THETA = np.array(PAPER_GRID.theta_ini)
PAPER_RHO_JAM = PAPER_GRID.rho_jam_vpm

# Round-number FD for hand computations: v_fr = 20 m/s, ρ_cr,nor = 0.025, ρ_cr,sag = 0.015,
# ρ_jam = 0.15 veh/m ⇒ w_nor = 0.5/0.125 = 4 m/s, w_sag = 0.3/0.135 = 20/9 m/s.
THETA = np.array([20.0, 0.025, 0.015])
RHO_JAM = 0.15
# ten 100-m cells, no sag cells
GRID = CTMGrid(100.0, n_cells=10, step_s=3.0, sag_from_cell=10, rho_jam_vpm=RHO_JAM,
               theta_ini=(20.0, 0.025, 0.015))  # fmt: skip
FREE = 0.01  # ρ < ρ_cr ⇒ v_e = 20 m/s
JAM = 0.075  # v_e = 4·(0.15 − 0.075)/0.075 = 4 m/s

PARAMS = JAD()  # paper values
V_DES = Driver().v_des_mps  # 27 m/s


# ---------------------------------------------------------------------------------------------
# Equilibrium speed
# ---------------------------------------------------------------------------------------------


def test_equilibrium_speed_branches() -> None:
    grid = dataclasses.replace(GRID, n_cells=4, sag_from_cell=2)  # cells 2, 3 are sag
    rho = np.array(
        [
            [0.01, 0.1, 0.02, 0.075],
            [0.0, 0.15, 0.2, -0.01],
            [0.025, 0.025, 0.015, 0.015],  # at capacity: both branches give v_fr
        ]
    )
    v = equilibrium_speed(rho, THETA, grid)
    # Row 0: free 20; normal congested 4·0.05/0.1 = 2; sag: 0.02 > ρ_cr,sag = 0.015 so congested
    # (20/9)·0.13/0.02 = 130/9 = 14.444… (a normal cell would be free at 0.02); (20/9)·0.075/0.075.
    np.testing.assert_allclose(v[0], [20.0, 2.0, 130.0 / 9.0, 20.0 / 9.0], rtol=1e-12)
    # Row 1: ρ = 0 → v_fr (limit); ρ_jam and above → 0; negative (an estimator artefact) → v_fr.
    np.testing.assert_array_equal(v[1], [20.0, 0.0, 0.0, 20.0])
    np.testing.assert_allclose(v[2], 20.0, rtol=1e-12)
    # 1-D input, paper FD: 10 veh/km free → 27; 60 veh/km normal: w = 0.621/0.1199 = 5.17932 m/s,
    # v = w·(0.1429 − 0.06)/0.06 = 7.15609 m/s; equal to wave_speed from ctm.
    rho1 = np.full(PAPER_GRID.n_cells, 10 * VEH_KM)
    rho1[10] = 60 * VEH_KM
    v1 = equilibrium_speed(rho1, PAPER_THETA, PAPER_GRID)
    assert v1.shape == (100,)
    assert v1[0] == 27.0
    assert v1[10] == pytest.approx(7.156088407, rel=1e-9)
    w = float(wave_speed(27.0, 23.0 * VEH_KM, PAPER_RHO_JAM))
    assert v1[10] == pytest.approx(w * (PAPER_RHO_JAM - 0.06) / 0.06, rel=1e-12)
    with pytest.raises(ValueError, match="n_cells = 4"):
        equilibrium_speed(np.zeros(3), THETA, grid)
    # a subnormal density (an estimate's near-empty cell): free flow, without an overflow warning
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        np.testing.assert_array_equal(equilibrium_speed(np.full(4, 5e-324), THETA, grid), 20.0)


# ---------------------------------------------------------------------------------------------
# State prediction
# ---------------------------------------------------------------------------------------------


def test_predict_states_equals_repeated_ctm_step() -> None:
    rng = np.random.default_rng(3)
    rho0 = rng.uniform(0.0, 60 * VEH_KM, PAPER_GRID.n_cells)
    states = predict_states(rho0, PAPER_THETA, PAPER_GRID, 0.5, 20)
    assert states.shape == (21, 100)
    np.testing.assert_array_equal(states[0], rho0)
    rho = rho0.copy()
    for k in range(20):
        rho = ctm_step(rho, PAPER_THETA, PAPER_GRID, 0.5)
        np.testing.assert_array_equal(states[k + 1], rho)
    # A number and persistence() are the same forecast; a custom forecast is used step by step.
    same = predict_states(rho0, PAPER_THETA, PAPER_GRID, persistence(0.5), 20)
    np.testing.assert_array_equal(same, states)

    def ramp(k: int) -> float:
        return 0.6 if k < 5 else 0.1

    custom = predict_states(rho0, PAPER_THETA, PAPER_GRID, ramp, 8)
    rho = rho0.copy()
    for k in range(8):
        rho = ctm_step(rho, PAPER_THETA, PAPER_GRID, ramp(k))
    np.testing.assert_array_equal(custom[-1], rho)
    assert predict_states(rho0, PAPER_THETA, PAPER_GRID, 0.5, 0).shape == (1, 100)


def test_predict_states_closed_form_and_errors() -> None:
    # Empty road, persistent inflow 0.3 veh/s (1080 veh/h) below capacity: after 1200 s every cell
    # holds ρ = q/v_fr = 0.3/27 = 0.0111 veh/m.
    states = predict_states(np.zeros(100), PAPER_THETA, PAPER_GRID, 0.3, 400)
    np.testing.assert_allclose(states[-1], 0.3 / 27.0, rtol=1e-9)
    with pytest.raises(ValueError, match="inflow_vps"):
        persistence(-0.1)
    with pytest.raises(ValueError, match=r"rho0: shape \(3,\)"):
        predict_states(np.zeros(3), PAPER_THETA, PAPER_GRID, 0.3, 1)
    with pytest.raises(ValueError, match="n_steps"):
        predict_states(np.zeros(100), PAPER_THETA, PAPER_GRID, 0.3, -1)


# ---------------------------------------------------------------------------------------------
# Shadow trajectory (eqs. 13-16)
# ---------------------------------------------------------------------------------------------


def test_free_flow_shadow_is_a_straight_line() -> None:
    # All cells free (0.005 veh/m < ρ_cr; inflow 27·0.005 keeps them there): v_e = 27 m/s
    # everywhere, past the exit too, so p(t) = p0 + 27·(t − t0).
    rho0 = np.full(100, 0.005)
    states = predict_states(rho0, PAPER_THETA, PAPER_GRID, 27 * 0.005, 400)
    p0, t0 = 1234.0, 2400.0
    res = shadow_trajectory(p0, t0, states, PAPER_GRID, PAPER_THETA, 9200.0, 60.0)
    k = np.arange(401)
    np.testing.assert_allclose(res.times_s, t0 + 3.0 * k, rtol=1e-15)
    np.testing.assert_allclose(res.positions_m, p0 + 27.0 * 3.0 * k, rtol=1e-12)
    assert res.positions_m[-1] == pytest.approx(1234.0 + 27 * 1200, rel=1e-12)  # 33634 m
    # t_ep = t0 + (9200 − 1234)/27 = 2400 + 295.037037… s.
    assert res.t_ep_s == pytest.approx(2400.0 + 7966.0 / 27.0, rel=1e-12)
    # Carried 60 s: 1234 + 27·60 = 2854 m, the same as advance_shadow.
    assert res.carried_m == pytest.approx(2854.0, rel=1e-12)
    adv = advance_shadow(p0, states, PAPER_GRID, PAPER_THETA, 60.0)
    assert adv == res.carried_m
    assert not res.positions_m.flags.writeable


def _speeds(cells: dict[int, float], rows: int, n: int = 10, base: float = 20.0) -> np.ndarray:
    v = np.full((rows, n), base)
    for i, s in cells.items():
        v[:, i] = s
    return v


def test_boundary_crossing_splits_the_step() -> None:
    # Cell 4 at 10 m/s, cell 5 at 5 m/s, boundary at 500 m; start 20 m before it, Δt_s = 3 s:
    # p_temp = 480 + 30 = 510 > 500 ⇒ Δt' = 20/10 = 2 s (eq. 15) ⇒ p = 500 + 5·(3 − 2) = 505.
    v = _speeds({4: 10.0, 5: 5.0}, rows=3)
    res = shadow_from_speeds(480.0, 0.0, v, GRID, 20.0, 9e9)
    assert res.positions_m[1] == 505.0
    assert res.positions_m[2] == 520.0  # 505 + 5·3
    # Landing exactly on the boundary (470 + 30 = 500, not > 500, eq. 14 second case) puts the
    # shadow in cell 5 for the next step: 500 + 5·3 = 515.
    res2 = shadow_from_speeds(470.0, 0.0, v, GRID, 20.0, 9e9)
    np.testing.assert_array_equal(res2.positions_m, [470.0, 500.0, 515.0])


def test_several_crossings_in_one_step() -> None:
    # 50-m cells, Δt_s = 10 s, cells 0..3 at 10, 25, 50, 5 m/s (CFL far from tight). From 0:
    # cell 0 takes 50/10 = 5 s, cell 1 50/25 = 2 s, cell 2 50/50 = 1 s, then 10 − 8 = 2 s in
    # cell 3 at 5 m/s ⇒ 150 + 10 = 160 m. Step 2: 40 m to 200 m at 5 m/s = 8 s, then 2 s at
    # 20 m/s ⇒ 240 m. p_ep = 125 m is passed in cell 2: t = 5 + 2 + 25/50 = 7.5 s.
    grid = dataclasses.replace(GRID, cell_m=50.0, step_s=10.0)
    v = _speeds({0: 10.0, 1: 25.0, 2: 50.0, 3: 5.0}, rows=3)
    res = shadow_from_speeds(0.0, 0.0, v, grid, 20.0, 125.0, carry_s=15.0)
    np.testing.assert_array_equal(res.positions_m, [0.0, 160.0, 240.0])
    assert res.t_ep_s == 7.5
    assert res.carried_m == 185.0  # 160 + 5·5


def _jam_states(rows: int) -> np.ndarray:
    states = np.full((rows, 10), FREE)
    states[:, 5:8] = JAM  # cells 5-7 (500-800 m) congested at v_e = 4 m/s
    return states


def test_shadow_slows_in_a_jam() -> None:
    # Free 0-500 m at 20 m/s (25 s), jam 500-800 m at 4 m/s (75 s), free again: p_ep = 900 m is
    # reached 100 s + 100/20 = 105 s after t0 = 100 s ⇒ t_ep = 205 s.
    res = shadow_trajectory(0.0, 100.0, _jam_states(41), GRID, THETA, 900.0)
    assert res.t_ep_s == pytest.approx(205.0, rel=1e-12)
    p = res.positions_m
    assert p[8] == pytest.approx(480.0, rel=1e-12)  # 24 s · 20
    # Step 8→9: p_temp = 480 + 60 = 540 > 500 ⇒ Δt' = 1 s ⇒ 500 + 4·2 = 508.
    assert p[9] == pytest.approx(508.0, rel=1e-12)
    np.testing.assert_allclose(np.diff(p[10:33]), 12.0, rtol=1e-9)  # 4 m/s · 3 s in the jam
    assert p[20] == pytest.approx(640.0, rel=1e-12)  # 500 + 4·(60 − 25)
    # Step 33→34: 796 + 12 = 808 > 800 ⇒ Δt' = 1 s ⇒ 800 + 20·2 = 840; row 35 = 900 (105 s).
    assert p[33] == pytest.approx(796.0, rel=1e-12)
    assert p[34] == pytest.approx(840.0, rel=1e-12)
    assert p[35] == pytest.approx(900.0, rel=1e-12)
    # Carrying over a non-multiple of Δt_s: 26.5 s ⇒ 500 + 4·1.5 = 506 m; 60 s ⇒ 640 m.
    assert advance_shadow(0.0, _jam_states(41), GRID, THETA, 26.5) == pytest.approx(506.0)
    assert advance_shadow(0.0, _jam_states(41), GRID, THETA, 60.0) == pytest.approx(p[20])


def test_fully_jammed_cell_holds_the_shadow() -> None:
    # Cell 3 (300-400 m) at ρ_jam (v_e = 0) in rows 0-4, free from row 5 (t = 15 s). From 250 m:
    # 2.5 s to 300 m, wait there until 15 s, then 20 m/s: 360, 420, …; p_ep = 500 reached
    # 15 + 200/20 = 25 s.
    states = np.full((11, 10), FREE)
    states[:5, 3] = RHO_JAM
    res = shadow_trajectory(250.0, 0.0, states, GRID, THETA, 500.0)
    np.testing.assert_allclose(
        res.positions_m, [250, 300, 300, 300, 300, 300, 360, 420, 480, 540, 600], rtol=1e-12
    )
    assert res.t_ep_s == pytest.approx(25.0, rel=1e-12)
    # Starting inside the jammed cell: no motion until row 5, then 350 + 60 = 410.
    inside = shadow_trajectory(350.0, 0.0, states, GRID, THETA, 500.0)
    np.testing.assert_array_equal(inside.positions_m[:6], 350.0)
    assert inside.positions_m[6] == pytest.approx(410.0, rel=1e-12)


def test_t_ep_none_when_not_reached() -> None:
    # Horizon 30 steps = 90 s < 105 s needed: no t_ep; the shadow is at 500 + 4·(90 − 25) = 760.
    res = shadow_trajectory(0.0, 100.0, _jam_states(31), GRID, THETA, 900.0)
    assert res.t_ep_s is None
    assert res.positions_m[-1] == pytest.approx(760.0, rel=1e-12)
    # 35 steps = 105 s: p_ep is reached exactly at the end of the horizon (inclusive).
    res35 = shadow_trajectory(0.0, 100.0, _jam_states(36), GRID, THETA, 900.0)
    assert res35.t_ep_s == pytest.approx(205.0, rel=1e-12)
    # Starting at or beyond p_ep: eq. 16 needs t_ep > t0 ⇒ None.
    assert shadow_trajectory(900.0, 0.0, _jam_states(5), GRID, THETA, 900.0).t_ep_s is None
    # Carrying beyond the horizon (30·3 = 90 s) is an error; the horizon itself is fine.
    with pytest.raises(ValueError, match="exceeds the prediction horizon 90 s"):
        advance_shadow(0.0, _jam_states(31), GRID, THETA, 90.5)
    assert advance_shadow(0.0, _jam_states(31), GRID, THETA, 90.0) == pytest.approx(760.0)
    with pytest.raises(ValueError, match="p0_m"):
        shadow_trajectory(-1.0, 0.0, _jam_states(3), GRID, THETA, 900.0)


@settings(derandomize=True, max_examples=40, deadline=None)
@given(
    p0=st.floats(0.0, 150.0),
    speeds=st.lists(st.sampled_from([0.0, 2.0, 5.0, 12.5, 20.0, 30.0]), min_size=40, max_size=40),
)
def test_shadow_matches_fine_time_stepping(p0: float, speeds: list[float]) -> None:
    # 20-m cells, Δt_s = 3 s, up to 30 m/s = 4.5 cells per step, zero-speed cells included. A
    # 1-ms explicit integration (speed of the current cell and row) is within 0.5 m.
    grid = dataclasses.replace(GRID, cell_m=20.0)
    v = np.array(speeds).reshape(4, 10)
    res = shadow_from_speeds(p0, 0.0, v, grid, 30.0, math.inf)
    per_row = 3000
    p = p0
    fine = [p0]
    for k in range(3):
        for _ in range(per_row):
            i = min(int(p // 20.0), 10)
            p += (v[k, i] if i < 10 else 30.0) * 1e-3
        fine.append(p)
    np.testing.assert_allclose(res.positions_m, fine, atol=0.5)
    assert np.all(np.diff(res.positions_m) >= 0.0)


# ---------------------------------------------------------------------------------------------
# Control law (eqs. 17-21)
# ---------------------------------------------------------------------------------------------


def test_params_defaults_and_validation() -> None:
    assert (PARAMS.p_jst_m, PARAMS.p_jen_m, PARAMS.p_ep_m) == (0.0, 8900.0, 9200.0)
    assert (PARAMS.a_si_min_mps2, PARAMS.a_si_max_mps2) == (-1.0, 1.0)
    assert (PARAMS.v_si_min_mps, V_DES, PARAMS.control_step_s) == (5.0, 27.0, 0.1)
    assert JADController.fallback == "idm"
    # the parameters are the scenario's [jad], validated with the scenario
    with pytest.raises(ScenarioError, match=r"jad\.p_ep_m = 8800\.0: must be in \(jad\.p_jen_m"):
        Scenario().replace({"jad.p_ep_m": 8800.0})
    with pytest.raises(
        ScenarioError, match=r"jad\.p_jst_m = 9000\.0: must be in \[0, jad\.p_jen_m"
    ):
        Scenario().replace({"jad.p_jst_m": 9000.0})
    with pytest.raises(ScenarioError, match=r"jad\.a_si_min_mps2 = 0\.5: must be in \[-10, 0\)"):
        Scenario().replace({"jad.a_si_min_mps2": 0.5})
    with pytest.raises(ScenarioError, match=r"jad\.a_si_max_mps2 = -1\.0: must be in \(0, 10\]"):
        Scenario().replace({"jad.a_si_max_mps2": -1.0})
    with pytest.raises(ScenarioError, match=r"jad\.v_si_min_mps = 30\.0: must be in \(0, 27\]"):
        Scenario().replace({"jad.v_si_min_mps": 30.0})
    with pytest.raises(ScenarioError, match=r"jad\.control_step_s = 0\.0: must be in \(0, 60\]"):
        Scenario().replace({"jad.control_step_s": 0.0})
    with pytest.raises(ValueError, match=r"jad\.fallback"):
        abv_acceleration(1000.0, 25.0, 100.0, None, 0.3, PARAMS, V_DES, fallback="x")  # type: ignore[arg-type]


def test_slow_in_speed_hand_values() -> None:
    # (9200 − 1000)/(500 − 100) = 8200/400 = 20.5 m/s.
    assert slow_in_speed(1000.0, 100.0, 500.0, 9200.0, 27.0, 5.0) == 20.5
    # 8200/10 = 820 → v_des = 27; 8200/9900 = 0.83 → v_si_min = 5.
    assert slow_in_speed(1000.0, 100.0, 110.0, 9200.0, 27.0, 5.0) == 27.0
    assert slow_in_speed(1000.0, 100.0, 10_000.0, 9200.0, 27.0, 5.0) == 5.0
    # t_ep <= t (late): v_des.
    assert slow_in_speed(1000.0, 100.0, 100.0, 9200.0, 27.0, 5.0) == 27.0
    assert slow_in_speed(1000.0, 100.0, 50.0, 9200.0, 27.0, 5.0) == 27.0


def test_jad_acceleration_hand_values() -> None:
    # v = 25, v_si = 20.5, Δt_c = 0.1: a_si = −4.5/0.1 = −45 ⇒ max(−45, −1, −250) = −1.
    assert jad_acceleration(25.0, 20.5, 0.3, PARAMS, V_DES, 0.1) == -1.0
    # v = 10: a_si = 105 ⇒ min(105, 1, (27 − 10)/0.1 = 170) = 1.
    assert jad_acceleration(10.0, 20.5, 0.3, PARAMS, V_DES, 0.1) == 1.0
    # v = 26.95, v_si = 27: a_si = 0.5 = (v_des − v)/Δt_c < 1 ⇒ 0.5 (lands on v_des).
    assert jad_acceleration(26.95, 27.0, 0.3, PARAMS, V_DES, 0.1) == pytest.approx(0.5, rel=1e-9)
    # v = 0.05, v_si = 0: a_si = −0.5 = −v/Δt_c > a_si_min ⇒ −0.5 (stops exactly at 0).
    assert jad_acceleration(0.05, 0.0, 0.3, PARAMS, V_DES, 0.1) == pytest.approx(-0.5, rel=1e-9)
    # v_si = v ⇒ temp = 0; a_des >= 0 ignored, a_des < 0 wins.
    assert jad_acceleration(20.0, 20.0, 0.7, PARAMS, V_DES, 0.1) == 0.0
    assert jad_acceleration(20.0, 20.0, -0.5, PARAMS, V_DES, 0.1) == -0.5
    # Crash avoidance (eq. 18): leader brakes a_des = −3 < temp = −1 ⇒ −3; a_des = −0.5 > −1 ⇒ −1;
    # positive a_des below temp = +1 is not used ⇒ +1.
    assert jad_acceleration(25.0, 20.5, -3.0, PARAMS, V_DES, 0.1) == -3.0
    assert jad_acceleration(25.0, 20.5, -0.5, PARAMS, V_DES, 0.1) == -1.0
    assert jad_acceleration(10.0, 20.5, 0.2, PARAMS, V_DES, 0.1) == 1.0
    # dt_c defaults to params.control_step_s = 0.1.
    assert jad_acceleration(25.0, 20.5, 0.3, PARAMS, V_DES) == -1.0


@settings(derandomize=True, max_examples=300, deadline=None)
@given(
    p=st.floats(0.0, 8900.0),
    v=st.floats(0.0, 27.0),
    t=st.floats(0.0, 7200.0),
    lead=st.floats(-100.0, 3000.0),
    a_des=st.floats(0.0, 2.0),
    dt=st.sampled_from([0.01, 0.1, 0.5, 1.0]),
)
def test_control_law_bounds(
    p: float, v: float, t: float, lead: float, a_des: float, dt: float
) -> None:
    v_si = slow_in_speed(p, t, t + lead, PARAMS.p_ep_m, V_DES, PARAMS.v_si_min_mps)
    assert PARAMS.v_si_min_mps <= v_si <= V_DES  # eq. 21
    a = jad_acceleration(v, v_si, a_des, PARAMS, V_DES, dt)  # a_des >= 0: eq. 18 gives temp
    assert PARAMS.a_si_min_mps2 <= a <= PARAMS.a_si_max_mps2  # eq. 19 bounds
    v_next = v + a * dt
    tol = 1e-9
    assert -tol <= v_next <= V_DES + tol  # eq. 19 speed box [0, v_des]
    assert min(v, v_si) - tol <= v_next <= max(v, v_si) + tol  # no overshoot of v_si
    # With a braking leader the result is min(a_des, temp): never above either.
    a_crash = jad_acceleration(v, v_si, -a_des - 1e-3, PARAMS, V_DES, dt)
    assert a_crash == min(-a_des - 1e-3, a)


def test_abv_acceleration_modes() -> None:
    params = dataclasses.replace(PARAMS, p_jst_m=500.0)
    # Inside [p_jst, p_jen] with t_ep = 500 s: v_si = 20.5 (above), v = 25 ⇒ −1, "slow-in".
    assert abv_acceleration(1000.0, 25.0, 100.0, 500.0, 0.3, params, V_DES) == (-1.0, "slow-in")
    assert (
        abv_acceleration(500.0, 25.0, 100.0, 500.0, 0.3, params, V_DES)[1] == "slow-in"
    )  # p = p_jst
    assert (
        abv_acceleration(8900.0, 25.0, 100.0, 500.0, 0.3, params, V_DES)[1] == "slow-in"
    )  # p = p_jen
    # Outside: a = a_des.
    assert abv_acceleration(499.0, 25.0, 100.0, 500.0, 0.3, params, V_DES) == (0.3, "free")
    assert abv_acceleration(8900.5, 25.0, 100.0, 500.0, 0.3, params, V_DES) == (0.3, "fast-out")
    assert abv_acceleration(1000.0, 25.0, 100.0, 500.0, 0.3, params, V_DES, active=False) == (
        0.3,
        "free",
    )
    # No prediction: fallback "idm" drives by IDM+; "hold" keeps the speed (0, or a_des < 0).
    assert abv_acceleration(1000.0, 25.0, 100.0, None, 0.3, params, V_DES) == (0.3, "free")
    no_prediction = (1000.0, 25.0, 100.0, None)
    hold = abv_acceleration(*no_prediction, 0.3, PARAMS, V_DES, fallback="hold")
    assert hold == (0.0, "hold")
    hold = abv_acceleration(*no_prediction, -2.0, PARAMS, V_DES, fallback="hold")
    assert hold == (-2.0, "hold")
    # Late (t_ep < t): v_si = v_des = 27 ⇒ from 25 m/s min(20, 1, 20) = +1.
    assert abv_acceleration(1000.0, 25.0, 600.0, 500.0, 0.3, params, V_DES) == (1.0, "slow-in")


def test_controller_uses_the_desired_speed_in_force() -> None:
    """A mid-run driver change (rain: v_des 27 → 24.3 m/s at 1200 s) caps eqs. 19 and 21 at
    the new v_des from the change on, as it does the AbV's own IDM+."""
    rain = {"change_at_s": [1200.0], "T_after_s": [1.4], "v_des_after_mps": [24.3]}
    s = Scenario().replace({f"driver.{k}": v for k, v in rain.items()})
    jad = JADController(s, PeriodicEstimation(s))
    assert jad.plan is not None  # the AbV of the default (fixed) dispatch
    jad.plan.started, jad.plan.t_ep = True, 900.0  # late (t_ep <= t): v_si = v_des (eq. 21)
    # v = 24.25: before the change a_si = (27 − 24.25)/0.1 ⇒ a_si_max = 1; after it
    # (24.3 − 24.25)/0.1 = 0.5 = (v_des − v)/Δt_c (eq. 19, lands on the new v_des).
    assert jad.acceleration(1199.9, 1000.0, 24.25, 0.3) == (1.0, "slow-in")
    a, mode = jad.acceleration(1200.0, 1000.0, 24.25, 0.3)
    assert mode == "slow-in" and a == pytest.approx(0.5, rel=1e-9)
    # v = 25 (above the new v_des): +1 before the change, −1 (a_si_min) after it.
    assert jad.acceleration(1000.0, 1000.0, 25.0, 0.3) == (1.0, "slow-in")
    assert jad.acceleration(1500.0, 1000.0, 25.0, 0.3) == (-1.0, "slow-in")


# ---------------------------------------------------------------------------------------------
# Outcome
# ---------------------------------------------------------------------------------------------


def test_classify_outcome() -> None:
    assert OUTCOME_TOLERANCE_S == 30.0
    t_true = 3000.0
    assert classify_outcome(2900.0, t_true) == "under"  # 100 s early: ran into the jam
    assert classify_outcome(3100.0, t_true) == "over"  # 100 s late: a gap
    assert classify_outcome(3010.0, t_true) == "proper"
    # Band edges (±30 s) are proper; just outside is not.
    assert classify_outcome(2970.0, t_true) == "proper"
    assert classify_outcome(3030.0, t_true) == "proper"
    assert classify_outcome(2969.9, t_true) == "under"
    assert classify_outcome(3030.1, t_true) == "over"
    assert classify_outcome(3010.0, t_true, tolerance_s=5.0) == "over"
    assert classify_outcome(3000.0, t_true, tolerance_s=0.0) == "proper"
    with pytest.raises(ValueError, match="tolerance_s"):
        classify_outcome(3000.0, t_true, tolerance_s=-1.0)


def test_classify_outcome_on_one_lane() -> None:
    """An early AbV cannot arrive early on one lane: it queues, arriving on time. It is "under"
    when it steered for an end time more than the tolerance early *and* its own IDM+ braked it
    harder than slow-in (it ran into the jam), or when it crawled below v_si_min."""
    t_true = 3000.0
    # Blocked in the queue: arrives on time, planned 37 s early, held up -> under.
    assert classify_outcome(3000.0, t_true, planned_s=2963.0, held_up=True) == "under"
    # The same plan without being held up (no jam in the way) is no failure.
    assert classify_outcome(3000.0, t_true, planned_s=2963.0, held_up=False) == "proper"
    # Planned 20 s early and held up: inside the band -> proper (the band edge is proper).
    assert classify_outcome(3000.0, t_true, planned_s=2980.0, held_up=True) == "proper"
    assert classify_outcome(3000.0, t_true, planned_s=2970.0, held_up=True) == "proper"
    assert classify_outcome(3000.0, t_true, planned_s=2969.9, held_up=True) == "under"
    # No plan (never predicted): only the speed can tell.
    assert classify_outcome(3000.0, t_true, planned_s=None, held_up=True) == "proper"
    assert classify_outcome(3000.0, t_true, crawled=True) == "under"
    # Late beats everything: a gap is "over" whatever happened on the way.
    assert classify_outcome(3040.0, t_true, planned_s=2900.0, held_up=True, crawled=True) == "over"
    # A late plan is not "under"; a plan more than the tolerance late but an on-time arrival
    # is proper (the arrival decides "over").
    assert classify_outcome(3000.0, t_true, planned_s=3100.0, held_up=True) == "proper"
    with pytest.raises(ValueError, match="planned_s"):
        classify_outcome(3000.0, t_true, planned_s=math.nan)


def test_held_up_time_counts_braking_beyond_slow_in() -> None:
    # Δt_vt = Δt_c = 0.1 s, a_si_min = −1 m/s²: commanded accelerations (v_cmd − v)/0.1 of
    # +1, −1 (slow-in's bound: not counted), −1.5 and −20 (IDM+ crash avoidance: counted), NaN.
    v = np.array([20.0, 20.0, 20.0, 20.0, 20.0])
    cmd = np.array([20.1, 19.9, 19.85, 18.0, np.nan])
    assert held_up_time(v, cmd, -1.0, 0.1) == pytest.approx(0.2)
    # Δt_vt = 0.01 s, Δt_c = 0.1 s: the command is one truth step ahead; each row counts Δt_c.
    # (19.985 − 20)/0.01 = −1.5 counted, (19.995 − 20)/0.01 = −0.5 not.
    assert held_up_time([20.0, 20.0], [19.985, 19.995], -1.0, 0.01, 0.1) == pytest.approx(0.1)
    assert held_up_time([], [], -1.0, 0.1) == 0.0
    with pytest.raises(ValueError, match="shapes"):
        held_up_time([1.0], [1.0, 2.0], -1.0, 0.1)
    with pytest.raises(ValueError, match="step_s"):
        held_up_time([1.0], [1.0], -1.0, 0.0)
