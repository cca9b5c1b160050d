"""The loops' cumulative counts as an observation (``estimation.count_sd_veh``): the linear
analysis is the Kalman filter's, and on a CTM truth it keeps the vehicles between two loops
where the loops counted them, which the flow-and-occupancy EKF does not."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from jadsumo.estimation.config import EstimationConfig
from jadsumo.estimation.ctm import CTMGrid, ctm_step, fluxes
from jadsumo.estimation.ekf import EKFEstimator
from jadsumo.estimation.observation import LoopLayout
from jadsumo.estimation.periodic import PeriodicEstimation
from jadsumo.scenario.errors import ScenarioError
from jadsumo.scenario.schema import Scenario
from jadsumo.units import VEH_H, VEH_KM


def test_the_linear_analysis_is_the_kalman_filters_update() -> None:
    grid = CTMGrid.from_scenario(Scenario())
    layout = LoopLayout.every(grid, 500.0, l_eff_m=4.0)
    est = EKFEstimator(grid, grid.theta_ini, layout, EstimationConfig.from_scenario(Scenario()))
    rng = np.random.default_rng(7)
    n = grid.n_cells + 3
    a = rng.normal(size=(n, n)) * 1e-3
    p = a @ a.T + np.eye(n) * 1e-6
    x = np.concatenate([np.full(grid.n_cells, 30.0 * VEH_KM), grid.theta_ini])
    est._x, est._p = x.copy(), p.copy()  # a state and covariance to update (white box)
    h = np.zeros((3, n))
    h[0, 0:5], h[1, 5:10], h[2, 90:95] = 100.0, 100.0, 100.0
    z = h @ x + np.array([0.4, -0.3, 0.2])  # innovations small enough for no clamp to act
    r = np.array([0.25, 0.25, 1.0])
    est.analyse_linear(z, h, r)
    kf = KalmanFilter(dim_x=n, dim_z=3)
    kf.x, kf.P, kf.H, kf.R = x.copy(), p.copy(), h, np.diag(r)
    kf.update(z)
    np.testing.assert_allclose(est.state, kf.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(est.covariance, kf.P, rtol=0, atol=1e-15)
    est.analyse_linear(np.zeros(0), np.zeros((0, n)), np.zeros(0))  # nothing to assimilate
    np.testing.assert_allclose(est.state, kf.x, rtol=0, atol=1e-12)


def _feed(count_sd: float, missing: tuple[int, int] | None = None) -> tuple:
    """A CTM truth with a sag queue (θ = the scenario's initial one, noise-free loops) fed
    through PeriodicEstimation; returns the truth's and the estimate's vehicles per loop
    section at every period, and the estimation."""
    s = Scenario().replace({"duration_s": 3600.0, "estimation.count_sd_veh": count_sd})
    est = PeriodicEstimation(s)
    grid, layout = est.grid, est.layout
    theta = np.array(grid.theta_ini) * np.array([1.0, 1.0, 1.05])  # truth: a wider sag
    b, cell = layout.boundary_index, layout.occupancy_cell(grid.n_cells)
    rho = np.zeros(grid.n_cells)
    truth, estimate = [], []
    for k in range(50):
        q = (1200.0 if k < 10 else 2100.0) * VEH_H
        flow, occ = np.zeros(len(b)), np.zeros(len(b))
        for _ in range(est.forecasts_per_period):
            flow += fluxes(rho, theta, grid, q)[b] / est.forecasts_per_period
            rho = ctm_step(rho, theta, grid, q)
            occ += layout.l_eff_m * rho[cell] / est.forecasts_per_period
        flow_veh_h, occ_pct = flow / VEH_H, occ * 100.0
        if missing is not None and k == missing[1]:
            flow_veh_h[missing[0]] = np.nan
        est.period(60.0 * (k + 1), flow_veh_h, occ_pct)
        sections = [slice(b[i], b[i + 1]) for i in range(len(b) - 1)]
        truth.append([rho[sl].sum() * grid.cell_m for sl in sections])
        estimate.append([est.estimator.densities[sl].sum() * grid.cell_m for sl in sections])
    return np.array(truth), np.array(estimate), est


def test_the_counts_keep_the_vehicles_between_two_loops_where_the_loops_counted_them() -> None:
    truth, with_counts, est = _feed(0.5)
    _, without, _ = _feed(0.0)
    assert (truth[-1] > 20.0).sum() >= 3  # the queue: 3 sections or more at ~44 veh/km
    err_with = np.abs(with_counts - truth)
    err_without = np.abs(without - truth)
    assert err_with.max() < 1.5  # vehicles, at every period and in every section
    assert err_without.max() > 3.0 * err_with.max()
    np.testing.assert_allclose(est.cumulative_veh[:-1] - est.cumulative_veh[1:],
                               truth[-1], rtol=0, atol=1e-6)  # fmt: skip


def test_a_loop_that_missed_a_period_leaves_its_two_sections_out() -> None:
    truth, got, est = _feed(0.5, missing=(8, 20))
    assert np.isnan(est.cumulative_veh[8]) and np.isfinite(est.cumulative_veh[7])
    err = np.abs(got - truth)
    others = [i for i in range(truth.shape[1]) if i not in (7, 8)]
    assert err[:, others].max() < 1.5  # the other sections are still held to their counts
    assert np.isfinite(got).all()


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"estimation.count_sd_veh": -1.0}, r"count_sd_veh = -1\.0: must be in \[0, 1000\]"),
        (
            {"estimation.count_sd_veh": 1.0, "estimation.method": "enkf"},
            r"count_sd_veh = 1\.0: needs estimation.method = 'ekf' \(got 'enkf'\)",
        ),
    ],
)
def test_bad_count_settings_are_refused(overrides: dict, message: str) -> None:
    with pytest.raises(ScenarioError, match=message):
        Scenario().replace(overrides)
