"""State prediction for the shadow trajectory: the CTM run forward from the estimate, and the
equilibrium speed of each predicted cell (paper eq. 13).

Pure numpy. Future inflow comes from an :class:`InflowForecast`; the default is
:func:`persistence` of the last measured entrance flow. SI units throughout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from jadsumo.estimation.ctm import CTMGrid, ctm_step, wave_speed
from jadsumo.numeric import FloatArray

JAM_SPEED_MPS = 15.0
"""A speed [m/s] below which traffic counts as jammed: a 60-s loop speed (estimation scores), a
cell's equilibrium speed (the trigger dispatch), the twin AbV's lowest speed (outcome)."""


def equilibrium_speed(rho: ArrayLike, theta: ArrayLike, grid: CTMGrid) -> FloatArray:
    """Equilibrium speed v_e,i = q(ρ_i)/ρ_i of each cell's triangular FD [m/s] (paper eq. 13).

    ``q(ρ) = min(v_fr·ρ, w_i·(ρ_jam − ρ))`` with ``w_i = q_c,i/(ρ_jam − ρ_cr,i)``, so
    ``v_e = v_fr`` for ``ρ <= ρ_cr,i`` and ``w_i·(ρ_jam − ρ)/ρ`` above. Limits: ``v_fr`` at
    ``ρ <= 0`` (an empty cell), 0 at ``ρ >= ρ_jam``.

    Args:
        rho: Densities [veh/m], shape ``(..., n_cells)`` (e.g. one state or a stack of states).
        theta: ``[v_fr, rho_cr_nor, rho_cr_sag]`` [m/s, veh/m, veh/m].
        grid: The CTM grid (which cells are sag cells, ρ_jam).

    Returns:
        v_e [m/s], same shape as ``rho``.
    """
    r = np.asarray(rho, dtype=np.float64)
    if r.shape[-1:] != (grid.n_cells,):
        raise ValueError(f"rho: shape {r.shape}, last axis must be n_cells = {grid.n_cells}")
    th = np.asarray(theta, dtype=np.float64)
    v_fr = float(th[0])
    rc = grid.rho_cr_cells(th)
    rho_jam = grid.rho_jam_vpm
    w = np.asarray(wave_speed(v_fr, rc, rho_jam), dtype=np.float64)
    room = np.maximum(rho_jam - r, 0.0)
    with np.errstate(over="ignore"):  # a density of ~1e-300 veh/m: inf, then min(v_fr, inf)
        cong = np.divide(w * room, r, out=np.full(r.shape, np.inf), where=r > 0.0)
    out: FloatArray = np.minimum(v_fr, cong)
    return out


class InflowForecast(Protocol):
    """Future entrance flow for the prediction: ``forecast(k)`` [veh/s] during step k.

    Step k is the interval [t + kΔt_s, t + (k+1)Δt_s) after the current time t.
    """

    def __call__(self, k: int, /) -> float:
        """Entrance flow [veh/s] during prediction step ``k`` (0-based)."""
        ...


@dataclass(frozen=True)
class Persistence:
    """The constant forecast ``q`` [veh/s] at every step (the last measured entrance flow)."""

    q_vps: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.q_vps) and self.q_vps >= 0.0):
            raise ValueError(f"inflow_vps: {self.q_vps!r} veh/s, must be finite and >= 0")

    def __call__(self, k: int, /) -> float:
        """``q_vps`` whatever the step."""
        return self.q_vps


def persistence(q_vps: float) -> Persistence:
    """Persistence forecast: the future inflow stays at ``q_vps`` [veh/s] (models.md §5)."""
    return Persistence(float(q_vps))


def predict_states(
    rho0: ArrayLike,
    theta: ArrayLike,
    grid: CTMGrid,
    inflow_vps: float | InflowForecast,
    n_steps: int,
) -> FloatArray:
    """Future CTM states from the current estimate (input of eqs. 13-15).

    Args:
        rho0: Current density estimate [veh/m], shape ``(n_cells,)``.
        theta: ``[v_fr, rho_cr_nor, rho_cr_sag]``, held constant over the horizon.
        grid: CTM grid (Δt_s is the prediction step).
        inflow_vps: Future entrance flow: a number [veh/s] means :func:`persistence` of it; any
            callable ``k -> veh/s`` (an :class:`InflowForecast`) is used as is.
        n_steps: Number of CTM steps (horizon = ``n_steps·Δt_s``).

    Returns:
        Densities [veh/m], shape ``(n_steps + 1, n_cells)``; row k is the state at t + kΔt_s
        (row 0 = ``rho0``).
    """
    rho = np.array(rho0, dtype=np.float64)
    if rho.shape != (grid.n_cells,):
        raise ValueError(f"rho0: shape {rho.shape}, expected ({grid.n_cells},)")
    if n_steps < 0:
        raise ValueError(f"n_steps: {n_steps!r}, must be >= 0")
    forecast = inflow_vps if callable(inflow_vps) else persistence(inflow_vps)
    th = np.asarray(theta, dtype=np.float64)
    out = np.empty((n_steps + 1, grid.n_cells))
    out[0] = rho
    for k in range(n_steps):
        out[k + 1] = ctm_step(out[k], th, grid, float(forecast(k)))
    return out
