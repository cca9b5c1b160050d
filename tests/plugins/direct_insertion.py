"""A third-party estimator for jadsumo: the sag CTM with the initial parameters, and at each
analysis every loop's occupancy put straight into the density of its cell ("direct insertion").

Use it with ``estimation.method = "tests.plugins.direct_insertion:DirectInsertion"`` (any
importable ``package.module:Class``), or register it as an entry point of the group
``jadsumo.estimators``. It needs nothing of jadsumo but the CTM step: the protocol is duck-typed.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from jadsumo.estimation.config import EstimationConfig
from jadsumo.estimation.ctm import CTMGrid, ctm_step
from jadsumo.estimation.observation import LoopLayout


class DirectInsertion:
    """Everything in SI units: densities veh/m, flows veh/s, occupancies as fractions."""

    def __init__(
        self,
        grid: CTMGrid,
        theta0: ArrayLike,
        layout: LoopLayout,
        config: EstimationConfig,
        rho0: ArrayLike | None = None,
    ) -> None:
        self.grid, self.layout = grid, layout
        self._theta = np.asarray(theta0, dtype=float)
        self._rho = np.zeros(grid.n_cells) if rho0 is None else np.array(rho0, dtype=float)
        self._inflow = 0.0
        self._steps = 0

    def forecast(self, inflow_vps: float) -> None:
        """One CTM step of Δt_s with the entrance flow [veh/s] (NaN: keep the last one)."""
        if math.isfinite(inflow_vps):
            self._inflow = inflow_vps
        rho = ctm_step(self._rho, self._theta, self.grid, self._inflow)
        self._rho = np.clip(rho, 0.0, self.grid.rho_jam_vpm)
        self._steps += 1

    def analyse(self, y: NDArray[np.float64], mask: NDArray[np.bool_]) -> None:
        """y = [m flows, m occupancies]: each usable occupancy / L sets its cell's density."""
        m = self.layout.n_loops
        occ = np.asarray(y, dtype=float)[m:]
        use = np.asarray(mask, dtype=bool)[m:] & np.isfinite(occ)
        cells = self.layout.occupancy_cell(self.grid.n_cells)[use]
        self._rho[cells] = np.clip(occ[use] / self.layout.l_eff_m, 0.0, self.grid.rho_jam_vpm)

    @property
    def time_s(self) -> float:
        return self._steps * self.grid.step_s

    @property
    def densities(self) -> NDArray[np.float64]:
        return self._rho.copy()

    @property
    def theta(self) -> NDArray[np.float64]:
        return self._theta.copy()

    @property
    def density_sd(self) -> NDArray[np.float64]:
        return np.full(self.grid.n_cells, np.nan)  # no uncertainty model: NaN

    @property
    def theta_sd(self) -> NDArray[np.float64]:
        return np.full(3, np.nan)

    @property
    def covariance(self) -> NDArray[np.float64]:
        return np.full((self.grid.n_cells + 3,) * 2, np.nan)
