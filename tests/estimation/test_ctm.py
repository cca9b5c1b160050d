"""Sag CTM against closed-form traffic-flow results and its Jacobian against finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.typing import NDArray

from jadsumo.estimation.ctm import (
    CTMGrid,
    FDParams,
    check_cfl,
    ctm_step,
    fluxes,
    receiving,
    sending,
)
from jadsumo.estimation.ctm_jacobian import ctm_jacobian, ctm_step_jacobian
from jadsumo.units import VEH_H, VEH_KM

RHO_JAM = 142.9 * VEH_KM
FD = FDParams(27.0, 23.0 * VEH_KM, 18.0 * VEH_KM, RHO_JAM)
GRID = CTMGrid.from_road(10_000.0, 100.0, 3.0, 8_600.0)


def test_fd_params_closed_form() -> None:
    # q_c = v·ρ_cr: 27 m/s · 23 veh/km = 2235.6 veh/h, · 18 veh/km = 1749.6 veh/h.
    assert FD.q_cap_nor_vps / VEH_H == pytest.approx(2235.6, rel=1e-12)
    assert FD.q_cap_sag_vps / VEH_H == pytest.approx(1749.6, rel=1e-12)
    # w = q_c/(ρ_jam − ρ_cr): 18.65 km/h and 14.00 km/h.
    assert FD.w_nor_mps * 3.6 == pytest.approx(2235.6 / (142.9 - 23.0), rel=1e-12)
    assert FD.w_sag_mps * 3.6 == pytest.approx(1749.6 / (142.9 - 18.0), rel=1e-12)
    assert FD.w_nor_mps * 3.6 == pytest.approx(18.646, abs=1e-3)
    np.testing.assert_array_equal(FDParams.from_theta(FD.theta, RHO_JAM).theta, FD.theta)


def test_grid_from_road() -> None:
    assert (GRID.n_cells, GRID.sag_from_cell) == (100, 86)
    assert GRID.length_m == 10_000.0
    assert int(GRID.is_sag.sum()) == 14
    np.testing.assert_array_equal(GRID.rho_cr_cells(FD.theta)[[85, 86]], [23 * VEH_KM, 18 * VEH_KM])
    assert CTMGrid.from_road(10_000.0, 100.0, 3.0, 10_000.0).is_sag.sum() == 0


@pytest.mark.parametrize(
    ("length_m", "cell_m", "sag_m", "field"),
    [
        (10_000.0, 300.0, 8_700.0, "ctm.cell_m"),
        (10_000.0, 0.0, 8_600.0, "ctm.cell_m"),
        (10_000.0, 100.0, 8_650.0, "ctm.sag_cells_from_m"),
        (10_000.0, 100.0, 10_100.0, "ctm.sag_cells_from_m"),
        (10_000.0, 100.0, -100.0, "ctm.sag_cells_from_m"),
    ],
)
def test_grid_rejects_non_tiling(length_m: float, cell_m: float, sag_m: float, field: str) -> None:
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        CTMGrid.from_road(length_m, cell_m, 3.0, sag_m)


def test_cfl() -> None:
    check_cfl(GRID, 33.3)  # 99.9 m per step < 100 m
    with pytest.raises(
        ValueError, match=r"ctm\.step_s: v_fr\*step_s = 102 m exceeds cell_m = 100 m"
    ):
        check_cfl(GRID, 34.0)
    with pytest.raises(ValueError, match=r"need step_s <= 2\.94118 s"):
        check_cfl(GRID, 34.0)


def test_boundary_fluxes() -> None:
    rc = GRID.rho_cr_cells(FD.theta)
    rho = np.full(GRID.n_cells, 30.0 * VEH_KM)  # congested everywhere
    f = fluxes(rho, FD.theta, GRID, RHO_JAM, 1.0)
    r = receiving(rho, FD.v_fr_mps, rc, RHO_JAM)
    s = sending(rho, FD.v_fr_mps, rc)
    assert f[0] == r[0] < 1.0  # inflow demand 3600 veh/h limited by the supply of cell 0
    assert f[-1] == s[-1] == FD.q_cap_sag_vps  # free outflow = sending of the last cell
    assert fluxes(rho, FD.theta, GRID, RHO_JAM, 0.1)[0] == 0.1
    with pytest.raises(ValueError, match="inflow_vps"):
        fluxes(rho, FD.theta, GRID, RHO_JAM, math.nan)


@pytest.mark.parametrize("sag_m", [10_000.0, 8_600.0])
def test_homogeneous_steady_state(sag_m: float) -> None:
    """Constant inflow below capacity on an empty road ⇒ ρ = q/v_fr in every cell."""
    grid = CTMGrid.from_road(10_000.0, 100.0, 3.0, sag_m)
    q = 1500.0 * VEH_H  # below both capacities (2236 and 1750 veh/h)
    rho = np.zeros(grid.n_cells)
    for _ in range(1000):
        rho = ctm_step(rho, FD.theta, grid, RHO_JAM, q)
    np.testing.assert_allclose(rho, q / FD.v_fr_mps, rtol=1e-9, atol=0.0)
    np.testing.assert_allclose(fluxes(rho, FD.theta, grid, RHO_JAM, q), q, rtol=1e-9)


def test_queue_tail_moves_at_shock_speed() -> None:
    """Inflow between the sag and the normal capacity: the queue tail moves upstream at
    s = (q_up − q_cap,sag)/(ρ_up − ρ_cong) with ρ_cong the congested normal-cell density
    carrying q_cap,sag (Rankine-Hugoniot)."""
    q_up = 2000.0 * VEH_H
    rho_up = q_up / FD.v_fr_mps
    rho_cong = RHO_JAM - FD.q_cap_sag_vps / FD.w_nor_mps
    speed = (q_up - FD.q_cap_sag_vps) / (rho_up - rho_cong)
    assert speed * 3.6 == pytest.approx(-8.789, abs=1e-3)  # km/h, upstream
    rho = np.where(GRID.is_sag, FD.rho_cr_sag_vpm, rho_up)  # steady free flow, sag at capacity
    mid = 0.5 * (rho_up + rho_cong)
    errors = []
    for k in range(1, 801):  # 40 min
        rho = ctm_step(rho, FD.theta, GRID, RHO_JAM, q_up)
        if k % 20 == 0:
            tail_m = GRID.edges_m[np.argmax(rho > mid)]
            errors.append(tail_m - (8_600.0 + speed * k * GRID.step_s))
    assert len(errors) == 40
    assert np.max(np.abs(errors)) < GRID.cell_m  # within one cell (measured: 56 m)
    np.testing.assert_allclose(rho[70:86], rho_cong, rtol=1e-12)  # the queue body


def test_vehicles_conserved() -> None:
    """Cells + cumulative outflow = cumulative inflow, through a jam that forms and dissolves."""
    rng = np.random.default_rng(7)
    rho = np.zeros(GRID.n_cells)
    inflow, outflow = [], []
    for k in range(2400):
        q = (2100.0 if 200 <= k < 1200 else 1000.0) * VEH_H + rng.uniform(0, 300) * VEH_H
        f = fluxes(rho, FD.theta, GRID, RHO_JAM, q)
        inflow.append(f[0] * GRID.step_s)
        outflow.append(f[-1] * GRID.step_s)
        rho = ctm_step(rho, FD.theta, GRID, RHO_JAM, q)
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
    return np.concatenate([ctm_step(x[:n], x[n:], GRID, RHO_JAM, inflow), x[n:]])


@pytest.mark.parametrize("regime", ["free", "capacity", "congested", "mixed"])
def test_jacobian_matches_central_differences(regime: str) -> None:
    rng = np.random.default_rng({"free": 1, "capacity": 2, "congested": 3, "mixed": 4}[regime])
    n = GRID.n_cells
    for _ in range(3):
        x, inflow = _random_state(regime, rng)
        jac = ctm_jacobian(x[:n], x[n:], GRID, RHO_JAM, inflow)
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
    x = np.concatenate([rho, FD.theta])
    jac = ctm_jacobian(rho, FD.theta, GRID, RHO_JAM, 1.0)
    c = GRID.dt_dx
    # f_0 = R_0 and f_1 = R_1 (congested): ρ_0' = ρ_0 + c·(w(ρj − ρ_0) − w(ρj − ρ_1)).
    assert jac[0, 0] == pytest.approx(1.0 - c * FD.w_nor_mps, rel=1e-12)
    assert jac[0, 1] == pytest.approx(c * FD.w_nor_mps, rel=1e-12)
    assert jac[0, GRID.n_cells] == 0.0  # ∂/∂v of R_0 − R_1 cancels for equal densities
    rho_next, bands = ctm_step_jacobian(rho, FD.theta, GRID, RHO_JAM, 1.0)
    np.testing.assert_array_equal(rho_next, _step_x(x, 1.0)[: GRID.n_cells])
    np.testing.assert_array_equal(bands.dense(), jac)
