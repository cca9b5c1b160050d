"""Loop-detector observation model h(x) and its Jacobian H (paper eqs. 10-12).

Loops sit on CTM cell boundaries. For ``m`` loops the measurement vector is::

    y = [q_1 … q_m, o_1 … o_m]      q [veh/s] flow, o time occupancy as a fraction (0-1)

in the order of ``LoopLayout.boundary_index``.

* **Flow** at boundary b is the CTM flux f_b of the current state (``ctm.fluxes``).
* **Occupancy** at boundary b is ``L_eff · ρ`` of the cell just *downstream* of the boundary (cell
  b; at the exit boundary b = n, the last cell). SUMO's E1 loop reports time occupancy over the
  vehicle length only (detector length ≈ 0): o = Σ(L/v_k)/T = q·L/v = ρ·L. So ``l_eff_m`` is the
  (mean) vehicle length, not vehicle + detector length.
* **Entrance flow** (a loop on boundary 0) is the CTM's upstream boundary input, so it is *not*
  assimilated: ``LoopLayout.assimilated`` is False for it. Using it both as input and as
  measurement would count it twice (and f_0 = min(inflow, R_0) carries no information about the
  state when the road is not congested at the entrance). The entrance occupancy is assimilated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from jadsumo.ctm import CTMGrid, FloatArray, flux_sensitivities


@dataclass(frozen=True, eq=False)
class LoopLayout:
    """Loops on cell boundaries.

    Attributes:
        boundary_index: Boundary (0..n_cells) each loop sits on, strictly increasing.
        l_eff_m: Effective length for occupancy [m] = mean vehicle length (see module doc).
    """

    boundary_index: NDArray[np.int_]
    l_eff_m: float

    def __post_init__(self) -> None:
        b = np.array(self.boundary_index, dtype=np.int_).reshape(-1)
        if b.size == 0:
            raise ValueError("detectors: a loop layout needs at least one loop")
        if b[0] < 0 or np.any(np.diff(b) <= 0):
            raise ValueError(
                f"detectors.boundary_index: {b.tolist()} must be strictly increasing and >= 0"
            )
        if not (math.isfinite(self.l_eff_m) and self.l_eff_m > 0):
            raise ValueError(f"detectors.l_eff_m: {self.l_eff_m!r} m, must be > 0")
        b.setflags(write=False)
        object.__setattr__(self, "boundary_index", b)

    @classmethod
    def every(cls, grid: CTMGrid, spacing_m: float, l_eff_m: float) -> LoopLayout:
        """Loops every ``spacing_m`` from the entrance (boundary 0) to the exit (boundary n)."""
        k = spacing_m / grid.cell_m
        if round(k) < 1 or abs(k - round(k)) > 1e-9 * k:
            raise ValueError(
                f"detectors.spacing_m: {spacing_m:g} m must be a positive multiple of "
                f"ctm.cell_m = {grid.cell_m:g} m"
            )
        return cls(np.arange(0, grid.n_cells + 1, round(k)), l_eff_m)

    @property
    def n_loops(self) -> int:
        """Number of loops m."""
        return int(self.boundary_index.size)

    @property
    def assimilated(self) -> NDArray[np.bool_]:
        """Which of the 2m measurements enter the analysis (False: entrance flow, the input)."""
        return np.concatenate([self.boundary_index > 0, np.ones(self.n_loops, dtype=bool)])

    def occupancy_cell(self, n_cells: int) -> NDArray[np.int_]:
        """Cell whose density the occupancy at each loop measures (downstream; exit: last)."""
        return np.minimum(self.boundary_index, n_cells - 1)

    def check(self, grid: CTMGrid) -> None:
        """Raise ValueError if a loop lies beyond the exit boundary of ``grid``."""
        if self.boundary_index[-1] > grid.n_cells:
            raise ValueError(
                f"detectors.boundary_index: {int(self.boundary_index[-1])} exceeds the exit "
                f"boundary {grid.n_cells}"
            )


class ObservationModel:
    """h and H for one grid and layout, with the index arrays precomputed (used by the EKF)."""

    def __init__(self, grid: CTMGrid, rho_jam: float, layout: LoopLayout) -> None:
        layout.check(grid)
        n = grid.n_cells
        m = layout.n_loops
        b = layout.boundary_index
        self.grid = grid
        self.rho_jam = float(rho_jam)
        self.layout = layout
        self._b = b
        self._cell = layout.occupancy_cell(n)
        rows = np.arange(m)
        up = b > 0
        dn = b < n
        self._up_rows, self._up_cols, self._up_b = rows[up], b[up] - 1, b[up]
        self._dn_rows, self._dn_cols, self._dn_b = rows[dn], b[dn], b[dn]
        self._h0 = np.zeros((2 * m, n + 3))
        self._h0[m + rows, self._cell] = layout.l_eff_m
        self._m = m

    def evaluate(self, x: FloatArray, inflow_vps: float = 0.0) -> tuple[FloatArray, FloatArray]:
        """h(x) and H = ∂h/∂x, shape (2m,) and (2m, n+3)."""
        n = self.grid.n_cells
        m = self._m
        rho = x[:n]
        sens = flux_sensitivities(rho, x[n:], self.grid, self.rho_jam, inflow_vps)
        y = np.empty(2 * m)
        y[:m] = sens.f[self._b]
        np.multiply(rho[self._cell], self.layout.l_eff_m, out=y[m:])
        h = self._h0.copy()
        h[self._up_rows, self._up_cols] = sens.d_up[self._up_b]
        h[self._dn_rows, self._dn_cols] = sens.d_dn[self._dn_b]
        h[:m, n:] = sens.d_theta[self._b]
        return y, h


def observe_with_jacobian(
    x: ArrayLike, grid: CTMGrid, rho_jam: float, layout: LoopLayout, inflow_vps: float = 0.0
) -> tuple[FloatArray, FloatArray]:
    """h(x) and H = ∂h/∂x, shape (2m,) and (2m, n+3). See :func:`observe`."""
    return ObservationModel(grid, rho_jam, layout).evaluate(np.asarray(x, float), inflow_vps)


def observe(
    x: ArrayLike, grid: CTMGrid, rho_jam: float, layout: LoopLayout, inflow_vps: float = 0.0
) -> FloatArray:
    """Predicted loop data h(x) = [f_b for each loop, L_eff·ρ_cell(b) for each loop].

    Args:
        x: State [ρ_1..ρ_n (veh/m), v_fr (m/s), ρ_cr,nor, ρ_cr,sag (veh/m)] (paper eq. 7).
        grid: CTM grid.
        rho_jam: Jam density [veh/m].
        layout: Loop positions and effective length.
        inflow_vps: Upstream demand [veh/s]; only the (not assimilated) entrance flow uses it.

    Returns:
        ``[flow (veh/s) × m, occupancy (fraction) × m]``.
    """
    return observe_with_jacobian(x, grid, rho_jam, layout, inflow_vps)[0]


def observe_jacobian(
    x: ArrayLike, grid: CTMGrid, rho_jam: float, layout: LoopLayout, inflow_vps: float = 0.0
) -> FloatArray:
    """Analytic H = ∂h/∂x (paper eq. 11-12), shape (2m, n+3); flow rows follow the active
    branch of f_b = min(S_b−1, R_b), occupancy rows are L_eff at the observed cell."""
    return observe_with_jacobian(x, grid, rho_jam, layout, inflow_vps)[1]
