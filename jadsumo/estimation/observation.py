"""Loop-detector observation model h(x) and its Jacobian H (paper eqs. 10-12).

Loops sit on CTM cell boundaries. For ``m`` loops the measurement vector is::

    y = [q_1 … q_m, o_1 … o_m]      q [veh/s] flow, o time occupancy as a fraction (0-1)

in the order of ``LoopLayout.boundary_index``.

* **Flow** at boundary b is the CTM flux f_b (``ctm.fluxes``).
* **Occupancy** at boundary b is ``L_eff · ρ`` of the cell just *downstream* of the boundary (cell
  b; at the exit boundary b = n, the last cell). A loop's time occupancy is o = Σ(L/v_k)/T =
  q·L/v = ρ·L (detector length 0), so ``l_eff_m`` is the (mean) vehicle length, not vehicle +
  detector length. The loop data are the true time occupancy of the period (the fraction of it
  during which a vehicle body covers the loop point, standing vehicles included:
  :mod:`jadsumo.truth.loops`; SUMO's own interval occupancy, ``getLastIntervalOccupancy``, leaves
  out the vehicles still on the loop when the period ends and reads far too low in standing
  jams). Checked against the SUMO trajectories: the loop's 60-s occupancy equals L·(Edie
  density of the cell over the period) to 0.2-0.4 %-points in free flow, but its error grows
  with congestion (≈ 0.15-0.3·o at 12-30 % occupancy, where a 100-m cell average over a
  minute is not the density at one point), so the EKF's R grows with the predicted occupancy
  (:class:`jadsumo.estimation.config.EstimationConfig`).
* **Entrance flow** (a loop on boundary 0) is the CTM's upstream boundary input, so it is *not*
  assimilated: ``LoopLayout.assimilated`` is False for it. Using it both as input and as
  measurement would count it twice (and f_0 = min(inflow, R_0) carries no information about the
  state when the road is not congested at the entrance). The entrance occupancy is assimilated.

Two versions of h:

* **instantaneous** (paper eq. 10 read literally): h(x) at the analysis time —
  :func:`observe`, :func:`observe_jacobian`, :class:`ObservationModel`.
* **period mean** (what the loops report): the mean over the period's N forecast steps of the
  flows (the fluxes used by steps 1..N, so their mean is exactly the number of vehicles the
  model moves across the boundary in the period / ΔT_m) and of L·ρ after steps 1..N —
  :func:`observe_period_mean` and its Jacobian w.r.t. the state at the *start* of the period,
  H̄ = (1/N)·Σ_j H_j·Φ_j (Φ_j = F_j−1…F_0), :func:`observe_period_mean_jacobian`. The EKF
  does not form H̄: it accumulates the same linearisation during the forecasts as
  cross-covariances (see :class:`jadsumo.estimation.ekf.EKFEstimator`). On 60-s loop data the
  instantaneous h is a poor match wherever the traffic changes within a minute (a platoon
  front, an inflow change: the end-of-period flux is not the period's count).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from jadsumo.estimation.ctm import CTMGrid
from jadsumo.estimation.ctm_jacobian import (
    FluxSensitivities,
    bands_from_sensitivities,
    flux_sensitivities,
)
from jadsumo.numeric import FloatArray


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

    def __init__(self, grid: CTMGrid, layout: LoopLayout) -> None:
        layout.check(grid)
        n = grid.n_cells
        m = layout.n_loops
        b = layout.boundary_index
        self.grid = grid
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
        sens = flux_sensitivities(rho, x[n:], self.grid, inflow_vps)
        y = np.empty(2 * m)
        y[:m] = sens.f[self._b]
        np.multiply(rho[self._cell], self.layout.l_eff_m, out=y[m:])
        h = self._h0.copy()
        h[:m] = self.flow_jacobian(sens)
        return y, h

    def flow_jacobian(self, sens: FluxSensitivities) -> FloatArray:
        """∂(loop flows)/∂x, shape (m, n+3), from the flux sensitivities of the CTM."""
        n = self.grid.n_cells
        h = np.zeros((self._m, n + 3))
        h[self._up_rows, self._up_cols] = sens.d_up[self._up_b]
        h[self._dn_rows, self._dn_cols] = sens.d_dn[self._dn_b]
        h[:, n:] = sens.d_theta[self._b]
        return h

    def period_mean(
        self, x0: FloatArray, inflow_vps: float, n_steps: int, *, jacobian: bool = True
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Period-mean h̄, H̄ = ∂h̄/∂x0 (zeros unless ``jacobian``) and the end state (see the
        module doc); no clamping."""
        if n_steps < 1:
            raise ValueError(f"n_steps: {n_steps!r}, must be >= 1")
        n = self.grid.n_cells
        m = self._m
        x = np.array(x0, dtype=float)
        phi = np.eye(n + 3)
        y = np.zeros(2 * m)
        h = np.zeros((2 * m, n + 3))
        for _ in range(n_steps):
            sens = flux_sensitivities(x[:n], x[n:], self.grid, inflow_vps)
            y[:m] += sens.f[self._b]
            x[:n] += self.grid.dt_dx * (sens.f[:-1] - sens.f[1:])
            y[m:] += self.layout.l_eff_m * x[:n][self._cell]
            if jacobian:
                h[:m] += self.flow_jacobian(sens) @ phi
                phi = bands_from_sensitivities(sens, self.grid).dense() @ phi
                h[m:] += self.layout.l_eff_m * phi[self._cell]
        return y / n_steps, h / n_steps, x


def observe_with_jacobian(
    x: ArrayLike, grid: CTMGrid, layout: LoopLayout, inflow_vps: float = 0.0
) -> tuple[FloatArray, FloatArray]:
    """h(x) and H = ∂h/∂x, shape (2m,) and (2m, n+3). See :func:`observe`."""
    return ObservationModel(grid, layout).evaluate(np.asarray(x, float), inflow_vps)


def observe(x: ArrayLike, grid: CTMGrid, layout: LoopLayout, inflow_vps: float = 0.0) -> FloatArray:
    """Predicted loop data h(x) = [f_b for each loop, L_eff·ρ_cell(b) for each loop].

    Args:
        x: State [ρ_1..ρ_n (veh/m), v_fr (m/s), ρ_cr,nor, ρ_cr,sag (veh/m)] (paper eq. 7).
        grid: CTM grid (with ρ_jam).
        layout: Loop positions and effective length.
        inflow_vps: Upstream demand [veh/s]; only the (not assimilated) entrance flow uses it.

    Returns:
        ``[flow (veh/s) × m, occupancy (fraction) × m]``.
    """
    return observe_with_jacobian(x, grid, layout, inflow_vps)[0]


def observe_jacobian(
    x: ArrayLike, grid: CTMGrid, layout: LoopLayout, inflow_vps: float = 0.0
) -> FloatArray:
    """Analytic H = ∂h/∂x (paper eq. 11-12), shape (2m, n+3); flow rows follow the active
    branch of f_b = min(S_b−1, R_b), occupancy rows are L_eff at the observed cell."""
    return observe_with_jacobian(x, grid, layout, inflow_vps)[1]


def observe_period_mean(
    x0: ArrayLike,
    grid: CTMGrid,
    layout: LoopLayout,
    inflow_vps: float,
    n_steps: int,
) -> FloatArray:
    """Period-mean loop data h̄(x0) of the N = ``n_steps`` CTM steps that start at ``x0``.

    ``[mean flux at each loop over steps 1..N (veh/s), mean L_eff·ρ_cell(b) after steps 1..N]``
    with the constant ``inflow_vps`` [veh/s] and no clamping (numpy reference; the EKF
    accumulates the same quantities during its forecasts).
    """
    model = ObservationModel(grid, layout)
    return model.period_mean(np.asarray(x0, float), inflow_vps, n_steps, jacobian=False)[0]


def observe_period_mean_jacobian(
    x0: ArrayLike,
    grid: CTMGrid,
    layout: LoopLayout,
    inflow_vps: float,
    n_steps: int,
) -> FloatArray:
    """Analytic H̄ = ∂h̄/∂x0 = (1/N)·Σ_j H_j·Φ_j, shape (2m, n+3) (see the module doc)."""
    model = ObservationModel(grid, layout)
    return model.period_mean(np.asarray(x0, float), inflow_vps, n_steps)[1]
