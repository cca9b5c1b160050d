"""Sag CTM against closed-form traffic-flow results and its Jacobian against finite differences."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from numpy.typing import NDArray

from jadsumo.estimation.ctm import (
    CTMGrid,
    capacity,
    ctm_step,
    ensemble_fluxes,
    fluxes,
    receiving,
    sending,
    wave_speed,
)
from jadsumo.estimation.ctm_jacobian import ctm_jacobian, ctm_step_jacobian
from jadsumo.scenario.errors import ScenarioError
from jadsumo.scenario.schema import Scenario
from jadsumo.units import VEH_H, VEH_KM

GRID = CTMGrid.from_scenario(Scenario())  # the paper's: 10 km of 100-m cells, sag from 8600 m
RHO_JAM = GRID.rho_jam_vpm
THETA = np.array(GRID.theta_ini)  # [27 m/s, 23 veh/km, 18 veh/km]
V_FR = float(THETA[0])
Q_CAP_SAG = float(capacity(V_FR, THETA[2]))
W_NOR = float(wave_speed(V_FR, THETA[1], RHO_JAM))


def test_fd_closed_form() -> None:
    assert GRID.theta_ini == (27.0, 23.0 / 1000, 18.0 / 1000)
    assert RHO_JAM == 142.9 / 1000
    # q_c = v·ρ_cr: 27 m/s · 23 veh/km = 2235.6 veh/h, · 18 veh/km = 1749.6 veh/h.
    assert capacity(V_FR, THETA[1]) / VEH_H == pytest.approx(2235.6, rel=1e-12)
    assert Q_CAP_SAG / VEH_H == pytest.approx(1749.6, rel=1e-12)
    # w = q_c/(ρ_jam − ρ_cr): 18.65 km/h and 14.00 km/h.
    w_sag = wave_speed(V_FR, THETA[2], RHO_JAM)
    assert W_NOR * 3.6 == pytest.approx(2235.6 / (142.9 - 23.0), rel=1e-12)
    assert w_sag * 3.6 == pytest.approx(1749.6 / (142.9 - 18.0), rel=1e-12)
    assert W_NOR * 3.6 == pytest.approx(18.646, abs=1e-3)


def test_grid_from_scenario() -> None:
    assert (GRID.n_cells, GRID.sag_from_cell) == (100, 89)
    assert (GRID.cell_m, GRID.step_s) == (100.0, 3.0)
    assert GRID.length_m == 10_000.0
    assert int(GRID.is_sag.sum()) == 11
    np.testing.assert_array_equal(GRID.rho_cr_cells(THETA)[[88, 89]], [23 / 1000, 18 / 1000])
    assert dataclasses.replace(GRID, sag_from_cell=100).is_sag.sum() == 0
    half = {"ctm.cell_m": 50.0, "ctm.step_s": 1.5, "ctm.sag_cells_from_m": 0.0}
    grid = CTMGrid.from_scenario(Scenario().replace(half))
    assert (grid.n_cells, grid.sag_from_cell, int(grid.is_sag.sum())) == (200, 0, 200)
    assert grid.step_s == 1.5


@pytest.mark.parametrize(
    ("cell_m", "sag_m", "field"),
    [
        (300.0, 8_700.0, "ctm.cell_m"),
        (0.0, 8_600.0, "ctm.cell_m"),
        (100.0, 8_650.0, "ctm.sag_cells_from_m"),
        (100.0, 10_100.0, "ctm.sag_cells_from_m"),
        (100.0, -100.0, "ctm.sag_cells_from_m"),
    ],
)
def test_grid_rejects_non_tiling(cell_m: float, sag_m: float, field: str) -> None:
    """The scenario's validation: the cells tile the road, the sag cells start on a boundary."""
    with pytest.raises(ScenarioError, match=field.replace(".", r"\.")):
        Scenario().replace({"ctm.cell_m": cell_m, "ctm.sag_cells_from_m": sag_m})


def test_cfl() -> None:
    """The scenario's validation: v_fr·Δt_s <= Δp_s for the EKF's upper bound of v_fr."""
    assert Scenario().replace({"estimation.v_fr_max_mps": 33.3}).estimation.v_fr_max_mps == 33.3
    with pytest.raises(
        ScenarioError,
        match=r"estimation\.v_fr_max_mps = 34\.0: must be <= ctm\.cell_m/ctm\.step_s = 33\.33 m/s",
    ):
        Scenario().replace({"estimation.v_fr_max_mps": 34.0})


def test_boundary_fluxes() -> None:
    rc = GRID.rho_cr_cells(THETA)
    rho = np.full(GRID.n_cells, 30.0 * VEH_KM)  # congested everywhere
    f = fluxes(rho, THETA, GRID, 1.0)
    r = receiving(rho, V_FR, rc, RHO_JAM)
    s = sending(rho, V_FR, rc)
    assert f[0] == r[0] < 1.0  # inflow demand 3600 veh/h limited by the supply of cell 0
    assert f[-1] == s[-1] == Q_CAP_SAG  # free outflow = sending of the last cell
    assert fluxes(rho, THETA, GRID, 0.1)[0] == 0.1
    with pytest.raises(ValueError, match="inflow_vps"):
        fluxes(rho, THETA, GRID, math.nan)


@pytest.mark.parametrize("sag_m", [10_000.0, 8_600.0])
def test_homogeneous_steady_state(sag_m: float) -> None:
    """Constant inflow below capacity on an empty road ⇒ ρ = q/v_fr in every cell."""
    grid = dataclasses.replace(GRID, sag_from_cell=round(sag_m / GRID.cell_m))
    q = 1500.0 * VEH_H  # below both capacities (2236 and 1750 veh/h)
    rho = np.zeros(grid.n_cells)
    for _ in range(1000):
        rho = ctm_step(rho, THETA, grid, q)
    np.testing.assert_allclose(rho, q / V_FR, rtol=1e-9, atol=0.0)
    np.testing.assert_allclose(fluxes(rho, THETA, grid, q), q, rtol=1e-9)


def test_queue_tail_moves_at_shock_speed() -> None:
    """Inflow between the sag and the normal capacity: the queue tail moves upstream at
    s = (q_up − q_cap,sag)/(ρ_up − ρ_cong) with ρ_cong the congested normal-cell density
    carrying q_cap,sag (Rankine-Hugoniot)."""
    q_up = 2000.0 * VEH_H
    rho_up = q_up / V_FR
    rho_cong = RHO_JAM - Q_CAP_SAG / W_NOR
    speed = (q_up - Q_CAP_SAG) / (rho_up - rho_cong)
    assert speed * 3.6 == pytest.approx(-8.789, abs=1e-3)  # km/h, upstream
    rho = np.where(GRID.is_sag, THETA[2], rho_up)  # steady free flow, sag at capacity
    mid = 0.5 * (rho_up + rho_cong)
    errors = []
    for k in range(1, 801):  # 40 min
        rho = ctm_step(rho, THETA, GRID, q_up)
        if k % 20 == 0:
            tail_m = GRID.edges_m[np.argmax(rho > mid)]
            errors.append(tail_m - (GRID.sag_from_cell * GRID.cell_m + speed * k * GRID.step_s))
    assert len(errors) == 40
    assert np.max(np.abs(errors)) < GRID.cell_m  # within one cell (measured: 56 m)
    np.testing.assert_allclose(rho[70 : GRID.sag_from_cell], rho_cong, rtol=1e-12)  # the queue body


def test_vehicles_conserved() -> None:
    """Cells + cumulative outflow = cumulative inflow, through a jam that forms and dissolves."""
    rng = np.random.default_rng(7)
    rho = np.zeros(GRID.n_cells)
    inflow, outflow = [], []
    for k in range(2400):
        q = (2100.0 if 200 <= k < 1200 else 1000.0) * VEH_H + rng.uniform(0, 300) * VEH_H
        f = fluxes(rho, THETA, GRID, q)
        inflow.append(f[0] * GRID.step_s)
        outflow.append(f[-1] * GRID.step_s)
        rho = ctm_step(rho, THETA, GRID, q)
        if k == 1100:
            assert rho.max() > 45.0 * VEH_KM  # there is a queue
    on_road = math.fsum(rho * GRID.cell_m)
    assert on_road + math.fsum(outflow) == pytest.approx(math.fsum(inflow), rel=1e-12)


# --- Jacobian ---------------------------------------------------------------------------------


def _kink_margin(rho: NDArray[np.float64], theta: NDArray[np.float64], inflow: float) -> float:
    """Smallest relative distance of any min() in the CTM from switching branch.

    A tie between S_i = q_c,i and R_i+1 = q_c,i+1 of two cells of the same type is not a kink:
    both branches are the same function q_c there.
    """
    v = theta[0]
    rc = GRID.rho_cr_cells(theta)
    qc = v * rc
    cong = qc / (RHO_JAM - rc) * (RHO_JAM - rho)
    s = np.minimum(v * rho, qc)
    r = np.minimum(qc, cong)
    up = np.concatenate([[inflow], s[:-1]])
    both_cap = np.concatenate([[False], (v * rho >= qc)[:-1] & (cong >= qc)[1:]])
    same_type = np.concatenate([[False], GRID.is_sag[:-1] == GRID.is_sag[1:]])
    gap = np.abs(up - r) / np.maximum(up, r)
    gap[both_cap & same_type] = np.inf
    pairs = [np.abs(v * rho - qc) / qc, np.abs(cong - qc) / qc, gap]
    return float(min(np.min(p) for p in pairs))


def _random_state(regime: str, rng: np.random.Generator) -> tuple[NDArray[np.float64], float]:
    theta = np.array(
        [rng.uniform(22, 31), rng.uniform(19, 27) * VEH_KM, rng.uniform(14, 21) * VEH_KM]
    )
    n = GRID.n_cells
    while True:
        rc = GRID.rho_cr_cells(theta)
        if regime == "free":
            rho = rc * rng.uniform(0.1, 0.95, n)
            inflow = 0.5 * theta[0] * theta[1] * rng.uniform(0.2, 1.5)
        elif regime == "capacity":
            rho = rc * rng.uniform(0.85, 1.15, n)
            inflow = theta[0] * theta[1] * rng.uniform(0.8, 1.2)
        elif regime == "congested":
            rho = rng.uniform(rc * 1.1, 0.95 * RHO_JAM, n)
            inflow = theta[0] * theta[1] * rng.uniform(0.5, 1.5)  # mostly limited by R_0
        else:  # mixed: free upstream, queue at the sag, discharge downstream
            rho = np.where(np.arange(n) < 60, rc * rng.uniform(0.3, 0.9, n), 0.0)
            rho[60:86] = rng.uniform(35, 120, 26) * VEH_KM
            rho[86:] = rc[86:] * rng.uniform(0.5, 1.2, 14)
            inflow = 0.5 * theta[0] * theta[1]
        x = np.concatenate([rho, theta])
        if _kink_margin(rho, theta, inflow) > 1e-4:
            return x, inflow


def _step_x(x: NDArray[np.float64], inflow: float) -> NDArray[np.float64]:
    n = GRID.n_cells
    return np.concatenate([ctm_step(x[:n], x[n:], GRID, inflow), x[n:]])


@pytest.mark.parametrize("regime", ["free", "capacity", "congested", "mixed"])
def test_jacobian_matches_central_differences(regime: str) -> None:
    rng = np.random.default_rng({"free": 1, "capacity": 2, "congested": 3, "mixed": 4}[regime])
    n = GRID.n_cells
    for _ in range(3):
        x, inflow = _random_state(regime, rng)
        jac = ctm_jacobian(x[:n], x[n:], GRID, inflow)
        scale = np.concatenate([np.full(n, 0.02), [27.0, 0.02, 0.02]])
        fd = np.empty_like(jac)
        for j in range(n + 3):
            h = 1e-6 * scale[j]
            e = np.zeros(n + 3)
            e[j] = h
            fd[:, j] = (_step_x(x + e, inflow) - _step_x(x - e, inflow)) / (2 * h)
        col_scale = np.max(np.abs(jac), axis=0)
        np.testing.assert_allclose(jac, fd, rtol=1e-6, atol=1e-6 * col_scale.max())
        for j in range(n, n + 3):  # parameter columns, relative to their own size
            np.testing.assert_allclose(jac[:, j], fd[:, j], rtol=1e-6, atol=1e-6 * col_scale[j])
        np.testing.assert_array_equal(jac[n:, :], np.eye(n + 3)[n:, :])


def test_jacobian_inflow_limited_by_cell0_supply() -> None:
    """f_0 = R_0 when cell 0 cannot receive the inflow: ∂ρ_0'/∂ρ_0 = 1 − c·w_0 (+ outflow)."""
    rho = np.full(GRID.n_cells, 60.0 * VEH_KM)
    x = np.concatenate([rho, THETA])
    jac = ctm_jacobian(rho, THETA, GRID, 1.0)
    c = GRID.dt_dx
    # f_0 = R_0 and f_1 = R_1 (congested): ρ_0' = ρ_0 + c·(w(ρj − ρ_0) − w(ρj − ρ_1)).
    assert jac[0, 0] == pytest.approx(1.0 - c * W_NOR, rel=1e-12)
    assert jac[0, 1] == pytest.approx(c * W_NOR, rel=1e-12)
    assert jac[0, GRID.n_cells] == 0.0  # ∂/∂v of R_0 − R_1 cancels for equal densities
    rho_next, bands = ctm_step_jacobian(rho, THETA, GRID, 1.0)
    np.testing.assert_array_equal(rho_next, _step_x(x, 1.0)[: GRID.n_cells])
    np.testing.assert_array_equal(bands.dense(), jac)


def test_ensemble_fluxes_are_the_fluxes_of_every_member() -> None:
    """Row k of :func:`ensemble_fluxes` is ``fluxes`` of member k, to the bit, over states and
    parameters that take every branch (free, congested, sag cells, inflow above supply)."""
    rng = np.random.default_rng(3)
    rho = rng.uniform(0.0, GRID.rho_jam_vpm, (25, GRID.n_cells))
    theta = np.column_stack(
        [rng.uniform(20.0, 33.0, 25), rng.uniform(18.0, 28.0, 25) * VEH_KM,
         rng.uniform(12.0, 22.0, 25) * VEH_KM]
    )  # fmt: skip
    for inflow in (0.0, 0.4, 5.0):
        f = ensemble_fluxes(rho, theta, GRID, inflow)
        for k in range(25):
            np.testing.assert_array_equal(f[k], fluxes(rho[k], theta[k], GRID, inflow))
    with pytest.raises(ValueError, match="inflow_vps"):
        ensemble_fluxes(rho, theta, GRID, -1.0)
