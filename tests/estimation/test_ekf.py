"""Observation model, EKF-CTM and open loop: reductions, references and a twin experiment."""

from __future__ import annotations

import dataclasses
from functools import cache

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter, KalmanFilter
from numpy.typing import NDArray

from jadsumo.estimation.base import OpenLoopEstimator
from jadsumo.estimation.config import EstimationConfig
from jadsumo.estimation.ctm import CTMGrid, ctm_step, fluxes
from jadsumo.estimation.ctm_jacobian import (
    bands_from_sensitivities,
    ctm_jacobian,
    flux_sensitivities,
)
from jadsumo.estimation.ekf import EKFEstimator, bench_estimator
from jadsumo.estimation.observation import (
    LoopLayout,
    observe,
    observe_jacobian,
    observe_period_mean,
    observe_period_mean_jacobian,
)
from jadsumo.estimation.registry import BUILTIN_ESTIMATORS, make_estimator
from jadsumo.scenario.errors import ScenarioError
from jadsumo.scenario.schema import Scenario
from jadsumo.units import VEH_H, VEH_KM

FloatArray = NDArray[np.float64]
GRID = CTMGrid.from_scenario(Scenario())  # the paper's: 100 cells of 100 m, sag from 8600 m
RHO_JAM = GRID.rho_jam_vpm
TRUE = np.array([27.0, 23.0 * VEH_KM, 18.0 * VEH_KM])
UE = np.array([30.0, 23.0 * VEH_KM, 18.0 * VEH_KM])
OE = np.array([24.0, 26.0 * VEH_KM, 15.0 * VEH_KM])
CONFIG = EstimationConfig.from_scenario(Scenario())  # the defaults
LAYOUT = LoopLayout.every(GRID, 500.0, l_eff_m=4.0)
PER = 20  # forecasts per 60-s observation period
# the paper's eq. 10 read literally, with a constant R: the setting of the reduction tests
INSTANT = dataclasses.replace(CONFIG, observation="instantaneous", occupancy_sd_rel=0.0)


def _assert_cov_close(actual: FloatArray, desired: FloatArray, tol: float) -> None:
    """|a_ij − d_ij| <= tol·sqrt(d_ii·d_jj): relative to the standard deviations involved."""
    sd = np.sqrt(np.diag(desired))
    np.testing.assert_array_less(np.abs(actual - desired), tol * np.outer(sd, sd) + 1e-300)


def _queue_state() -> FloatArray:
    """Free flow upstream, a queue behind the sag, discharge at the sag capacity."""
    rho = np.full(GRID.n_cells, 15.0 * VEH_KM)
    rho[60:86] = 49.0 * VEH_KM
    rho[86:] = 17.0 * VEH_KM
    return rho


# --- observation model ------------------------------------------------------------------------


def test_layout_and_observation_numbers() -> None:
    assert LAYOUT.boundary_index.tolist() == list(range(0, 101, 5))
    assert LAYOUT.n_loops == 21
    assert not LAYOUT.assimilated[0] and LAYOUT.assimilated[1:].all()  # entrance flow = input
    np.testing.assert_array_equal(LAYOUT.occupancy_cell(100)[[0, 1, -1]], [0, 5, 99])
    rho = _queue_state()
    x = np.concatenate([rho, TRUE])
    y = observe(x, GRID, LAYOUT, inflow_vps=0.4)
    m = LAYOUT.n_loops
    f = fluxes(rho, TRUE, GRID, 0.4)
    np.testing.assert_array_equal(y[:m], f[LAYOUT.boundary_index])
    assert y[m + 1] == pytest.approx(4.0 * 15.0e-3, rel=1e-12)  # o = L·ρ = 4 m · 15 veh/km = 6 %
    assert y[m + 13] == pytest.approx(4.0 * 49.0e-3, rel=1e-12)  # loop 13 at 6500 m: cell 65
    assert y[-1] == pytest.approx(4.0 * 17.0e-3, rel=1e-12)  # exit loop: the last cell
    assert y[1] == pytest.approx(27.0 * 15.0e-3, rel=1e-12)  # free flow at 500 m: v·ρ
    with pytest.raises(ValueError, match=r"detectors\.spacing_m"):
        LoopLayout.every(GRID, 250.0, 4.0)


@pytest.mark.parametrize("state", ["free", "queue"])
def test_observation_jacobian_matches_central_differences(state: str) -> None:
    n = GRID.n_cells
    rho = np.full(n, 12.0 * VEH_KM) if state == "free" else _queue_state()
    rho = rho * np.random.default_rng(3).uniform(0.97, 1.03, n)
    x = np.concatenate([rho, TRUE])
    h = observe_jacobian(x, GRID, LAYOUT, 0.3)
    scale = np.concatenate([np.full(n, 0.02), [27.0, 0.02, 0.02]])
    fd = np.empty_like(h)
    for j in range(n + 3):
        e = np.zeros(n + 3)
        e[j] = 1e-6 * scale[j]
        fd[:, j] = (observe(x + e, GRID, LAYOUT, 0.3) - observe(x - e, GRID, LAYOUT, 0.3)) / (
            2e-6 * scale[j]
        )
    np.testing.assert_allclose(h, fd, rtol=1e-6, atol=1e-9)
    assert np.count_nonzero(h[1]) == 2  # free-flow flow row: ∂/∂ρ_upstream = v, ∂/∂v = ρ


@pytest.mark.parametrize("state", ["free", "queue"])
def test_period_mean_observation_jacobian_matches_central_differences(state: str) -> None:
    n = GRID.n_cells
    rho = np.full(n, 12.0 * VEH_KM) if state == "free" else _queue_state()
    rho = rho * np.random.default_rng(4).uniform(0.97, 1.03, n)
    x = np.concatenate([rho, TRUE])
    h = observe_period_mean_jacobian(x, GRID, LAYOUT, 0.45, PER)
    scale = np.concatenate([np.full(n, 0.02), [27.0, 0.02, 0.02]])
    fd = np.empty_like(h)
    for j in range(n + 3):
        e = np.zeros(n + 3)
        e[j] = 1e-6 * scale[j]
        fd[:, j] = (
            observe_period_mean(x + e, GRID, LAYOUT, 0.45, PER)
            - observe_period_mean(x - e, GRID, LAYOUT, 0.45, PER)
        ) / (2e-6 * scale[j])
    np.testing.assert_allclose(h, fd, rtol=1e-6, atol=1e-8)
    # the period mean of a free-flow state: flows and occupancies of the whole period
    y = observe_period_mean(x, GRID, LAYOUT, 0.45, 1)
    x1 = np.concatenate([ctm_step(rho, TRUE, GRID, 0.45), TRUE])
    m = LAYOUT.n_loops
    np.testing.assert_array_equal(y[:m], observe(x, GRID, LAYOUT, 0.45)[:m])
    np.testing.assert_allclose(y[m:], observe(x1, GRID, LAYOUT, 0.45)[m:], rtol=1e-15)


def test_period_mean_accumulators_equal_the_analytic_linearisation() -> None:
    """Q = 0: the EKF's ŷ, Cov(x_N, ŷ) and Cov(ŷ) after a period are h̄(x0), Φ P0 H̄^T and
    H̄ P0 H̄^T with H̄ = ∂h̄/∂x0 and Φ = F_N−1…F_0 (a queue at the sag, joint parameters)."""
    cfg = dataclasses.replace(
        CONFIG, density_process_sd_vpm=0.0, v_fr_walk_sd_mps=0.0, rho_cr_walk_sd_vpm=0.0
    )
    n = GRID.n_cells
    rng = np.random.default_rng(8)
    theta0 = np.array([26.0, 22.0 * VEH_KM, 17.0 * VEH_KM])
    x0 = np.concatenate([_queue_state() * rng.uniform(0.97, 1.03, n), theta0])
    a = rng.normal(size=(n + 3, n + 3))
    p0 = a @ a.T * 1e-6
    est = EKFEstimator(GRID, theta0, LAYOUT, cfg, x0[:n])
    est._p = p0.copy()
    phi = np.eye(n + 3)
    x = x0.copy()
    for _ in range(PER):
        est.forecast(0.45)
        phi = ctm_jacobian(x[:n], x[n:], GRID, 0.45) @ phi
        x[:n] = ctm_step(x[:n], x[n:], GRID, 0.45)
    y_hat, c, s = est.predicted_observation()
    h = observe_period_mean_jacobian(x0, GRID, LAYOUT, 0.45, PER)
    np.testing.assert_allclose(est.state, x, rtol=1e-12)
    np.testing.assert_allclose(y_hat, observe_period_mean(x0, GRID, LAYOUT, 0.45, PER), rtol=1e-12)
    for got, want in ((c, phi @ p0 @ h.T), (s, h @ p0 @ h.T)):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-10 * np.abs(want).max())


# --- structured forecast ----------------------------------------------------------------------


@pytest.mark.parametrize("sag_m", [0.0, 8_600.0, 10_000.0])
def test_compiled_forecast_equals_dense_reference(sag_m: float) -> None:
    """One forecast from a random SPD P and random period accumulators: the compiled kernel
    and the dense numpy reference give the same state, P, C, Cov(D) and mean outputs."""
    grid = dataclasses.replace(GRID, sag_from_cell=round(sag_m / GRID.cell_m))
    rng = np.random.default_rng(5)
    m = LAYOUT.n_loops
    a = rng.normal(size=(103 + 2 * m, 103 + 2 * m))
    joint = a @ a.T * 1e-5
    for rho in (_queue_state(), rng.uniform(0, RHO_JAM, 100), np.full(100, 5.0 * VEH_KM)):
        sens = flux_sensitivities(rho, TRUE, grid, 0.6)
        f = bands_from_sensitivities(sens, grid).dense()
        np.testing.assert_array_equal(f, ctm_jacobian(rho, TRUE, grid, 0.6))
        ests = [EKFEstimator(grid, TRUE, LAYOUT, CONFIG, rho, structured=s) for s in (True, False)]
        for est in ests:
            est._p = joint[:103, :103].copy()
            est._acc_c = joint[:103, 103:].copy()
            est._acc_s = joint[103:, 103:].copy()
            est._acc_y = np.arange(2.0 * m)
            est.forecast(0.6)
        fast, dense = ests
        np.testing.assert_array_equal(fast.state, dense.state)
        np.testing.assert_array_equal(
            fast.densities, np.clip(ctm_step(rho, TRUE, grid, 0.6), 0, RHO_JAM)
        )
        for name in ("_p", "_acc_c", "_acc_s", "_acc_y"):
            got, want = getattr(fast, name), getattr(dense, name)
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())
        np.testing.assert_allclose(
            fast.covariance, f @ joint[:103, :103] @ f.T + np.diag(fast._q), rtol=1e-12, atol=0
        )


def test_structured_and_dense_ekf_agree_over_a_run() -> None:
    cfg = CONFIG
    fast = EKFEstimator(GRID, UE, LAYOUT, cfg, _queue_state())
    dense = EKFEstimator(GRID, UE, LAYOUT, cfg, _queue_state(), structured=False)
    y, mask = _synthetic_period(_queue_state(), TRUE, 0.55)
    for _ in range(3):
        for est in (fast, dense):
            for _ in range(PER):
                est.forecast(0.55)
            est.analyse(y, mask)
    np.testing.assert_allclose(fast.state, dense.state, rtol=1e-12)
    _assert_cov_close(fast.covariance, dense.covariance, 1e-12)


def test_analysis_without_forecasts_uses_the_instantaneous_h() -> None:
    y, mask = _synthetic_period(_queue_state(), TRUE, 0.5)
    cfg = CONFIG
    mean = EKFEstimator(GRID, UE, LAYOUT, cfg, _queue_state())
    inst = EKFEstimator(
        GRID,
        UE,
        LAYOUT,
        dataclasses.replace(cfg, observation="instantaneous"),
        _queue_state(),
    )
    for est in (mean, inst):
        est.analyse(y, mask)
    np.testing.assert_array_equal(mean.state, inst.state)
    np.testing.assert_array_equal(mean.covariance, inst.covariance)


def _synthetic_period(
    rho: FloatArray, theta: FloatArray, q: float
) -> tuple[FloatArray, NDArray[np.bool_]]:
    y = observe(np.concatenate([rho, theta]), GRID, LAYOUT, q)
    return y * 1.02, np.ones(y.size, dtype=bool)


# --- reductions and references ----------------------------------------------------------------


def test_forecast_mean_is_the_ctm_and_open_loop_ignores_data() -> None:
    rho0 = _queue_state()
    ekf = EKFEstimator(GRID, UE, LAYOUT, CONFIG, rho0)
    ol = OpenLoopEstimator(GRID, UE, LAYOUT, CONFIG, rho0)
    rho = rho0.copy()
    for q in (0.5, np.nan, 0.3):  # NaN inflow: persistence of the last one
        for est in (ekf, ol):
            est.forecast(q)
        rho = ctm_step(rho, UE, GRID, 0.5 if np.isnan(q) else q)
    np.testing.assert_array_equal(ekf.densities, rho)
    np.testing.assert_array_equal(ol.densities, rho)
    y, mask = _synthetic_period(rho0, TRUE, 0.3)
    ol.analyse(y, mask)
    np.testing.assert_array_equal(ol.densities, rho)
    np.testing.assert_array_equal(ol.theta, UE)
    assert np.isnan(ol.density_sd).all() and np.isnan(ol.covariance).all()
    assert ekf.time_s == ol.time_s == 9.0


def test_free_flow_ekf_with_frozen_parameters_equals_linear_kalman_filter() -> None:
    """All free flow, θ known: the CTM and h are linear in ρ, so the EKF is a plain KF."""
    cfg = dataclasses.replace(
        INSTANT,
        v_fr_init_sd_mps=0.0,
        rho_cr_init_sd_vpm=0.0,
        v_fr_walk_sd_mps=0.0,
        rho_cr_walk_sd_vpm=0.0,
    )
    n, m, v, c, q = GRID.n_cells, LAYOUT.n_loops, TRUE[0], GRID.dt_dx, 1000.0 * VEH_H
    rng = np.random.default_rng(11)
    rho0 = rng.uniform(5, 15, n) * VEH_KM
    ekf = EKFEstimator(GRID, TRUE, LAYOUT, cfg, rho0)
    # Plain KF: ρ' = Aρ + B·q with A = (1 − c·v)I + c·v·(subdiagonal), B = c·e_0.
    a = (1 - c * v) * np.eye(n) + c * v * np.eye(n, k=-1)
    b = LAYOUT.boundary_index
    h = np.zeros((2 * m, n))
    h[np.arange(1, m), b[1:] - 1] = v  # flow at boundary b ≥ 1: v·ρ_(b−1)
    h[m + np.arange(m), LAYOUT.occupancy_cell(n)] = LAYOUT.l_eff_m
    keep = LAYOUT.assimilated
    kf = KalmanFilter(dim_x=n, dim_z=int(keep.sum()))
    kf.x, kf.P, kf.F, kf.H = rho0.copy(), np.eye(n) * cfg.density_init_sd_vpm**2, a, h[keep]
    kf.Q = np.eye(n) * cfg.density_process_sd_vpm**2
    kf.R = np.diag(cfg.measurement_noise_diag(m)[keep])
    kf.B = np.zeros((n, 1))
    kf.B[0, 0] = c
    truth = np.full(n, q / v)
    for _ in range(8):
        for _ in range(PER):
            ekf.forecast(q)
            kf.predict(u=np.array([q]))
        y = h @ truth + rng.normal(0, 0.3, 2 * m) * np.sqrt(cfg.measurement_noise_diag(m))
        ekf.analyse(y, np.ones(2 * m, dtype=bool))
        kf.update(y[keep])
        assert (ekf.densities < 0.8 * TRUE[2]).all()  # still free flow everywhere
    np.testing.assert_allclose(ekf.densities, kf.x, rtol=1e-9)
    p = ekf.covariance
    _assert_cov_close(p[:n, :n], kf.P, 1e-9)
    assert np.abs(p[n:, :]).max() == 0.0 and (ekf.theta == TRUE).all()


def test_free_flow_period_mean_ekf_equals_kalman_filter_on_the_augmented_state() -> None:
    """Period-mean h, all free flow, θ known: the EKF is a plain KF on z = [ρ, D], D the mean
    loop outputs of the period (reset after each analysis), with the occupancy R taken from
    the predicted D (the default, occupancy-dependent R)."""
    cfg = dataclasses.replace(
        CONFIG,
        v_fr_init_sd_mps=0.0,
        rho_cr_init_sd_vpm=0.0,
        v_fr_walk_sd_mps=0.0,
        rho_cr_walk_sd_vpm=0.0,
    )
    assert cfg.observation == "period-mean" and cfg.occupancy_sd_rel > 0
    n, m, v, c, q = GRID.n_cells, LAYOUT.n_loops, TRUE[0], GRID.dt_dx, 1000.0 * VEH_H
    rng = np.random.default_rng(12)
    rho0 = rng.uniform(5, 15, n) * VEH_KM
    ekf = EKFEstimator(GRID, TRUE, LAYOUT, cfg, rho0)
    a = (1 - c * v) * np.eye(n) + c * v * np.eye(n, k=-1)
    b_in = np.zeros(n)
    b_in[0] = c
    b = LAYOUT.boundary_index
    h_flow = np.zeros((m, n))
    h_flow[np.arange(1, m), b[1:] - 1] = v  # boundary 0: the inflow itself
    h_occ = np.zeros((m, n))
    h_occ[np.arange(m), LAYOUT.occupancy_cell(n)] = LAYOUT.l_eff_m
    # z' = F z + B q: flows of the state before the step, occupancies of the state after it
    dim = n + 2 * m
    f_aug = np.eye(dim)
    f_aug[:n, :n] = a
    f_aug[n : n + m, :n] = h_flow / PER
    f_aug[n + m :, :n] = h_occ @ a / PER
    b_aug = np.concatenate([b_in, np.eye(m)[0] / PER, h_occ @ b_in / PER])
    g = np.vstack([np.eye(n), np.zeros((m, n)), h_occ / PER])
    keep = LAYOUT.assimilated
    kf = KalmanFilter(dim_x=dim, dim_z=int(keep.sum()))
    kf.F, kf.B = f_aug, b_aug[:, None]
    kf.Q = g @ g.T * cfg.density_process_sd_vpm**2
    kf.H = np.eye(dim)[n:][keep]
    kf.x = np.concatenate([rho0, np.zeros(2 * m)])
    kf.P = np.zeros((dim, dim))
    kf.P[:n, :n] = np.eye(n) * cfg.density_init_sd_vpm**2
    truth = np.full(n, q / v)
    y_true = np.concatenate([np.r_[q, v * truth[b[1:] - 1]], h_occ @ truth])
    for _ in range(8):
        for _ in range(PER):
            ekf.forecast(q)
            kf.predict(u=np.array([q]))
        y = y_true + rng.normal(0, 0.3, 2 * m) * np.sqrt(cfg.measurement_noise_diag(m))
        np.testing.assert_allclose(ekf.predicted_observation()[0], kf.x[n:], rtol=1e-9)
        ekf.analyse(y, np.ones(2 * m, dtype=bool))
        kf.update(y[keep], R=np.diag(cfg.measurement_noise_diag(m, kf.x[n + m :])[keep]))
        kf.x[n:] = 0.0  # a new period
        kf.P[n:, :] = 0.0
        kf.P[:, n:] = 0.0
        assert (ekf.densities < 0.8 * TRUE[2]).all()  # still free flow everywhere
    np.testing.assert_allclose(ekf.densities, kf.x[:n], rtol=1e-9)
    p = ekf.covariance
    _assert_cov_close(p[:n, :n], kf.P[:n, :n], 1e-9)
    assert np.abs(p[n:, :]).max() == 0.0 and (ekf.theta == TRUE).all()


class _CTMFilterpyEKF(ExtendedKalmanFilter):
    """filterpy's EKF with the CTM as the nonlinear state transition."""

    inflow = 0.0
    x: FloatArray

    def predict_x(self, u: object = 0) -> None:
        n = GRID.n_cells
        x = self.x
        self.x = np.concatenate([ctm_step(x[:n], x[n:], GRID, self.inflow), x[n:]])


def test_ekf_equals_filterpy_extended_kalman_filter_on_a_nonlinear_case() -> None:
    """Queue at the sag, joint parameter estimation: same x and P as filterpy (Joseph form)."""
    cfg = INSTANT
    n, m = GRID.n_cells, LAYOUT.n_loops
    rho0 = _queue_state()
    theta0 = np.array([26.0, 22.0 * VEH_KM, 17.0 * VEH_KM])
    ours = EKFEstimator(GRID, theta0, LAYOUT, cfg, rho0)
    ref = _CTMFilterpyEKF(dim_x=n + 3, dim_z=2 * m)
    ref.x = np.concatenate([rho0, theta0])
    ref.P = cfg.initial_covariance(n)
    ref.Q = np.diag(cfg.process_noise_diag(GRID))
    r_diag = cfg.measurement_noise_diag(m)
    rng = np.random.default_rng(2)
    truth = _queue_state()
    q = 0.55
    for period in range(6):
        for _ in range(PER):
            ref.F = ctm_jacobian(ref.x[:n], ref.x[n:], GRID, q)
            ref.inflow = q
            ref.predict()
            ours.forecast(q)
            truth = ctm_step(truth, TRUE, GRID, q)
        y = observe(np.concatenate([truth, TRUE]), GRID, LAYOUT, q)
        y = y + rng.normal(0, 1, 2 * m) * np.sqrt(r_diag)
        mask = np.ones(2 * m, dtype=bool)
        mask[[7, m + 3]] = period % 2 == 0  # drop a flow and an occupancy every other period
        use = mask & LAYOUT.assimilated
        ours.analyse(y, mask)
        ref.update(
            y[use],
            lambda x, u=use: observe_jacobian(x, GRID, LAYOUT, q)[u],
            lambda x, u=use: observe(x, GRID, LAYOUT, q)[u],
            R=np.diag(r_diag[use]),
        )
        assert np.all((ref.x[:n] > 0) & (ref.x[:n] < RHO_JAM))  # no clamping involved
        # the normalised innovation squared: filterpy's residual y and its S
        nis = float(ref.y @ np.linalg.solve(ref.S, ref.y)) / ref.y.size
        assert ours.nis_per_measurement[-1] == pytest.approx(nis, rel=1e-8)
    np.testing.assert_allclose(ours.state, ref.x, rtol=1e-9)
    _assert_cov_close(ours.covariance, ref.P, 1e-9)
    assert abs(ours.theta[0] - theta0[0]) > 0.05  # the parameters did move
    assert len(ours.nis_per_measurement) == 6


class _PeriodMeanFilterpyEKF(ExtendedKalmanFilter):
    """filterpy's EKF on z = [x, D]: the CTM moves x, D adds the loop outputs / N."""

    inflow = 0.0
    x: FloatArray

    def predict_x(self, u: object = 0) -> None:
        n, m = GRID.n_cells, LAYOUT.n_loops
        x = self.x[: n + 3]
        f = fluxes(x[:n], x[n:], GRID, self.inflow)
        rho = x[:n] + GRID.dt_dx * (f[:-1] - f[1:])
        d = self.x[n + 3 :].copy()
        d[:m] += f[LAYOUT.boundary_index] / PER
        d[m:] += LAYOUT.l_eff_m * rho[LAYOUT.occupancy_cell(n)] / PER
        self.x = np.concatenate([rho, x[n:], d])


def test_period_mean_ekf_equals_filterpy_ekf_on_the_augmented_state() -> None:
    """Queue at the sag, joint parameter estimation, period-mean h and the occupancy-dependent
    R: our x and P equal filterpy's EKF on z = [x, D] (D reset after each analysis)."""
    cfg = dataclasses.replace(CONFIG, density_process_sd_vpm=1.0 * VEH_KM)
    n, m = GRID.n_cells, LAYOUT.n_loops
    dim = n + 3
    rho0 = _queue_state()
    theta0 = np.array([26.0, 22.0 * VEH_KM, 17.0 * VEH_KM])
    ours = EKFEstimator(GRID, theta0, LAYOUT, cfg, rho0)
    ref = _PeriodMeanFilterpyEKF(dim_x=dim + 2 * m, dim_z=2 * m)
    ref.x = np.concatenate([rho0, theta0, np.zeros(2 * m)])
    ref.P = np.zeros((dim + 2 * m,) * 2)
    ref.P[:dim, :dim] = cfg.initial_covariance(n)
    h_occ = observe_jacobian(ref.x[:dim], GRID, LAYOUT, 0.0)[m:]  # constant rows
    g = np.vstack([np.eye(dim), np.zeros((m, dim)), h_occ / PER])
    ref.Q = g @ np.diag(cfg.process_noise_diag(GRID)) @ g.T
    rng = np.random.default_rng(2)
    truth = _queue_state()
    q = 0.55
    for period in range(6):
        y = observe_period_mean(np.concatenate([truth, TRUE]), GRID, LAYOUT, q, PER)
        for _ in range(PER):
            x = ref.x[:dim]
            f = ctm_jacobian(x[:n], x[n:], GRID, q)
            ref.F = np.eye(dim + 2 * m)
            ref.F[:dim, :dim] = f
            ref.F[dim : dim + m, :dim] = observe_jacobian(x, GRID, LAYOUT, q)[:m] / PER
            ref.F[dim + m :, :dim] = h_occ @ f / PER
            ref.inflow = q
            ref.predict()
            ours.forecast(q)
            truth = ctm_step(truth, TRUE, GRID, q)
        y = y + rng.normal(0, 1, 2 * m) * np.sqrt(cfg.measurement_noise_diag(m, y[m:]))
        mask = np.ones(2 * m, dtype=bool)
        mask[[7, m + 3]] = period % 2 == 0  # drop a flow and an occupancy every other period
        use = mask & LAYOUT.assimilated
        ours.analyse(y, mask)
        r = cfg.measurement_noise_diag(m, ref.x[dim + m :])
        ref.update(
            y[use],
            lambda z, u=use: np.eye(dim + 2 * m)[dim:][u],
            lambda z, u=use: z[dim:][u],
            R=np.diag(r[use]),
        )
        ref.x[dim:] = 0.0  # a new period
        ref.P[dim:, :] = 0.0
        ref.P[:, dim:] = 0.0
        assert np.all((ref.x[:n] > 0) & (ref.x[:n] < RHO_JAM))  # no clamping involved
    np.testing.assert_allclose(ours.state, ref.x[:dim], rtol=1e-9)
    _assert_cov_close(ours.covariance, ref.P[:dim, :dim], 1e-9)
    assert abs(ours.theta[0] - theta0[0]) > 0.05  # the parameters did move


# --- missing measurements ---------------------------------------------------------------------


def _prior(layout: LoopLayout) -> EKFEstimator:
    est = EKFEstimator(GRID, UE, layout, CONFIG, _queue_state())
    for _ in range(PER):
        est.forecast(0.5)
    return est


def test_missing_loop_equals_loop_removed_from_layout() -> None:
    full = LAYOUT
    without = LoopLayout(np.delete(full.boundary_index, 10), full.l_eff_m)  # no loop at 5000 m
    m = full.n_loops
    y, _ = _synthetic_period(_queue_state(), TRUE, 0.5)
    y_without = np.delete(y, [10, m + 10])
    ref = _prior(without)
    ref.analyse(y_without, np.ones(y_without.size, dtype=bool))

    dropout = _prior(full)
    mask = np.ones(2 * m, dtype=bool)
    mask[[10, m + 10]] = False
    dropout.analyse(y, mask)
    y_nan = y.copy()
    y_nan[[10, m + 10]] = np.nan
    nan = _prior(full)
    nan.analyse(y_nan, np.ones(2 * m, dtype=bool))
    for est in (dropout, nan):
        np.testing.assert_allclose(est.state, ref.state, rtol=1e-12)
        np.testing.assert_allclose(est.covariance, ref.covariance, rtol=0, atol=1e-18)
    fed_as_zero = _prior(full)
    y_zero = y.copy()
    y_zero[[10, m + 10]] = 0.0
    fed_as_zero.analyse(y_zero, np.ones(2 * m, dtype=bool))
    assert np.abs(fed_as_zero.densities - ref.densities).max() > 1e-3  # ≥ 1 veh/km: not ignored


def test_all_missing_skips_the_analysis() -> None:
    est = _prior(LAYOUT)
    x, p = est.state, est.covariance
    y = np.full(2 * LAYOUT.n_loops, np.nan)
    est.analyse(y, np.ones(y.size, dtype=bool))
    y[0] = 0.5  # only the entrance flow: never assimilated
    est.analyse(y, np.ones(y.size, dtype=bool))
    np.testing.assert_array_equal(est.state, x)
    np.testing.assert_array_equal(est.covariance, p)
    assert est.n_analyses == 0
    with pytest.raises(ValueError, match="2 × 21 loops"):
        est.analyse(y[:-1], np.ones(y.size - 1, dtype=bool))


# --- configuration and registry ---------------------------------------------------------------


def test_config_from_scenario_in_si_units() -> None:
    c = CONFIG
    assert (c.flow_sd_vps, c.occupancy_sd, c.occupancy_sd_rel) == (150 / 3600, 0.01, 0.2)
    assert (c.density_process_sd_vpm, c.density_init_sd_vpm) == (0.002, 0.005)
    assert (c.v_fr_walk_sd_mps, c.rho_cr_walk_sd_vpm) == (0.1, 0.0001)
    assert (c.v_fr_init_sd_mps, c.rho_cr_init_sd_vpm) == (1.5, 0.0025)
    assert (c.v_fr_min_mps, c.v_fr_max_mps) == (15.0, 33.3)
    assert (c.rho_cr_min_vpm, c.rho_cr_max_vpm) == (0.01, 0.04)
    assert (c.observation_period_s, c.observation) == (60.0, "period-mean")
    s = Scenario().replace({"detectors.period_s": 30.0, "estimation.occupancy_sd_pct": 2.0})
    assert EstimationConfig.from_scenario(s).observation_period_s == 30.0
    assert EstimationConfig.from_scenario(s).occupancy_sd == 0.02


def test_config_noise_matrices() -> None:
    cfg = CONFIG
    q = cfg.process_noise_diag(GRID)
    np.testing.assert_allclose(q[:100], (2.0 * VEH_KM) ** 2, rtol=1e-15)
    np.testing.assert_allclose(q[100:], np.array([0.1, 1e-4, 1e-4]) ** 2 * 3.0 / 60.0, rtol=1e-12)
    r = cfg.measurement_noise_diag(21)
    assert r[0] == pytest.approx((150.0 / 3600.0) ** 2) and r[-1] == pytest.approx(0.01**2)
    # occupancy sd grows with the predicted occupancy: sqrt(1 % ² + (0.2 · o)²)
    occ = np.zeros(21)
    occ[[3, 4]] = [0.25, -0.1]  # a standing queue (25 %); a negative prediction counts as 0
    r_occ = cfg.measurement_noise_diag(21, occ)
    np.testing.assert_array_equal(r_occ[:21], r[:21])
    assert r_occ[21 + 3] == pytest.approx(0.01**2 + (0.2 * 0.25) ** 2, rel=1e-12)
    np.testing.assert_array_equal(np.delete(r_occ, 21 + 3), np.delete(r, 21 + 3))
    assert cfg.observation == "period-mean"
    # the scenario's fields are validated with the scenario, the two others here
    with pytest.raises(
        ScenarioError, match=r"estimation\.flow_sd_veh_h = 0\.0: must be in \(0, 3600\]"
    ):
        Scenario().replace({"estimation.flow_sd_veh_h": 0.0})
    with pytest.raises(ScenarioError, match=r"estimation\.v_fr_walk_sd_mps = -0\.1"):
        Scenario().replace({"estimation.v_fr_walk_sd_mps": -0.1})
    with pytest.raises(ValueError, match=r"estimation\.occupancy_sd_rel"):
        dataclasses.replace(cfg, occupancy_sd_rel=-0.1)
    with pytest.raises(ValueError, match=r"estimation\.observation"):
        dataclasses.replace(cfg, observation="smoothed")  # type: ignore[arg-type]


def test_estimator_guards() -> None:
    cfg = CONFIG
    # the CFL condition and θ_0 inside the bounds are the scenario's (validated once, there)
    with pytest.raises(ScenarioError, match=r"estimation\.v_fr_max_mps = 40\.0: .*CFL"):
        Scenario().replace({"estimation.v_fr_max_mps": 40.0})
    with pytest.raises(ScenarioError, match=r"ctm\.v_fr_mps = 35\.0: must be in \[estimation"):
        Scenario().replace({"ctm.v_fr_mps": 35.0})
    with pytest.raises(ValueError, match=r"estimation\.method"):
        make_estimator("ukf", GRID, TRUE, LAYOUT, cfg)
    assert set(BUILTIN_ESTIMATORS) == {"ekf", "enkf", "open-loop"}
    assert isinstance(make_estimator("ekf", GRID, TRUE, LAYOUT, cfg), EKFEstimator)
    assert isinstance(make_estimator("open-loop", GRID, TRUE, LAYOUT, cfg), OpenLoopEstimator)


def test_bench_estimator_reports_timings() -> None:
    out = bench_estimator(n_cells=20, periods=3)
    assert out["n_cells"] == 20 and out["forecasts_per_period"] == 20
    for key in ("forecast_ms", "analysis_ms", "period_ms", "dense_forecast_ms"):
        assert 0.0 < out[key] < 1e3
    assert out["period_ms"] >= 20 * 0.5 * out["forecast_ms"]


# --- twin experiment --------------------------------------------------------------------------

PERIODS = 120  # 2 h
DATA_FLOW_SD = 100.0 * VEH_H  # synthetic noise: half the filter's R (which also covers the
DATA_OCC_SD = 0.0075  # representation error of 60-s means vs the instantaneous h)


@cache
def _twin_truth() -> tuple[tuple[FloatArray, ...], tuple[FloatArray, ...]]:
    """CTM truth with θ = TRUE; 1200 veh/h, 2000 veh/h for 40 min, 1100 veh/h (± 50 veh/h per
    minute). Loop data: 60-s means of the boundary fluxes and of L·ρ plus Gaussian noise."""
    rng = np.random.default_rng(20240601)
    rho = np.zeros(GRID.n_cells)
    b, cell, m = LAYOUT.boundary_index, LAYOUT.occupancy_cell(GRID.n_cells), LAYOUT.n_loops
    data, truth = [], []
    for k in range(PERIODS):
        q = (1200.0 if k < 10 else 2000.0 if k < 50 else 1100.0) * VEH_H + rng.normal(0, 50) * VEH_H
        flow, occ = np.zeros(m), np.zeros(m)
        for _ in range(PER):
            flow += fluxes(rho, TRUE, GRID, q)[b] / PER
            rho = ctm_step(rho, TRUE, GRID, q)
            occ += LAYOUT.l_eff_m * rho[cell] / PER
        y = np.concatenate(
            [flow + rng.normal(0, DATA_FLOW_SD, m), occ + rng.normal(0, DATA_OCC_SD, m)]
        )
        data.append(np.maximum(y, 0.0))
        truth.append(rho.copy())
    return tuple(data), tuple(truth)


def _twin_run(method: str, theta0: FloatArray) -> tuple[float, FloatArray, list[float]]:
    data, truth = _twin_truth()
    est = make_estimator(method, GRID, theta0, LAYOUT, CONFIG)
    sq, thetas, min_eig = [], [], []
    mask = np.ones(2 * LAYOUT.n_loops, dtype=bool)
    for y, rho in zip(data, truth, strict=True):
        for _ in range(PER):
            est.forecast(y[0])  # entrance loop of this period = inflow
        est.analyse(y, mask)
        if method == "ekf":
            p = est.covariance
            assert np.array_equal(p, p.T)
            np.linalg.cholesky(p)
            min_eig.append(float(np.linalg.eigvalsh(p)[0]))
        sq.append(np.mean((est.densities - rho) ** 2))
        thetas.append(est.theta)
    return float(np.sqrt(np.mean(sq))) / VEH_KM, np.array(thetas), min_eig


def test_twin_truth_has_a_sag_queue() -> None:
    _, truth = _twin_truth()
    congested = [np.flatnonzero(r > 35.0 * VEH_KM) for r in truth]
    assert all(c.size == 0 for c in congested[:12])
    head = GRID.sag_from_cell - 1  # the queue head: the last normal cell before the sag cells
    assert all(c.size > 0 and c.max() == head for c in congested[20:65])
    assert min(c.min() for c in congested if c.size) * 100.0 < 4_000.0  # tail beyond 4 km
    assert all(c.size == 0 for c in congested[80:])


@pytest.mark.parametrize("case", ["UE", "OE"])
def test_twin_experiment_ekf_recovers_parameters_open_loop_does_not(case: str) -> None:
    theta0 = UE if case == "UE" else OE
    rmse_ekf, th, min_eig = _twin_run("ekf", theta0)
    rmse_ol, th_ol, _ = _twin_run("open-loop", theta0)
    v = th[:, 0]
    assert abs(v[-1] - 27.0) < 0.5  # final v_fr
    assert abs(v[90:].mean() - 27.0) < 0.5  # mean over the last 30 min
    sag = th[:, 2] / VEH_KM
    assert np.all(np.abs(sag[30:65] - 18.0) < 1.5)  # at every analysis while the sag is congested
    assert rmse_ekf < 3.0  # veh/km
    assert rmse_ol > 3.0 * rmse_ekf
    np.testing.assert_array_equal(th_ol[-1], theta0)
    assert min(min_eig) > 0.0
