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

The parameter vector is ``theta = [v_fr, rho_cr_nor, rho_cr_sag]`` (paper eq. 7, Θ); the grid
and ``rho_jam`` are :class:`CTMGrid`. Stability needs the CFL condition v_fr·Δt_s <= Δp_s (the
backward wave speed w is below v_fr whenever ρ_cr < ρ_jam/2, so this is the binding one);
:func:`jadsumo.scenario.validation.validate` checks it for the EKF's upper bound of v_fr.
Everything is SI: m, s, m/s, veh/m, veh/s. Functions are pure and vectorised over cells.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from jadsumo.numeric import FloatArray
from jadsumo.scenario.schema import Scenario
from jadsumo.truth.profile import sag_sections
from jadsumo.units import veh_km_to_si


@dataclass(frozen=True)
class CTMGrid:
    """The estimator's sag CTM in SI units: the scenario's ``[ctm]`` on its road.

    The one parameter type of the CTM, built from a validated scenario by :meth:`from_scenario`
    (the ranges and the tiling are checked by :func:`jadsumo.scenario.validation.validate`,
    the defaults are those of :class:`jadsumo.scenario.model_sections.CTM`). θ is the CTM's
    state (the EKF estimates it), so the functions of this module take it separately;
    ``theta_ini`` is only its initial value.

    Attributes:
        cell_m: Cell length Δp_s [m].
        n_cells: Number of cells I.
        step_s: Time step Δt_s [s].
        sag_from_cell: First cell of the sag-uphill section (0..n_cells; ``n_cells`` = no sag
            cells). Cells with index ``>= sag_from_cell`` use ``rho_cr_sag``.
        sag_sections: Or (a road with several sags) the sag cells as ``[first, end)`` cell
            ranges, one per section after a sag; empty = ``sag_from_cell`` to the exit.
        rho_jam_vpm: Jam density ρ_jam [veh/m] (known, not estimated).
        theta_ini: Initial θ = [v_fr (m/s), ρ_cr,nor, ρ_cr,sag (veh/m)] (the paper's "ini").
    """

    cell_m: float
    n_cells: int
    step_s: float
    sag_from_cell: int
    rho_jam_vpm: float
    theta_ini: tuple[float, float, float]
    sag_sections: tuple[tuple[int, int], ...] = ()

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> CTMGrid:
        """The scenario's ``[ctm]`` on ``road.length_m``, in SI units: the cells tile the road
        and the sag cells start at ``ctm.sag_cells_from_m`` (a cell boundary); on a road from a
        file they are the cells whose centre lies in a section after a sag
        (:func:`jadsumo.truth.profile.sag_sections`)."""
        c, road = scenario.ctm, scenario.road
        n_cells = round(road.length_m / c.cell_m)
        first = round(c.sag_cells_from_m / c.cell_m)
        sections: tuple[tuple[int, int], ...] = ()
        if road.from_file:  # the cells i with (i + 1/2)·Δp_s in [a, b)
            ranges = [(math.ceil(a / c.cell_m - 0.5), math.ceil(b / c.cell_m - 0.5))
                      for a, b in sag_sections(road)]  # fmt: skip
            sections = tuple((i, j) for i, j in ranges if j > i)
            first = min((i for i, _ in sections), default=n_cells)
        return cls(
            cell_m=c.cell_m,
            n_cells=n_cells,
            step_s=c.step_s,
            sag_from_cell=first,
            rho_jam_vpm=veh_km_to_si(c.rho_jam_veh_km),
            theta_ini=(
                c.v_fr_mps,
                veh_km_to_si(c.rho_cr_nor_veh_km),
                veh_km_to_si(c.rho_cr_sag_veh_km),
            ),
            sag_sections=sections,
        )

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
        cells = np.arange(self.n_cells)
        flags = cells >= self.sag_from_cell
        if self.sag_sections:
            flags = np.zeros(self.n_cells, dtype=bool)
            for first, end in self.sag_sections:
                flags |= (cells >= first) & (cells < end)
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


def sending(rho: FloatArray, v_fr: float | FloatArray, rho_cr_cells: FloatArray) -> FloatArray:
    """Sending flow (demand) S_i = min(v_fr·ρ_i, v_fr·ρ_cr,i) [veh/s]."""
    return np.minimum(v_fr * rho, v_fr * rho_cr_cells)


def receiving(
    rho: FloatArray, v_fr: float | FloatArray, rho_cr_cells: FloatArray, rho_jam: float
) -> FloatArray:
    """Receiving flow (supply) R_i = min(q_c,i, w_i·(ρ_jam − ρ_i)) [veh/s]."""
    q_c = v_fr * rho_cr_cells
    return np.minimum(q_c, q_c / (rho_jam - rho_cr_cells) * (rho_jam - rho))


def _check_inflow(inflow_vps: float) -> None:
    if not (inflow_vps >= 0.0 and math.isfinite(inflow_vps)):
        raise ValueError(f"inflow_vps: {inflow_vps!r} veh/s, must be finite and >= 0")


def fluxes(rho: FloatArray, theta: ArrayLike, grid: CTMGrid, inflow_vps: float) -> FloatArray:
    """Fluxes across the n_cells + 1 boundaries [veh/s].

    ``f[0] = min(inflow, R_0)``, ``f[i] = min(S_i−1, R_i)``, ``f[-1] = S_last`` (free outflow).
    """
    _check_inflow(inflow_vps)
    th = np.asarray(theta, dtype=float)
    v = float(th[0])
    rc = grid.rho_cr_cells(th)
    s = sending(rho, v, rc)
    r = receiving(rho, v, rc, grid.rho_jam_vpm)
    f = np.empty(grid.n_cells + 1)
    f[0] = min(inflow_vps, r[0])
    np.minimum(s[:-1], r[1:], out=f[1:-1])
    f[-1] = s[-1]
    return f


def ensemble_fluxes(
    rho: FloatArray, theta: FloatArray, grid: CTMGrid, inflow_vps: float
) -> FloatArray:
    """:func:`fluxes` of many states at once: ``rho`` (members, n_cells), ``theta`` (members, 3),
    one row of fluxes per member, shape (members, n_cells + 1) [veh/s]; row k equals
    ``fluxes(rho[k], theta[k], grid, inflow_vps)``."""
    _check_inflow(inflow_vps)
    v = theta[:, :1]
    rc = np.where(grid.is_sag, theta[:, 2:3], theta[:, 1:2])
    s = sending(rho, v, rc)
    r = receiving(rho, v, rc, grid.rho_jam_vpm)
    f = np.empty((rho.shape[0], grid.n_cells + 1))
    np.minimum(inflow_vps, r[:, 0], out=f[:, 0])
    np.minimum(s[:, :-1], r[:, 1:], out=f[:, 1:-1])
    f[:, -1] = s[:, -1]
    return f


def ctm_step(rho: FloatArray, theta: ArrayLike, grid: CTMGrid, inflow_vps: float) -> FloatArray:
    """One CTM step: ρ(k+1) = ρ(k) + Δt_s/Δp_s·(f_in − f_out) [veh/m] (paper eq. 8, f(·))."""
    f = fluxes(rho, theta, grid, inflow_vps)
    return rho + grid.dt_dx * (f[:-1] - f[1:])
