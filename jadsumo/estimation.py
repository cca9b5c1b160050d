"""Traffic-state estimators on the sag CTM: the EKF-CTM (paper eqs. 7-12) and an open loop.

State x = [ρ_1 … ρ_n, v_fr, ρ_cr,nor, ρ_cr,sag] (eq. 7); the parameters follow a random walk.
Every Δt_s the estimator *forecasts* (eqs. 8-9); at the end of every observation period ΔT_m it
*analyses* the loop data (eqs. 10-12, see :mod:`jadsumo.observation` for h and H).

Noise levels are **proposed** defaults (assumptions; reference/models.md §4 gives the ranges):
see :class:`EstimationConfig`.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, fields
from typing import Any, Protocol

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy.linalg.blas import dtrsm
from scipy.linalg.lapack import dpotrf

from jadsumo.ctm import (
    VEH_H,
    VEH_KM,
    CTMGrid,
    FloatArray,
    FluxSensitivities,
    bands_from_sensitivities,
    check_cfl,
    ctm_step,
    flux_sensitivities,
)
from jadsumo.observation import LoopLayout, ObservationModel, observe


@dataclass(frozen=True)
class EstimationConfig:
    """EKF noise levels, initial uncertainty and parameter bounds (SI units).

    All defaults are **proposed** (assumptions, not from the paper), inside the ranges of
    models.md §4. They were checked with the twin experiment in ``tests/test_estimation.py``
    (CTM truth, data noise half of R): from the UE and OE initial values v_fr ends within 0.35
    m/s and ρ_cr,sag within 0.5 veh/km of the truth for 10 of 10 seeds. Settings tried there and
    rejected: a smaller density process noise (0.3-0.5 veh/km per step) biases v_fr by up to
    1 m/s because the instantaneous h(x) of eq. 10 does not match 60-s means near moving shocks;
    a larger one (1.5-2 veh/km) costs density accuracy; a v_fr walk of 0.05 or 0.2 m/s per
    period made no robust difference.

    Attributes:
        flow_sd_vps: Flow measurement sd [veh/s] (200 veh/h; Poisson counting noise over 60 s at
            1800 veh/h alone is ≈ 330 veh/h; also covers the 60-s mean vs instantaneous flux).
        occupancy_sd: Occupancy measurement sd [fraction] (1.5 %-points).
        density_process_sd_vpm: Density process noise sd per forecast step [veh/m] (1 veh/km).
        v_fr_walk_sd_mps: Random-walk sd of v_fr per observation period [m/s] (0.1).
        rho_cr_walk_sd_vpm: Random-walk sd of each ρ_cr per observation period [veh/m]
            (0.1 veh/km).
        density_init_sd_vpm: Initial density sd [veh/m] (5 veh/km).
        v_fr_init_sd_mps: Initial v_fr sd [m/s] (1.5).
        rho_cr_init_sd_vpm: Initial ρ_cr sd [veh/m] (2.5 veh/km).
        v_fr_min_mps, v_fr_max_mps: Bounds of v_fr [m/s] (15, 33.3); the upper one must satisfy
            the CFL condition v_fr·Δt_s <= Δp_s.
        rho_cr_min_vpm, rho_cr_max_vpm: Bounds of both ρ_cr [veh/m] (10, 40 veh/km); the upper
            one must be < ρ_jam.
        observation_period_s: ΔT_m [s] (60); random-walk variances per forecast step are scaled
            by Δt_s/ΔT_m.
    """

    flow_sd_vps: float = 200.0 * VEH_H
    occupancy_sd: float = 0.015
    density_process_sd_vpm: float = 1.0 * VEH_KM
    v_fr_walk_sd_mps: float = 0.1
    rho_cr_walk_sd_vpm: float = 0.1 * VEH_KM
    density_init_sd_vpm: float = 5.0 * VEH_KM
    v_fr_init_sd_mps: float = 1.5
    rho_cr_init_sd_vpm: float = 2.5 * VEH_KM
    v_fr_min_mps: float = 15.0
    v_fr_max_mps: float = 33.3
    rho_cr_min_vpm: float = 10.0 * VEH_KM
    rho_cr_max_vpm: float = 40.0 * VEH_KM
    observation_period_s: float = 60.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            strict = f.name in ("flow_sd_vps", "occupancy_sd", "observation_period_s")
            if not math.isfinite(value) or value < 0 or (strict and value == 0):
                raise ValueError(
                    f"estimation.{f.name}: {value!r}, must be {'> 0' if strict else '>= 0'}"
                )
        if not 0 < self.v_fr_min_mps < self.v_fr_max_mps:
            raise ValueError(
                f"estimation.v_fr_min_mps: {self.v_fr_min_mps!r}, must be in "
                f"(0, v_fr_max_mps = {self.v_fr_max_mps!r})"
            )
        if not 0 < self.rho_cr_min_vpm < self.rho_cr_max_vpm:
            raise ValueError(
                f"estimation.rho_cr_min_vpm: {self.rho_cr_min_vpm!r}, must be in "
                f"(0, rho_cr_max_vpm = {self.rho_cr_max_vpm!r})"
            )

    @property
    def lower(self) -> FloatArray:
        """Lower bounds of θ = [v_fr, ρ_cr,nor, ρ_cr,sag]."""
        return np.array([self.v_fr_min_mps, self.rho_cr_min_vpm, self.rho_cr_min_vpm])

    @property
    def upper(self) -> FloatArray:
        """Upper bounds of θ."""
        return np.array([self.v_fr_max_mps, self.rho_cr_max_vpm, self.rho_cr_max_vpm])

    def process_noise_diag(self, grid: CTMGrid) -> FloatArray:
        """Diagonal of Q per forecast step (eq. 9), length n+3."""
        scale = grid.step_s / self.observation_period_s
        walk = np.array([self.v_fr_walk_sd_mps, self.rho_cr_walk_sd_vpm, self.rho_cr_walk_sd_vpm])
        return np.concatenate(
            [np.full(grid.n_cells, self.density_process_sd_vpm**2), walk**2 * scale]
        )

    def initial_covariance(self, n_cells: int) -> FloatArray:
        """Diagonal initial covariance P_0, (n+3)×(n+3)."""
        sd0 = [self.v_fr_init_sd_mps, self.rho_cr_init_sd_vpm, self.rho_cr_init_sd_vpm]
        return np.diag(np.concatenate([np.full(n_cells, self.density_init_sd_vpm), sd0]) ** 2)

    def measurement_noise_diag(self, n_loops: int) -> FloatArray:
        """Diagonal of R for y = [flows, occupancies] (eq. 12), length 2m."""
        return np.repeat([self.flow_sd_vps**2, self.occupancy_sd**2], n_loops)


class Estimator(Protocol):
    """What the co-simulation needs from a traffic-state estimator."""

    def forecast(self, inflow_vps: float) -> None:
        """Advance one Δt_s with upstream demand ``inflow_vps`` [veh/s]."""
        ...

    def analyse(self, y: NDArray[np.float64], mask: NDArray[np.bool_]) -> None:
        """Assimilate y = [flows (veh/s), occupancies (fraction)] at the end of a period.

        Entries with ``mask`` False or a non-finite value are left out (not fed as zero); with
        none left the analysis is skipped.
        """
        ...

    @property
    def time_s(self) -> float:
        """Model time [s] = number of forecasts × Δt_s."""
        ...

    @property
    def densities(self) -> FloatArray:
        """Cell densities [veh/m]."""
        ...

    @property
    def theta(self) -> FloatArray:
        """[v_fr (m/s), ρ_cr,nor (veh/m), ρ_cr,sag (veh/m)]."""
        ...

    @property
    def density_sd(self) -> FloatArray:
        """Density sd [veh/m] per cell."""
        ...

    @property
    def theta_sd(self) -> FloatArray:
        """Parameter sd, same units as :attr:`theta`."""
        ...

    @property
    def covariance(self) -> FloatArray:
        """State covariance P, (n+3)×(n+3)."""
        ...


class SparseTransition:
    """F (eq. 9) as a CSR matrix with a fixed sparsity pattern, refilled every step.

    F = [[T, G], [0, I]] with T tridiagonal and G the 3 parameter columns; a row's ρ_cr,nor
    (ρ_cr,sag) entry can only be non-zero if a normal (sag) cell is within one cell of it, so the
    pattern holds ≈ 5n entries. F P F^T = F (F P)^T (P symmetric) then costs O(n²) instead of
    the dense O(n³); on the development machine ≈ 40 µs vs ≈ 90 µs for n = 100.
    """

    def __init__(self, grid: CTMGrid) -> None:
        n = grid.n_cells
        i = np.arange(n)
        nor = np.pad(~grid.is_sag, 1)
        sag = np.pad(grid.is_sag, 1)
        mask = np.ones((n, 6), dtype=bool)
        mask[0, 0] = False
        mask[-1, 2] = False
        mask[:, 4] = nor[:-2] | nor[1:-1] | nor[2:]
        mask[:, 5] = sag[:-2] | sag[1:-1] | sag[2:]
        cols = np.stack([i - 1, i, i + 1, *(np.full(n, n + k) for k in range(3))], axis=1)
        indices = np.concatenate([cols[mask], [n, n + 1, n + 2]])
        counts = np.concatenate([mask.sum(axis=1), [1, 1, 1]])
        indptr = np.concatenate([[0], np.cumsum(counts)])
        # CSR stores row by row; the bands are kept as 6 contiguous rows (sub, diag, sup, θ
        # columns), so the data vector is a fixed gather from them.
        self._gather = (np.arange(6)[None, :] * n + i[:, None])[mask]
        self._bands = np.zeros((6, n))
        self.matrix = sp.csr_array((np.ones(indices.size), indices, indptr), shape=(n + 3, n + 3))
        self._data = self.matrix.data[: self._gather.size]

    def fill(self, sens: FluxSensitivities, dt_dx: float) -> None:
        """Write F for the flux sensitivities ``sens`` into the fixed pattern.

        Same values as ``bands_from_sensitivities(sens, grid).dense()``, without temporaries.
        """
        w = self._bands
        d_up, d_dn = sens.d_up, sens.d_dn
        np.multiply(d_up[:-1], dt_dx, out=w[0])
        np.subtract(d_dn[:-1], d_up[1:], out=w[1])
        w[1] *= dt_dx
        w[1] += 1.0
        np.multiply(d_dn[1:], -dt_dx, out=w[2])
        np.subtract(sens.d_theta[:-1].T, sens.d_theta[1:].T, out=w[3:])
        w[3:] *= dt_dx
        np.take(w, self._gather, out=self._data)

    def propagate(self, p: FloatArray) -> FloatArray:
        """F P F^T for a symmetric P."""
        f = self.matrix
        out: FloatArray = f @ (f @ p).T
        return out


def _check_theta0(theta0: FloatArray, config: EstimationConfig, rho_jam: float) -> None:
    if config.rho_cr_max_vpm >= rho_jam:
        raise ValueError(
            f"estimation.rho_cr_max_vpm: {config.rho_cr_max_vpm!r} veh/m, must be < "
            f"ctm.rho_jam = {rho_jam!r} veh/m"
        )
    names = ("v_fr_mps", "rho_cr_nor_vpm", "rho_cr_sag_vpm")
    for name, value, lo, hi in zip(names, theta0, config.lower, config.upper, strict=True):
        if not lo <= value <= hi:
            raise ValueError(f"ctm.{name}: initial value {value:g} outside [{lo:g}, {hi:g}]")


class _CTMEstimatorBase:
    """Shared state handling of the EKF and the open loop."""

    def __init__(
        self,
        grid: CTMGrid,
        rho_jam: float,
        theta0: ArrayLike,
        layout: LoopLayout,
        config: EstimationConfig,
        rho0: ArrayLike | None = None,
    ) -> None:
        th = np.asarray(theta0, dtype=float).reshape(3)
        check_cfl(grid, config.v_fr_max_mps)
        _check_theta0(th, config, rho_jam)
        layout.check(grid)
        n = grid.n_cells
        rho = np.zeros(n) if rho0 is None else np.asarray(rho0, dtype=float).reshape(n)
        self.grid = grid
        self.rho_jam = float(rho_jam)
        self.layout = layout
        self.config = config
        self._x = np.concatenate([np.clip(rho, 0.0, rho_jam), th])
        self._inflow = 0.0
        self.n_forecasts = 0
        self.n_analyses = 0
        """Number of analyse() calls that assimilated at least one measurement."""

    def _inflow_or_last(self, inflow_vps: float) -> float:
        """Persistence for a missing (non-finite) entrance flow."""
        if math.isfinite(inflow_vps):
            self._inflow = float(inflow_vps)
        return self._inflow

    def _usable(self, y: ArrayLike, mask: ArrayLike) -> tuple[FloatArray, NDArray[np.bool_]]:
        ya = np.asarray(y, dtype=float).reshape(-1)
        ma = np.asarray(mask, dtype=bool).reshape(-1)
        if ya.shape != (2 * self.layout.n_loops,) or ma.shape != ya.shape:
            raise ValueError(
                f"analyse: y and mask must have length 2 × {self.layout.n_loops} loops, "
                f"got {ya.shape} and {ma.shape}"
            )
        return ya, ma & np.isfinite(ya) & self.layout.assimilated

    @property
    def time_s(self) -> float:
        """Model time [s] = number of forecasts × Δt_s."""
        return self.n_forecasts * self.grid.step_s

    @property
    def state(self) -> FloatArray:
        """x = [ρ (veh/m), θ] (a copy)."""
        return self._x.copy()

    @property
    def densities(self) -> FloatArray:
        """Cell densities [veh/m] (a copy)."""
        return self._x[: self.grid.n_cells].copy()

    @property
    def theta(self) -> FloatArray:
        """[v_fr (m/s), ρ_cr,nor, ρ_cr,sag (veh/m)] (a copy)."""
        return self._x[self.grid.n_cells :].copy()


class EKFEstimator(_CTMEstimatorBase):
    """EKF-CTM with joint parameter estimation (paper eqs. 7-12).

    Forecast (every Δt_s): x⁻ = f(x⁺) (sag CTM), P⁻ = F P⁺ F^T + Q with the analytic Jacobian
    F, densities clamped to [0, ρ_jam]. Analysis (end of each ΔT_m):
    K = P⁻H^T (H P⁻H^T + R)^-1 by a Cholesky solve, x⁺ = x⁻ + K(y − h(x⁻)), Joseph form
    P⁺ = (I−KH)P⁻(I−KH)^T + KRK^T (eq. 11 in its numerically stable form, as filterpy), then
    symmetrised; densities clamped to [0, ρ_jam] and θ to the configured bounds.

    Args:
        grid: CTM grid.
        rho_jam: Jam density [veh/m] (known, not estimated).
        theta0: Initial [v_fr, ρ_cr,nor, ρ_cr,sag] (the "ini" values of the paper).
        layout: Loops.
        config: Noise levels and bounds.
        rho0: Initial densities [veh/m]; default an empty road.
        structured: Use the O(n²) F P F^T of :class:`SparseTransition` (True, faster) or the
            dense product (False; kept for benchmarks and tests).
    """

    def __init__(
        self,
        grid: CTMGrid,
        rho_jam: float,
        theta0: ArrayLike,
        layout: LoopLayout,
        config: EstimationConfig,
        rho0: ArrayLike | None = None,
        *,
        structured: bool = True,
    ) -> None:
        super().__init__(grid, rho_jam, theta0, layout, config, rho0)
        self._p = config.initial_covariance(grid.n_cells)
        self._q = config.process_noise_diag(grid)
        self._r = config.measurement_noise_diag(layout.n_loops)
        self._obs = ObservationModel(grid, self.rho_jam, layout)
        self._lo = np.concatenate([np.zeros(grid.n_cells), config.lower])
        self._hi = np.concatenate([np.full(grid.n_cells, self.rho_jam), config.upper])
        self._transition = SparseTransition(grid) if structured else None
        self.last_innovation: FloatArray = np.zeros(0)
        """y − h(x⁻) of the used measurements at the last analysis."""

    def forecast(self, inflow_vps: float) -> None:
        """One Δt_s forecast (eqs. 8-9); a non-finite inflow repeats the last one."""
        n = self.grid.n_cells
        x = self._x
        c = self.grid.dt_dx
        sens = flux_sensitivities(
            x[:n], x[n:], self.grid, self.rho_jam, self._inflow_or_last(inflow_vps)
        )
        rho_next = x[:n] + c * (sens.f[:-1] - sens.f[1:])
        if self._transition is not None:
            self._transition.fill(sens, c)
            p = self._transition.propagate(self._p)
        else:
            f = bands_from_sensitivities(sens, self.grid).dense()
            p = f @ self._p @ f.T
        p.reshape(-1)[:: p.shape[0] + 1] += self._q
        self._p = p
        np.minimum(np.maximum(rho_next, 0.0, out=rho_next), self.rho_jam, out=x[:n])
        self.n_forecasts += 1

    def analyse(self, y: NDArray[np.float64], mask: NDArray[np.bool_]) -> None:
        """Analysis with the usable loop data (eqs. 10-12); skipped if nothing is usable.

        With C = P⁻H^T and S = HC + R = LL^T (Cholesky), the gain K = C S^-1 comes from two
        triangular solves. The Joseph form is evaluated expanded,
        (I−KH)P(I−KH)^T + KRK^T = P − KC^T − CK^T + KSK^T = P + A + A^T with A = K(KS/2 − C)^T,
        which is the same matrix for any K but costs O(n²m) instead of O(n³).
        """
        ya, use = self._usable(y, mask)
        if not use.any():
            self.last_innovation = np.zeros(0)
            return
        hx, h_full = self._obs.evaluate(self._x, self._inflow)
        h = h_full[use]
        r = self._r[use]
        p = self._p
        c = p @ h.T
        s = h @ c
        s.ravel()[:: s.shape[0] + 1] += r
        chol, info = dpotrf(s, lower=1, clean=1)
        if info != 0:
            raise np.linalg.LinAlgError(f"innovation covariance not positive definite ({info})")
        k = dtrsm(1.0, chol, dtrsm(1.0, chol, c, side=1, lower=1, trans_a=1), side=1, lower=1)
        innovation = ya[use] - hx[use]
        x = self._x + k @ innovation
        a = k @ (0.5 * (k @ s) - c).T
        p = p + a
        p += a.T
        self._p = 0.5 * (p + p.T)
        self._x = np.clip(x, self._lo, self._hi)
        self.last_innovation = innovation
        self.n_analyses += 1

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


class OpenLoopEstimator(_CTMEstimatorBase):
    """ "JAD without DA": the sag CTM with the initial parameters, driven by the entrance flow.

    ``analyse`` only validates its input (no state change). It carries no uncertainty model, so
    :attr:`density_sd`, :attr:`theta_sd` and :attr:`covariance` are NaN.
    """

    def forecast(self, inflow_vps: float) -> None:
        """One CTM step (eq. 8); a non-finite inflow repeats the last one."""
        n = self.grid.n_cells
        x = self._x
        rho_next = ctm_step(x[:n], x[n:], self.grid, self.rho_jam, self._inflow_or_last(inflow_vps))
        np.clip(rho_next, 0.0, self.rho_jam, out=x[:n])
        self.n_forecasts += 1

    def analyse(self, y: NDArray[np.float64], mask: NDArray[np.bool_]) -> None:
        """No-op apart from input validation (no data assimilation)."""
        self._usable(y, mask)

    @property
    def density_sd(self) -> FloatArray:
        """NaN per cell (no uncertainty model)."""
        return np.full(self.grid.n_cells, np.nan)

    @property
    def theta_sd(self) -> FloatArray:
        """NaN (no uncertainty model)."""
        return np.full(3, np.nan)

    @property
    def covariance(self) -> FloatArray:
        """NaN matrix (no uncertainty model)."""
        return np.full((self.grid.n_cells + 3,) * 2, np.nan)


ESTIMATORS: dict[str, type[EKFEstimator] | type[OpenLoopEstimator]] = {
    "ekf": EKFEstimator,
    "open-loop": OpenLoopEstimator,
}


def make_estimator(
    method: str,
    grid: CTMGrid,
    rho_jam: float,
    theta0: ArrayLike,
    layout: LoopLayout,
    config: EstimationConfig,
    rho0: ArrayLike | None = None,
) -> Estimator:
    """The estimator named ``method`` (a key of :data:`ESTIMATORS`)."""
    try:
        cls = ESTIMATORS[method]
    except KeyError:
        raise ValueError(
            f"estimation.method: {method!r}, must be one of {sorted(ESTIMATORS)}"
        ) from None
    return cls(grid, rho_jam, theta0, layout, config, rho0)


def bench_estimator(n_cells: int = 100, periods: int = 50) -> dict[str, Any]:
    """Median wall times [ms] of the EKF on a synthetic congested run (structured and dense).

    Returns:
        ``forecast_ms``, ``analysis_ms``, ``period_ms`` (one ΔT_m = 20 forecasts + 1 analysis)
        for the structured F P F^T, the same with a ``dense_`` prefix (dense F P F^T), plus
        ``n_cells``, ``periods``, ``forecasts_per_period`` and the ``OPENBLAS_NUM_THREADS``
        environment value (multi-threaded BLAS on small matrices is much slower when the CPUs
        are shared; the structured forecast does not use BLAS).
    """
    grid = CTMGrid(100.0, n_cells, 3.0, sag_from_cell=int(0.86 * n_cells))
    rho_jam = 142.9 * VEH_KM
    true_theta = np.array([27.0, 23.0 * VEH_KM, 18.0 * VEH_KM])
    layout = LoopLayout.every(grid, 500.0 if n_cells % 5 == 0 else grid.cell_m, 4.0)
    config = EstimationConfig()
    per = round(config.observation_period_s / grid.step_s)
    rng = np.random.default_rng(0)
    rho = np.zeros(n_cells)
    inflows, data = [], []
    for k in range(periods):
        q = (1200.0 if k < 10 else 2000.0) * VEH_H
        for _ in range(per):
            rho = ctm_step(rho, true_theta, grid, rho_jam, q)
        x = np.concatenate([rho, true_theta])
        y = observe(x, grid, rho_jam, layout, q)
        inflows.append(q)
        data.append(y + rng.normal(0.0, np.sqrt(config.measurement_noise_diag(layout.n_loops))))
    mask = np.ones(2 * layout.n_loops, dtype=bool)
    out: dict[str, Any] = {
        "n_cells": n_cells,
        "periods": periods,
        "forecasts_per_period": per,
        "openblas_num_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
    }
    for prefix, structured in (("", True), ("dense_", False)):
        ekf = EKFEstimator(
            grid,
            rho_jam,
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
