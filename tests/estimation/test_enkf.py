"""The ensemble Kalman filter (estimation/enkf.py): the Kalman filter in the limit, its seed,
missing data, the bounds, and the joint parameter estimation on the twin experiment."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from numpy.typing import NDArray

from jadsumo.estimation.base import Estimator
from jadsumo.estimation.config import EstimationConfig
from jadsumo.estimation.ctm import CTMGrid
from jadsumo.estimation.ekf import EKFEstimator
from jadsumo.estimation.enkf import EnKFEstimator
from jadsumo.estimation.observation import LoopLayout
from jadsumo.estimation.periodic import PeriodicEstimation
from jadsumo.scenario.loading import load_scenario
from jadsumo.scenario.schema import Scenario
from jadsumo.units import VEH_KM
from tests.estimation.test_ekf import _twin_run

FloatArray = NDArray[np.float64]

# a 2-km road in free flow with θ known (zero sd, no random walk): the CTM is linear in ρ
# (every cell below critical, f_0 = the inflow), the loops are linear, so the EKF is the
# Kalman filter (its period-mean analysis is exact for a linear model) and the EnKF must
# tend to it as the ensemble grows
SMALL = CTMGrid(100.0, 20, 3.0, 15, 142.9 * VEH_KM, (27.0, 23.0 * VEH_KM, 18.0 * VEH_KM))
SMALL_LOOPS = LoopLayout.every(SMALL, 500.0, 4.0)
LINEAR = dataclasses.replace(
    EstimationConfig.from_scenario(Scenario()),
    density_init_sd_vpm=1.0 * VEH_KM,
    density_process_sd_vpm=0.3 * VEH_KM,
    v_fr_init_sd_mps=0.0,
    rho_cr_init_sd_vpm=0.0,
    v_fr_walk_sd_mps=0.0,
    rho_cr_walk_sd_vpm=0.0,
    occupancy_sd_rel=0.0,  # R constant: the same for every member and the EKF
)
RHO0 = np.linspace(10.0, 14.0, SMALL.n_cells) * VEH_KM  # 5+ sd from 0 and from ρ_cr
THETA = np.array(SMALL.theta_ini)
M = SMALL_LOOPS.n_loops
INFLOW = 0.33  # veh/s, ≈ 1190 veh/h: free flow


def _data(seed: int = 5, periods: int = 2) -> list[FloatArray]:
    rng = np.random.default_rng(seed)
    mean = np.concatenate([np.full(M, INFLOW), np.full(M, 0.048)])
    return [mean + rng.normal(0.0, [0.04] * M + [0.01] * M) for _ in range(periods)]


def _feed(est: Estimator, data: list[FloatArray], mask: NDArray[np.bool_] | None = None) -> None:
    for y in data:
        for _ in range(5):
            est.forecast(INFLOW)
        est.analyse(y, np.ones(2 * M, dtype=bool) if mask is None else mask)


def _enkf(n: int, seed: int = 1, config: EstimationConfig = LINEAR) -> EnKFEstimator:
    cfg = dataclasses.replace(config, ensemble_size=n, seed=seed)
    return EnKFEstimator(SMALL, THETA, SMALL_LOOPS, cfg, RHO0)


def test_enkf_tends_to_the_kalman_filter_as_the_ensemble_grows() -> None:
    """Mean and covariance of the densities after two periods against the Kalman filter's, at
    seed 1: the largest mean error over the cells in units of the KF's sd, the largest
    covariance error in units of its largest sd_i·sd_j. Measured: 50 members 0.39 / 0.44,
    2 000 members 0.062 / 0.049 (sampling error falls like 1/sqrt(N)); the bounds leave
    room for another seed."""
    data = _data()
    kf = EKFEstimator(SMALL, THETA, SMALL_LOOPS, LINEAR, RHO0)
    _feed(kf, data)
    p = kf.covariance[: SMALL.n_cells, : SMALL.n_cells]
    sd = np.sqrt(np.diag(p))
    errors = {}
    for n in (50, 2000):
        en = _enkf(n)
        _feed(en, data)
        assert en.members[:, : SMALL.n_cells].min() > 0.0  # no clamping: still linear
        mean_err = np.max(np.abs(en.densities - kf.densities) / sd)
        cov_err = np.max(np.abs(en.covariance[: SMALL.n_cells, : SMALL.n_cells] - p))
        errors[n] = (mean_err, cov_err / np.max(np.outer(sd, sd)))
        np.testing.assert_allclose(en.theta, THETA, rtol=0, atol=1e-9)  # θ known: unchanged
    assert errors[2000][0] < 0.2 and errors[2000][1] < 0.15, errors
    assert errors[2000][0] < errors[50][0] / 2 and errors[2000][1] < errors[50][1] / 2, errors


def test_enkf_is_reproducible_by_its_seed_and_leaves_numpys_global_generator_alone() -> None:
    np.random.seed(123)  # noqa: NPY002
    before = np.random.get_state()[1].copy()  # noqa: NPY002
    a, b, c = _enkf(30, seed=7), _enkf(30, seed=7), _enkf(30, seed=8)
    for est in (a, b, c):
        _feed(est, _data())
    np.testing.assert_array_equal(a.members, b.members)
    np.testing.assert_array_equal(a.covariance, b.covariance)
    assert not np.array_equal(a.members, c.members)
    np.testing.assert_array_equal(np.random.get_state()[1], before)  # noqa: NPY002


def test_enkf_leaves_out_missing_loop_data() -> None:
    """NaN or masked entries are left out exactly (a NaN gives what the mask gives); with none
    left the analysis is skipped; a NaN inflow repeats the last."""
    data = _data(periods=1)
    holes = [y.copy() for y in data]
    holes[0][[2, M + 3]] = np.nan
    mask = np.ones(2 * M, dtype=bool)
    mask[[2, M + 3]] = False
    a, b = _enkf(20), _enkf(20)
    _feed(a, holes)
    _feed(b, data, mask)
    np.testing.assert_array_equal(a.members, b.members)
    assert a.last_innovation.size == int(SMALL_LOOPS.assimilated.sum()) - 2
    c = _enkf(20)
    for _ in range(5):
        c.forecast(INFLOW)
    before = c.members
    c.analyse(np.full(2 * M, np.nan), np.ones(2 * M, dtype=bool))
    np.testing.assert_array_equal(c.members, before)
    assert c.n_analyses == 0
    d, e = _enkf(20), _enkf(20)
    d.forecast(INFLOW), e.forecast(INFLOW)
    d.forecast(np.nan), e.forecast(INFLOW)
    np.testing.assert_array_equal(d.members, e.members)


@pytest.mark.slow
def test_enkf_estimates_state_and_parameters_on_the_twin_experiment() -> None:
    """The CTM twin experiment of test_ekf.py (2 h, sag queue), from the UE parameters
    (v_fr 30 m/s against 27): the EnKF's density RMSE is far below the open loop's, v_fr moves
    to the truth, every member stays inside the bounds. Measured (50 members, seed 0): RMSE
    2.7 veh/km (EKF 1.3, open loop 10.9), final v_fr 26.0 m/s."""
    ue = np.array([30.0, 23.0 * VEH_KM, 18.0 * VEH_KM])
    rmse, thetas, _ = _twin_run("enkf", ue)
    rmse_ol, _, _ = _twin_run("open-loop", ue)
    assert rmse < 0.4 * rmse_ol
    assert abs(thetas[-1][0] - 27.0) < 1.5
    cfg = EstimationConfig.from_scenario(Scenario())
    assert np.all((thetas >= cfg.lower) & (thetas <= cfg.upper))


def test_periodic_estimation_builds_the_enkf_from_the_scenario() -> None:
    s = load_scenario("default", ["estimation.method='enkf'", "estimation.ensemble_size=12"])
    est = PeriodicEstimation(s)
    assert isinstance(est.estimator, EnKFEstimator)
    assert est.estimator.members.shape == (12, est.grid.n_cells + 3)
    m = est.layout.n_loops
    est.period(60.0, np.full(m, 1200.0), np.full(m, 5.0))
    est.period(120.0, np.full(m, np.nan), np.full(m, np.nan))  # a dead period: skipped
    assert est.estimator.n_analyses == 1 and len(est.records) == 2
    assert np.all(np.isfinite(est.estimator.covariance))


def test_the_batched_forecast_is_filterpys_predict_member_by_member() -> None:
    """Without process noise, one forecast of the whole ensemble equals filterpy's own
    ``predict`` (``fx`` member by member) to the bit, on a congested start with varied θ so
    that every branch of the fluxes (sending, receiving, the sag cells) is taken; the loop sums
    D too. With noise, the members' deviation from the noise-free step has the sd of Q."""
    cfg = dataclasses.replace(LINEAR, ensemble_size=40, v_fr_init_sd_mps=2.0,
                              rho_cr_init_sd_vpm=2.0 * VEH_KM)  # fmt: skip
    rho0 = np.concatenate([np.full(10, 15.0), np.full(10, 60.0)]) * VEH_KM
    a = EnKFEstimator(SMALL, THETA, SMALL_LOOPS, cfg, rho0)
    b = EnKFEstimator(SMALL, THETA, SMALL_LOOPS, cfg, rho0)
    np.testing.assert_array_equal(a.filter.sigmas, b.filter.sigmas)
    for est in (a, b):
        est._q_sd = np.zeros_like(est._q_sd)
        est.filter.Q = np.zeros_like(est.filter.Q)
    for _ in range(3):
        a.forecast(INFLOW)
        b._inflow_or_last(INFLOW)
        with b._own_rng():
            b.filter.predict()  # filterpy: each member's fx, then N(0, 0)
        b._n_acc += 1
        b._clamp()
        np.testing.assert_array_equal(a.filter.sigmas, b.filter.sigmas)
    assert np.ptp(a.filter.sigmas[:, SMALL.n_cells + 3 :], axis=0).max() > 0  # D accumulates
    noisy = EnKFEstimator(SMALL, THETA, SMALL_LOOPS, cfg, rho0 + 0.0)
    quiet = EnKFEstimator(SMALL, THETA, SMALL_LOOPS, cfg, rho0 + 0.0)
    quiet._q_sd = np.zeros_like(quiet._q_sd)
    noisy.forecast(INFLOW)
    quiet.forecast(INFLOW)
    n = SMALL.n_cells
    dev = (noisy.filter.sigmas - quiet.filter.sigmas)[:, :n] / noisy._q_sd[:n]
    assert abs(dev.std() - 1.0) < 0.05, dev.std()  # 800 draws: sd of the sd ≈ 0.025
    assert np.all(noisy.filter.sigmas[:, n + 3 :] == quiet.filter.sigmas[:, n + 3 :])
