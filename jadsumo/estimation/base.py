"""What every estimator on the sag CTM shares, and the open loop (paper eq. 8 without DA).

:class:`Estimator` is the protocol the co-simulation drives: a forecast every Δt_s with the
entrance flow [veh/s], an analysis at the end of every ΔT_m with y = [flows (veh/s),
occupancies (fraction)]. :class:`CTMEstimatorBase` holds the state x = [ρ_1 … ρ_n (veh/m),
v_fr (m/s), ρ_cr,nor, ρ_cr,sag (veh/m)] (eq. 7) and validates the loop data; θ_0 inside the
bounds of :class:`~jadsumo.estimation.config.EstimationConfig` and the CFL condition are
checked with the scenario (:func:`jadsumo.scenario.validation.validate`).
:class:`OpenLoopEstimator` ("JAD without DA") runs the CTM with θ_0 and ignores the data; the
EKF-CTM is :class:`jadsumo.estimation.ekf.EKFEstimator`.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from jadsumo.estimation.config import EstimationConfig
from jadsumo.estimation.ctm import CTMGrid, ctm_step
from jadsumo.estimation.observation import LoopLayout
from jadsumo.numeric import FloatArray

__all__ = ["CTMEstimatorBase", "Estimator", "OpenLoopEstimator"]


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


class CTMEstimatorBase:
    """Shared state handling of the EKF and the open loop.

    Args:
        grid: The CTM (grid and ρ_jam).
        theta0: Initial [v_fr, ρ_cr,nor, ρ_cr,sag] (the "ini" values of the paper), inside the
            bounds of ``config`` (checked with the scenario by
            :func:`jadsumo.scenario.validation.validate`, as is the CFL condition of
            ``config.v_fr_max_mps``).
        layout: Loops.
        config: Noise levels, bounds and observation operator.
        rho0: Initial densities [veh/m]; default an empty road.
    """

    def __init__(
        self,
        grid: CTMGrid,
        theta0: ArrayLike,
        layout: LoopLayout,
        config: EstimationConfig,
        rho0: ArrayLike | None = None,
    ) -> None:
        th = np.asarray(theta0, dtype=float).reshape(3)
        layout.check(grid)
        n = grid.n_cells
        rho = np.zeros(n) if rho0 is None else np.asarray(rho0, dtype=float).reshape(n)
        self.grid = grid
        self.layout = layout
        self.config = config
        self._x = np.concatenate([np.clip(rho, 0.0, grid.rho_jam_vpm), th])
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


class OpenLoopEstimator(CTMEstimatorBase):
    """ "JAD without DA": the sag CTM with the initial parameters, driven by the entrance flow.

    ``analyse`` only validates its input (no state change). It carries no uncertainty model, so
    :attr:`density_sd`, :attr:`theta_sd` and :attr:`covariance` are NaN.
    """

    def forecast(self, inflow_vps: float) -> None:
        """One CTM step (eq. 8); a non-finite inflow repeats the last one."""
        n = self.grid.n_cells
        x = self._x
        rho_next = ctm_step(x[:n], x[n:], self.grid, self._inflow_or_last(inflow_vps))
        np.clip(rho_next, 0.0, self.grid.rho_jam_vpm, out=x[:n])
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
