"""Traffic-state estimators on the sag CTM: the EKF-CTM (paper eqs. 7-12) and an open loop.

State x = [ρ_1 … ρ_n, v_fr, ρ_cr,nor, ρ_cr,sag] (eq. 7); the parameters follow a random walk.
Every Δt_s the estimator *forecasts* (eqs. 8-9); at the end of every observation period ΔT_m it
*analyses* the loop data (eqs. 10-12, see :mod:`jadsumo.estimation.observation` for h and
H). By default h is the **period mean** of the model's loop outputs over the period's
forecasts, matching what the loops report (60-s counts and time occupancies), rather than h(x)
at the analysis time; see :class:`EKFEstimator` for how the EKF handles a measurement of the
trajectory.

Noise levels are **proposed** defaults (assumptions; reference/models.md §4 gives the ranges):
see :class:`jadsumo.estimation.config.EstimationConfig`.

This module owns the EKF (:class:`EKFEstimator`: forecast driver, period-mean accumulation,
analysis) and :func:`bench_estimator`; the estimators by name are
:mod:`jadsumo.estimation.registry`. The settings are in :mod:`jadsumo.estimation.config`, the
:class:`~jadsumo.estimation.base.Estimator` protocol, the shared state handling and the open
loop in :mod:`jadsumo.estimation.base`, the compiled forecast in
:mod:`jadsumo.estimation.ekf_kernel`.
"""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import solve_triangular
from scipy.linalg.blas import dtrsm
from scipy.linalg.lapack import dpotrf

from jadsumo.estimation.base import CTMEstimatorBase
from jadsumo.estimation.config import EstimationConfig
from jadsumo.estimation.ctm import CTMGrid, ctm_step
from jadsumo.estimation.ctm_jacobian import bands_from_sensitivities, flux_sensitivities
from jadsumo.estimation.ekf_kernel import ekf_forecast
from jadsumo.estimation.observation import LoopLayout, ObservationModel, observe
from jadsumo.numeric import FloatArray
from jadsumo.scenario.schema import Scenario
from jadsumo.units import VEH_H, VEH_KM

__all__ = ["EKFEstimator", "bench_estimator"]


class EKFEstimator(CTMEstimatorBase):
    """EKF-CTM with joint parameter estimation (paper eqs. 7-12).

    Forecast (every Δt_s): x⁻ = f(x⁺) (sag CTM), P⁻ = F P⁺ F^T + Q with the analytic Jacobian
    F, densities clamped to [0, ρ_jam]. Analysis (end of each ΔT_m) with the usable loop data:
    gain K = C S^-1 by a Cholesky solve, x⁺ = x⁻ + K(y − ŷ), and the Joseph form
    P⁺ = P⁻ − K C^T − C K^T + K S K^T (= (I−KH)P⁻(I−KH)^T + KRK^T when C = P⁻H^T, eq. 11 in
    its numerically stable form, as filterpy), then symmetrised; densities clamped to
    [0, ρ_jam] and θ to the configured bounds. R is diagonal; its occupancy entries grow with
    the predicted occupancy (:meth:`EstimationConfig.measurement_noise_diag`).

    The prediction ŷ, the innovation covariance S − R and the cross-covariance C between the
    state and ŷ depend on the observation operator:

    * ``"instantaneous"``: ŷ = h(x⁻), C = P⁻H^T, S = H P⁻H^T + R (eqs. 10-12).
    * ``"period-mean"`` (default): ŷ = h̄ = (1/N)·Σ_j h_j, the mean over the period's N
      forecasts of the loop flows (fluxes of steps 1..N) and occupancies (after steps 1..N),
      linearised as D = ŷ + (1/N)·Σ_j H_j δx_j. During the forecasts the EKF accumulates
      C = Cov(δx, D) and S − R = Cov(D) with the recursion (A_j: the rows H_j of the outputs
      taken at step j, P_j the forecast covariance there)::

          S ← S + A_j C + (A_j C)^T + A_j P_j A_j^T,   C ← C + P_j A_j^T   (output at x_j)
          C ← F_j C                                                         (with P ← F P F^T + Q)

      This is the exact Kalman update of the end-of-period state by a measurement of the
      linearised trajectory (a linear model gives the Kalman filter on the state augmented
      with D; ``tests/estimation/test_ekf.py`` checks it against filterpy); the state, its
      parameters and the analysis times stay those of the paper. An analysis without a
      forecast since the last one falls back to the instantaneous h.

    Args:
        grid: The CTM (grid and ρ_jam, known, not estimated).
        theta0: Initial [v_fr, ρ_cr,nor, ρ_cr,sag] (the "ini" values of the paper).
        layout: Loops.
        config: Noise levels, bounds and observation operator.
        rho0: Initial densities [veh/m]; default an empty road.
        structured: Forecast with the compiled kernel that exploits F = [[tridiagonal, 3
            columns], [0, I]] (True, fast: O(n²) per step) or with dense numpy products (False;
            the reference implementation, kept for tests and benchmarks).
    """

    def __init__(
        self,
        grid: CTMGrid,
        theta0: ArrayLike,
        layout: LoopLayout,
        config: EstimationConfig,
        rho0: ArrayLike | None = None,
        *,
        structured: bool = True,
    ) -> None:
        super().__init__(grid, theta0, layout, config, rho0)
        n = grid.n_cells
        m = layout.n_loops
        self._p = config.initial_covariance(n)
        self._q = config.process_noise_diag(grid)
        self._obs = ObservationModel(grid, layout)
        self._lo = np.concatenate([np.zeros(n), config.lower])
        self._hi = np.concatenate([np.full(n, grid.rho_jam_vpm), config.upper])
        self._structured = structured
        self._period_mean = config.observation == "period-mean"
        self._loops = np.ascontiguousarray(layout.boundary_index, dtype=np.int64)
        self._cells = np.ascontiguousarray(layout.occupancy_cell(n), dtype=np.int64)
        self._sag = np.ascontiguousarray(grid.is_sag)
        self._acc_c = np.zeros((n + 3, 2 * m))
        self._acc_s = np.zeros((2 * m, 2 * m))
        self._acc_y = np.zeros(2 * m)
        self._n_acc = 0
        self.last_innovation: FloatArray = np.zeros(0)
        """y − ŷ of the used measurements at the last analysis."""
        self.nis_per_measurement: list[float] = []
        """Each analysis's normalised innovation squared over its measurements, ν^T S^-1 ν / m
        (1 on average for a filter whose covariances hold its errors; truth-free)."""

    def forecast(self, inflow_vps: float) -> None:
        """One Δt_s forecast (eqs. 8-9); a non-finite inflow repeats the last one."""
        inflow = self._inflow_or_last(inflow_vps)
        if self._structured:
            ekf_forecast(
                self._x,
                self._p,
                self._acc_c,
                self._acc_s,
                self._acc_y,
                self._q,
                inflow,
                self._sag,
                self.grid.rho_jam_vpm,
                self.grid.dt_dx,
                self._loops,
                self._cells,
                self.layout.l_eff_m,
                self._period_mean,
            )
        else:
            self._forecast_dense(inflow)
        self._n_acc += 1
        self.n_forecasts += 1

    def _forecast_dense(self, inflow: float) -> None:
        """Reference forecast with dense matrices (same result as the kernel)."""
        n = self.grid.n_cells
        m = self.layout.n_loops
        x = self._x
        sens = flux_sensitivities(x[:n], x[n:], self.grid, inflow)
        if self._period_mean:
            a = np.zeros((2 * m, n + 3))
            a[:m] = self._obs.flow_jacobian(sens)
            self._accumulate(a, np.concatenate([sens.f[self._loops], np.zeros(m)]))
        rho_next = x[:n] + self.grid.dt_dx * (sens.f[:-1] - sens.f[1:])
        f = bands_from_sensitivities(sens, self.grid).dense()
        self._p = f @ self._p @ f.T + np.diag(self._q)
        self._acc_c = f @ self._acc_c
        np.minimum(np.maximum(rho_next, 0.0), self.grid.rho_jam_vpm, out=x[:n])
        if self._period_mean:
            a = np.zeros((2 * m, n + 3))
            a[m + np.arange(m), self._cells] = self.layout.l_eff_m
            self._accumulate(a, np.concatenate([np.zeros(m), a[m:, :n] @ x[:n]]))

    def _accumulate(self, a: FloatArray, y: FloatArray) -> None:
        """D += A δx with outputs ``y``: S += A C + (A C)^T + A P A^T, C += P A^T."""
        ac = a @ self._acc_c
        self._acc_s += ac + ac.T + a @ self._p @ a.T
        self._acc_c += self._p @ a.T
        self._acc_y += y

    def _reset_accumulators(self) -> None:
        self._acc_c.fill(0.0)
        self._acc_s.fill(0.0)
        self._acc_y.fill(0.0)
        self._n_acc = 0

    def predicted_observation(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """ŷ, C = Cov(x, ŷ) and Cov(ŷ) (without R) that the next analysis would use.

        Period mean over the forecasts since the last analysis (instantaneous h(x⁻) if there
        were none, or with ``observation = "instantaneous"``).
        """
        if self._period_mean and self._n_acc > 0:
            k = float(self._n_acc)
            s = self._acc_s / (k * k)
            return self._acc_y / k, self._acc_c / k, 0.5 * (s + s.T)
        hx, h = self._obs.evaluate(self._x, self._inflow)
        c = self._p @ h.T
        return hx, c, h @ c

    def analyse(self, y: NDArray[np.float64], mask: NDArray[np.bool_]) -> None:
        """Analysis with the usable loop data (eqs. 10-12); skipped if nothing is usable.

        With S = Cov(ŷ) + R = LL^T (Cholesky), the gain K = C S^-1 comes from two triangular
        solves. The Joseph form is evaluated expanded, P − KC^T − CK^T + KSK^T = P + A + A^T
        with A = K(KS/2 − C)^T, which costs O(n²m) instead of O(n³). Either way the period's
        accumulators are reset: the next analysis averages over its own period.
        """
        ya, use = self._usable(y, mask)
        if not use.any():
            self.last_innovation = np.zeros(0)
            self._reset_accumulators()
            return
        m = self.layout.n_loops
        hx, c_full, s_full = self.predicted_observation()
        c = c_full[:, use]
        s = s_full[np.ix_(use, use)]
        s.ravel()[:: s.shape[0] + 1] += self.config.measurement_noise_diag(m, hx[m:])[use]
        chol, info = dpotrf(s, lower=1, clean=1)
        if info != 0:
            raise np.linalg.LinAlgError(f"innovation covariance not positive definite ({info})")
        k = dtrsm(1.0, chol, dtrsm(1.0, chol, c, side=1, lower=1, trans_a=1), side=1, lower=1)
        innovation = ya[use] - hx[use]
        white = solve_triangular(chol, innovation, lower=True, check_finite=False)  # L^-1 ν
        self.nis_per_measurement.append(float(white @ white) / innovation.size)
        x = self._x + k @ innovation
        a = k @ (0.5 * (k @ s) - c).T
        p = self._p + a
        p += a.T
        self._p = 0.5 * (p + p.T)
        self._x = np.clip(x, self._lo, self._hi)
        self.last_innovation = innovation
        self.n_analyses += 1
        self._reset_accumulators()

    def analyse_linear(self, z: FloatArray, h: FloatArray, r_diag: FloatArray) -> None:
        """A further analysis with a linear measurement ``z = H x + v``, ``v ~ N(0, diag(r))``
        of the whole state (``h``: shape (k, n_cells + 3)), such as the vehicles between two
        loops (:meth:`jadsumo.estimation.periodic.PeriodicEstimation.period`): the Kalman
        update with the Joseph form, then the same clamps as :meth:`analyse`."""
        if len(z) == 0:
            return
        c = self._p @ h.T
        s = h @ c + np.diag(r_diag)
        k = np.linalg.solve(s, c.T).T  # S is symmetric: K = C S^-1
        x = self._x + k @ (z - h @ self._x)
        a = np.eye(self._x.size) - k @ h
        p = a @ self._p @ a.T + (k * r_diag) @ k.T
        self._p = 0.5 * (p + p.T)
        self._x = np.clip(x, self._lo, self._hi)

    @property
    def density_sd(self) -> FloatArray:
        """Density sd [veh/m] = sqrt(diag P) of the density block."""
        return np.sqrt(np.diag(self._p)[: self.grid.n_cells])

    @property
    def theta_sd(self) -> FloatArray:
        """Parameter sd = sqrt(diag P) of the parameter block."""
        return np.sqrt(np.diag(self._p)[self.grid.n_cells :])

    @property
    def covariance(self) -> FloatArray:
        """P (a copy)."""
        return self._p.copy()


def bench_estimator(n_cells: int = 100, periods: int = 50) -> dict[str, Any]:
    """Median wall times [ms] of the EKF on a synthetic congested run (structured and dense).

    Default configuration (period-mean h). The compiled kernel is called once before timing,
    so its compilation (or loading from the cache) is not counted.

    Returns:
        ``forecast_ms``, ``analysis_ms``, ``period_ms`` (one ΔT_m = 20 forecasts + 1 analysis)
        for the compiled structured forecast, the same with a ``dense_`` prefix (dense numpy
        reference), plus ``n_cells``, ``periods``, ``forecasts_per_period`` and the
        ``OPENBLAS_NUM_THREADS`` environment value (multi-threaded BLAS on small matrices is
        much slower when the CPUs are shared; the structured forecast does not use BLAS).
    """
    paper = (27.0, 23.0 * VEH_KM, 18.0 * VEH_KM)
    grid = CTMGrid(100.0, n_cells, 3.0, int(0.86 * n_cells), 142.9 * VEH_KM, paper)
    true_theta = np.array(paper)
    layout = LoopLayout.every(grid, 500.0 if n_cells % 5 == 0 else grid.cell_m, 4.0)
    config = EstimationConfig.from_scenario(Scenario())
    per = round(config.observation_period_s / grid.step_s)
    rng = np.random.default_rng(0)
    rho = np.zeros(n_cells)
    inflows, data = [], []
    for k in range(periods):
        q = (1200.0 if k < 10 else 2000.0) * VEH_H
        for _ in range(per):
            rho = ctm_step(rho, true_theta, grid, q)
        x = np.concatenate([rho, true_theta])
        y = observe(x, grid, layout, q)
        inflows.append(q)
        data.append(y + rng.normal(0.0, np.sqrt(config.measurement_noise_diag(layout.n_loops))))
    mask = np.ones(2 * layout.n_loops, dtype=bool)
    out: dict[str, Any] = {
        "n_cells": n_cells,
        "periods": periods,
        "forecasts_per_period": per,
        "openblas_num_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
    }
    EKFEstimator(grid, true_theta, layout, config).forecast(0.0)  # compile / load
    for prefix, structured in (("", True), ("dense_", False)):
        ekf = EKFEstimator(
            grid,
            [30.0, 23.0 * VEH_KM, 18.0 * VEH_KM],
            layout,
            config,
            structured=structured,
        )
        t_f, t_a, t_p = [], [], []
        for q, y in zip(inflows, data, strict=True):
            t0 = time.perf_counter()
            for _ in range(per):
                t1 = time.perf_counter()
                ekf.forecast(q)
                t_f.append(time.perf_counter() - t1)
            t1 = time.perf_counter()
            ekf.analyse(y, mask)
            t2 = time.perf_counter()
            t_a.append(t2 - t1)
            t_p.append(t2 - t0)
        out[f"{prefix}forecast_ms"] = 1e3 * float(np.median(t_f))
        out[f"{prefix}analysis_ms"] = 1e3 * float(np.median(t_a))
        out[f"{prefix}period_ms"] = 1e3 * float(np.median(t_p))
    return out
