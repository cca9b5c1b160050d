"""Sag cell transmission model: Daganzo's CTM with sag cells (reference/models.md §3).

The road is cut into ``n_cells`` cells of ``cell_m`` metres; cells with index ``>= sag_from_cell``
(the sag-uphill section) use the critical density ``rho_cr_sag``, the others ``rho_cr_nor``. Every
cell has a triangular fundamental diagram with common free-flow speed ``v_fr`` and jam density
``rho_jam``::

    q_c,i = v_fr·ρ_cr,i              w_i = q_c,i / (ρ_jam − ρ_cr,i)
    S_i   = min(v_fr·ρ_i, q_c,i)     R_i = min(q_c,i, w_i·(ρ_jam − ρ_i))
    f_i   = min(S_i−1, R_i)          flux across boundary i (cells i−1 → i)
    ρ_i(k+1) = ρ_i(k) + Δt_s/Δp_s · (f_i − f_i+1)

Boundary ``i`` (0..n) is the upstream edge of cell ``i``; boundary ``n`` is the exit. Upstream
boundary condition: ``f_0 = min(inflow, R_0)`` (inflow [veh/s] from the entrance loop; demand that
cell 0 cannot receive is dropped, there is no point queue). Downstream: free outflow,
``f_n = S_n−1``. No capacity drop (the ρ_cr,sag estimate absorbs it).

The parameter vector is ``theta = [v_fr, rho_cr_nor, rho_cr_sag]`` (paper eq. 7, Θ). Everything is
SI: m, s, m/s, veh/m, veh/s. Functions are pure and vectorised over cells.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from jadsumo.numeric import FloatArray

_TILE_TOL = 1e-9


def _cells(length_m: float, cell_m: float) -> int | None:
    """``length_m / cell_m`` if it is an integer to 1e-9, else None."""
    ratio = length_m / cell_m
    k = round(ratio)
    return k if abs(ratio - k) <= _TILE_TOL * max(1.0, abs(ratio)) else None


@dataclass(frozen=True)
class CTMGrid:
    """Cells and time step of the sag CTM.

    Attributes:
        cell_m: Cell length Δp_s [m].
        n_cells: Number of cells I.
        step_s: Time step Δt_s [s].
        sag_from_cell: First cell of the sag-uphill section (0..n_cells; ``n_cells`` = no sag
            cells). Cells with index ``>= sag_from_cell`` use ``rho_cr_sag``.
    """

    cell_m: float
    n_cells: int
    step_s: float
    sag_from_cell: int

    def __post_init__(self) -> None:
        if not (math.isfinite(self.cell_m) and self.cell_m > 0):
            raise ValueError(f"ctm.cell_m: {self.cell_m!r} m, must be > 0")
        if not (math.isfinite(self.step_s) and self.step_s > 0):
            raise ValueError(f"ctm.step_s: {self.step_s!r} s, must be > 0")
        if self.n_cells < 1:
            raise ValueError(f"ctm.n_cells: {self.n_cells!r}, must be >= 1")
        if not 0 <= self.sag_from_cell <= self.n_cells:
            raise ValueError(
                f"ctm.sag_from_cell: {self.sag_from_cell!r}, must be in [0, {self.n_cells}]"
            )

    @classmethod
    def from_road(
        cls, length_m: float, cell_m: float, step_s: float, sag_cells_from_m: float
    ) -> CTMGrid:
        """Grid for a road of ``length_m`` [m] whose sag cells start at ``sag_cells_from_m`` [m].

        Raises:
            ValueError: if the cells do not tile the road exactly or ``sag_cells_from_m`` is not a
                cell boundary in [0, length_m]; the message names the field and the allowed range.
        """
        if not (math.isfinite(cell_m) and cell_m > 0):
            raise ValueError(f"ctm.cell_m: {cell_m!r} m, must be > 0")
        n = _cells(length_m, cell_m)
        if n is None or n < 1:
            raise ValueError(
                f"ctm.cell_m: {cell_m:g} m does not tile road.length_m = {length_m:g} m "
                f"({length_m:g}/{cell_m:g} = {length_m / cell_m:.6g}); need an integer >= 1"
            )
        k = _cells(sag_cells_from_m, cell_m) if 0.0 <= sag_cells_from_m <= length_m else None
        if k is None:
            raise ValueError(
                f"ctm.sag_cells_from_m: {sag_cells_from_m:g} m must be a cell boundary "
                f"(multiple of ctm.cell_m = {cell_m:g} m) in [0, {length_m:g}] m"
            )
        return cls(cell_m=float(cell_m), n_cells=n, step_s=float(step_s), sag_from_cell=k)

    @property
    def length_m(self) -> float:
        """Road length [m]."""
        return self.cell_m * self.n_cells

    @property
    def dt_dx(self) -> float:
        """Δt_s/Δp_s [s/m]."""
        return self.step_s / self.cell_m

    @cached_property
    def is_sag(self) -> NDArray[np.bool_]:
        """Per-cell flag: True for sag-uphill cells (read-only)."""
        flags = np.arange(self.n_cells) >= self.sag_from_cell
        flags.setflags(write=False)
        return flags

    @cached_property
    def boundary_sag(self) -> tuple[FloatArray, FloatArray]:
        """Per boundary j, 1.0 if cell j−1 (first) / cell j (second) is a sag cell, else 0.0."""
        sag = self.is_sag.astype(float)
        flags = np.concatenate([[0.0], sag]), np.concatenate([sag, [0.0]])
        for a in flags:
            a.setflags(write=False)
        return flags

    @cached_property
    def edges_m(self) -> FloatArray:
        """Positions of the n_cells + 1 cell boundaries [m] (read-only)."""
        edges = np.arange(self.n_cells + 1, dtype=np.float64) * self.cell_m
        edges.setflags(write=False)
        return edges

    def rho_cr_cells(self, theta: ArrayLike) -> FloatArray:
        """Critical density of every cell [veh/m] for ``theta = [v_fr, rho_cr_nor, rho_cr_sag]``."""
        th = np.asarray(theta, dtype=float)
        out: FloatArray = np.where(self.is_sag, th[2], th[1])
        return out


def capacity(v_fr: float | FloatArray, rho_cr: float | FloatArray) -> float | FloatArray:
    """Capacity q_c = v_fr·ρ_cr [veh/s]."""
    return v_fr * rho_cr


def wave_speed(
    v_fr: float | FloatArray, rho_cr: float | FloatArray, rho_jam: float
) -> float | FloatArray:
    """Backward wave speed w = q_c/(ρ_jam − ρ_cr) [m/s] (positive number, waves move upstream)."""
    return v_fr * rho_cr / (rho_jam - rho_cr)


@dataclass(frozen=True)
class FDParams:
    """Triangular fundamental diagram of the sag CTM (SI: m/s and veh/m).

    Example: ``FDParams(27.0, 23 * VEH_KM, 18 * VEH_KM, 142.9 * VEH_KM)`` has capacities
    2236 and 1750 veh/h and wave speeds 18.6 and 14.0 km/h.
    """

    v_fr_mps: float
    rho_cr_nor_vpm: float
    rho_cr_sag_vpm: float
    rho_jam_vpm: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.v_fr_mps) and self.v_fr_mps > 0):
            raise ValueError(f"ctm.v_fr_mps: {self.v_fr_mps!r} m/s, must be > 0")
        if not (math.isfinite(self.rho_jam_vpm) and self.rho_jam_vpm > 0):
            raise ValueError(f"ctm.rho_jam_vpm: {self.rho_jam_vpm!r} veh/m, must be > 0")
        for name in ("rho_cr_nor_vpm", "rho_cr_sag_vpm"):
            value = getattr(self, name)
            if not 0 < value < self.rho_jam_vpm:
                raise ValueError(
                    f"ctm.{name}: {value!r} veh/m, must be in (0, rho_jam = {self.rho_jam_vpm:g})"
                )

    @classmethod
    def from_theta(cls, theta: ArrayLike, rho_jam_vpm: float) -> FDParams:
        """From ``theta = [v_fr, rho_cr_nor, rho_cr_sag]``."""
        v, nor, sag = (float(t) for t in np.asarray(theta, dtype=float))
        return cls(v, nor, sag, float(rho_jam_vpm))

    @property
    def theta(self) -> FloatArray:
        """``[v_fr, rho_cr_nor, rho_cr_sag]`` (paper eq. 7, Θ)."""
        return np.array([self.v_fr_mps, self.rho_cr_nor_vpm, self.rho_cr_sag_vpm])

    @property
    def q_cap_nor_vps(self) -> float:
        """Capacity of normal cells [veh/s]."""
        return self.v_fr_mps * self.rho_cr_nor_vpm

    @property
    def q_cap_sag_vps(self) -> float:
        """Capacity of sag cells [veh/s]."""
        return self.v_fr_mps * self.rho_cr_sag_vpm

    @property
    def w_nor_mps(self) -> float:
        """Backward wave speed of normal cells [m/s]."""
        return float(wave_speed(self.v_fr_mps, self.rho_cr_nor_vpm, self.rho_jam_vpm))

    @property
    def w_sag_mps(self) -> float:
        """Backward wave speed of sag cells [m/s]."""
        return float(wave_speed(self.v_fr_mps, self.rho_cr_sag_vpm, self.rho_jam_vpm))


def check_cfl(grid: CTMGrid, v_fr: float) -> None:
    """Raise ValueError unless v_fr·Δt_s <= Δp_s (CFL condition of the CTM).

    The backward wave speed w is below v_fr whenever ρ_cr < ρ_jam/2, so this is the binding one.
    """
    if v_fr * grid.step_s > grid.cell_m * (1.0 + 1e-12):
        raise ValueError(
            f"ctm.step_s: v_fr*step_s = {v_fr * grid.step_s:.6g} m exceeds cell_m = "
            f"{grid.cell_m:.6g} m (CFL); need step_s <= {grid.cell_m / v_fr:.6g} s "
            f"for v_fr = {v_fr:.6g} m/s"
        )


def sending(rho: FloatArray, v_fr: float, rho_cr_cells: FloatArray) -> FloatArray:
    """Sending flow (demand) S_i = min(v_fr·ρ_i, v_fr·ρ_cr,i) [veh/s]."""
    return np.minimum(v_fr * rho, v_fr * rho_cr_cells)


def receiving(rho: FloatArray, v_fr: float, rho_cr_cells: FloatArray, rho_jam: float) -> FloatArray:
    """Receiving flow (supply) R_i = min(q_c,i, w_i·(ρ_jam − ρ_i)) [veh/s]."""
    q_c = v_fr * rho_cr_cells
    return np.minimum(q_c, q_c / (rho_jam - rho_cr_cells) * (rho_jam - rho))


def _check_inflow(inflow_vps: float) -> None:
    if not (inflow_vps >= 0.0 and math.isfinite(inflow_vps)):
        raise ValueError(f"inflow_vps: {inflow_vps!r} veh/s, must be finite and >= 0")


def fluxes(
    rho: FloatArray, theta: ArrayLike, grid: CTMGrid, rho_jam: float, inflow_vps: float
) -> FloatArray:
    """Fluxes across the n_cells + 1 boundaries [veh/s].

    ``f[0] = min(inflow, R_0)``, ``f[i] = min(S_i−1, R_i)``, ``f[-1] = S_last`` (free outflow).
    """
    _check_inflow(inflow_vps)
    th = np.asarray(theta, dtype=float)
    v = float(th[0])
    rc = grid.rho_cr_cells(th)
    s = sending(rho, v, rc)
    r = receiving(rho, v, rc, rho_jam)
    f = np.empty(grid.n_cells + 1)
    f[0] = min(inflow_vps, r[0])
    np.minimum(s[:-1], r[1:], out=f[1:-1])
    f[-1] = s[-1]
    return f


def ctm_step(
    rho: FloatArray, theta: ArrayLike, grid: CTMGrid, rho_jam: float, inflow_vps: float
) -> FloatArray:
    """One CTM step: ρ(k+1) = ρ(k) + Δt_s/Δp_s·(f_in − f_out) [veh/m] (paper eq. 8, f(·))."""
    f = fluxes(rho, theta, grid, rho_jam, inflow_vps)
    return rho + grid.dt_dx * (f[:-1] - f[1:])
