"""Loop data → estimator, one observation period at a time (the same path online and offline).

At the end of every observation period ΔT_m the co-simulation hands the period's loop data to
:class:`PeriodicEstimation`, which runs the ΔT_m/Δt_s CTM forecasts of the period with the
entrance loop's flow of that period as the upstream inflow (known at the end of the period, so
this is causal), then the analysis with the period's flows and occupancies (paper eqs. 8-12).
``jadsumo estimate`` feeds a finished run's ``detectors.parquet`` through the very same class, so
an estimate re-run offline equals the one made during the run.

Missing data: a loop value that is NaN (dropout) is left out of the analysis, not fed as zero;
a missing entrance flow keeps the last inflow (persistence).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import cast

import numpy as np
import pandas as pd

from jadsumo.estimation.base import Estimator
from jadsumo.estimation.config import EstimationConfig
from jadsumo.estimation.ctm import CTMGrid
from jadsumo.estimation.ekf import EKFEstimator
from jadsumo.estimation.observation import LoopLayout
from jadsumo.estimation.registry import make_estimator
from jadsumo.interrupts import raise_if_stop_requested
from jadsumo.numeric import FloatArray
from jadsumo.scenario.schema import Scenario
from jadsumo.units import pct_to_fraction, si_to_veh_km, veh_h_to_si

PARAMETERS = ("v_fr_mps", "rho_cr_nor_veh_km", "rho_cr_sag_veh_km")
COVARIANCE_METHODS = ("ekf", "enkf")
"""Built-ins whose covariance must stay finite (the open loop's is NaN; a plug-in's all-NaN
covariance means it has none)."""


@dataclass
class _Record:
    t_s: float
    rho: FloatArray
    rho_sd: FloatArray
    theta: FloatArray
    theta_sd: FloatArray


class EstimatorFailed(RuntimeError):
    """The estimate turned NaN or infinite (the run fails: exit status 1, no run directory)."""


class PeriodicEstimation:
    """Drives an :class:`~jadsumo.estimation.base.Estimator` with one loop period at a time."""

    def __init__(self, scenario: Scenario, method: str | None = None) -> None:
        self.scenario = scenario
        self.method = scenario.estimation.method if method is None else method
        self.grid = CTMGrid.from_scenario(scenario)
        self.layout = LoopLayout.every(
            self.grid, scenario.detectors.spacing_m, scenario.driver.length_m
        )
        self.estimator_config = EstimationConfig.from_scenario(scenario)
        self.estimator: Estimator = make_estimator(
            self.method, self.grid, self.grid.theta_ini, self.layout, self.estimator_config
        )
        self.forecasts_per_period = round(scenario.detectors.period_s / scenario.ctm.step_s)
        self.records: list[_Record] = []
        self.last_inflow_vps = 0.0
        # the latest period's loop data as fed, one value per loop (NaN: missing), in SI:
        # flow [veh/s] and time occupancy (0-1); None before the first period. The trigger's
        # loop confirmation reads them (jad.trigger_confirm, jadsumo.control.confirm)
        self.last_flow_vps: FloatArray | None = None
        self.last_occupancy: FloatArray | None = None
        # each loop's count since the start [veh] (NaN once a period of it was missing)
        self.cumulative_veh = np.zeros(self.layout.n_loops)
        self.min_eig: float = np.inf  # smallest covariance eigenvalue seen at an analysis
        self.max_asym: float = 0.0  # largest |P - P^T| seen

    def period(self, t_s: float, flow_veh_h: FloatArray, occupancy_pct: FloatArray) -> None:
        """Assimilate the loop data of the period ending at ``t_s`` (one value per loop)."""
        raise_if_stop_requested()  # a stop that numba's compiler swallowed (jadsumo.interrupts)
        flow = veh_h_to_si(np.asarray(flow_veh_h, dtype=float))
        occ = pct_to_fraction(np.asarray(occupancy_pct, dtype=float))
        self.last_flow_vps, self.last_occupancy = flow, occ
        inflow = float(flow[0])
        if np.isfinite(inflow):
            self.last_inflow_vps = inflow  # persistence for the JAD prediction
        for _ in range(self.forecasts_per_period):
            self.estimator.forecast(inflow)
        y = np.concatenate([flow, occ])
        self.estimator.analyse(y, np.isfinite(y))
        self.cumulative_veh = self.cumulative_veh + flow * self.scenario.detectors.period_s
        if self.estimator_config.count_sd_veh > 0.0:
            self._assimilate_counts()
        self._check_finite(t_s)
        p = self.estimator.covariance
        if np.all(np.isfinite(p)):  # the open loop carries no covariance
            self.max_asym = max(self.max_asym, float(np.max(np.abs(p - p.T))))
            self.min_eig = min(self.min_eig, float(np.linalg.eigvalsh(p)[0]))
        self.records.append(
            _Record(
                t_s,
                self.estimator.densities,
                self.estimator.density_sd,
                self.estimator.theta,
                self.estimator.theta_sd,
            )
        )

    def _assimilate_counts(self) -> None:
        """The vehicles between each two neighbouring loops whose counts are complete, from
        their cumulative counts (the road was empty at t = 0), as a linear observation of the
        cells between them (:meth:`jadsumo.estimation.ekf.EKFEstimator.analyse_linear`, sd
        ``count_sd_veh``)."""
        b, n = self.layout.boundary_index, self.grid.n_cells
        rows, z = [], []
        for i in range(len(b) - 1):
            up, down = self.cumulative_veh[i], self.cumulative_veh[i + 1]
            if np.isfinite(up) and np.isfinite(down) and b[i + 1] > b[i]:
                h = np.zeros(n + 3)
                h[b[i] : b[i + 1]] = self.grid.cell_m
                rows.append(h)
                z.append(up - down)
        if rows:
            sd = self.estimator_config.count_sd_veh
            analyse = cast(EKFEstimator, self.estimator).analyse_linear
            analyse(np.array(z), np.array(rows), np.full(len(z), sd * sd))

    def _check_finite(self, t_s: float) -> None:
        """Raise :class:`EstimatorFailed` if the estimate (or the EKF's covariance) is no longer
        finite: a run whose estimator broke down must not look like a normal one."""
        est = self.estimator
        checks = [("cell density", est.densities), ("v_fr, rho_cr_nor, rho_cr_sag", est.theta)]
        p = np.asarray(est.covariance, dtype=float)
        if self.method in COVARIANCE_METHODS or not np.isnan(p).all():
            checks.append(("covariance", p))  # all NaN: an estimator without one
        for what, values in checks:
            bad = np.flatnonzero(~np.isfinite(np.asarray(values, dtype=float)))
            if bad.size:
                raise EstimatorFailed(
                    f"the {self.method} estimator broke down at t = {t_s:g} s: {what} "
                    f"[{int(bad[0])}] is {np.asarray(values, dtype=float).ravel()[bad[0]]} "
                    f"({bad.size} values not finite); the run is not scored"
                )

    def feed(self, detectors: pd.DataFrame) -> None:
        """Assimilate a whole ``detectors.parquet`` table, period by period."""
        for t_end, flow, occupancy in loop_periods(detectors):
            self.period(t_end, flow, occupancy)

    # -- tables ------------------------------------------------------------------------------
    @property
    def times_s(self) -> FloatArray:
        return np.array([r.t_s for r in self.records])

    def estimates_table(
        self, true_density_vpm: FloatArray | None = None, true_speed_mps: FloatArray | None = None
    ) -> pd.DataFrame:
        """``t_s, cell, x_from_m, x_to_m, density_veh_km, density_sd_veh_km,
        true_density_veh_km, true_speed_mps`` (one row per analysis time and cell)."""
        n = self.grid.n_cells
        k = len(self.records)
        edges = self.grid.edges_m
        rho = np.array([r.rho for r in self.records]).reshape(k, n)
        sd = np.array([r.rho_sd for r in self.records]).reshape(k, n)
        true = np.full((k, n), np.nan) if true_density_vpm is None else true_density_vpm
        speed = np.full((k, n), np.nan) if true_speed_mps is None else true_speed_mps
        return pd.DataFrame(
            {
                "t_s": np.repeat(self.times_s, n),
                "cell": np.tile(np.arange(n), k),
                "x_from_m": np.tile(edges[:-1], k),
                "x_to_m": np.tile(edges[1:], k),
                "density_veh_km": si_to_veh_km(rho.ravel()),
                "density_sd_veh_km": si_to_veh_km(sd.ravel()),
                "true_density_veh_km": si_to_veh_km(np.asarray(true, dtype=float).ravel()),
                "true_speed_mps": np.asarray(speed, dtype=float).ravel(),
            }
        )

    def parameters_table(self) -> pd.DataFrame:
        """``t_s, v_fr_mps, rho_cr_nor_veh_km, rho_cr_sag_veh_km`` and ``<each>_sd``."""
        th = np.array([r.theta for r in self.records]).reshape(-1, 3)
        sd = np.array([r.theta_sd for r in self.records]).reshape(-1, 3)
        scale = np.array([1.0, 1000.0, 1000.0])  # m/s, veh/m → veh/km
        data: dict[str, FloatArray] = {"t_s": self.times_s}
        for j, name in enumerate(PARAMETERS):
            data[name] = th[:, j] * scale[j]
            data[f"{name}_sd"] = sd[:, j] * scale[j]
        return pd.DataFrame(data)


def loop_periods(detectors: pd.DataFrame) -> Iterator[tuple[float, FloatArray, FloatArray]]:
    """A ``detectors.parquet`` table period by period, as the clock feeds the estimator: the
    period's end [s] and its flows [veh/h] and occupancies [%] in the loops' order (by
    position)."""
    for t, g in detectors.sort_values(["t_s", "pos_m"]).groupby("t_s", sort=True):
        yield float(cast(float, t)), g["flow_veh_h"].to_numpy(), g["occupancy_pct"].to_numpy()
