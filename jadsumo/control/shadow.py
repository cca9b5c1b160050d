"""The shadow trajectory and the absorbing end time t_ep (paper eqs. 13-16).

Pure numpy, no SUMO import (paper §III-B; reference/models.md §5). The control law that uses
t_ep is :mod:`jadsumo.control.law`.

At the current time t (just after an analysis of the estimator) the CTM is run forward from the
estimate (:func:`jadsumo.control.forecast.predict_states`, future inflow from an
:class:`~jadsumo.control.forecast.InflowForecast`, default
:func:`~jadsumo.control.forecast.persistence` of the last measured entrance flow). A virtual,
uncontrolled AbV (the *shadow*) moves through the predicted cells at the equilibrium speed
``v_e,i = q(ρ_i)/ρ_i`` of its cell (:func:`jadsumo.control.forecast.equilibrium_speed`), the
cell's speed at the start of each step Δt_s holding for the whole step and the step being split
at cell boundaries (:func:`shadow_trajectory`). The predicted absorbing end time ``t_ep`` is
when the shadow reaches the fixed absorbing end point ``p_ep`` (eq. 16). After JAD starts the
shadow's position is carried from one observation period to the next (:func:`advance_shadow`);
only the AbV's position at JAD start seeds it.

Choices where the paper is silent (all documented at the functions):

* several cell boundaries crossed in one step Δt_s (a CFL number below 1 allows it when cells are
  short): eqs. 14-15 are applied repeatedly, each cell's own v_e for the time spent in it.
* ``v_e = 0`` (a fully jammed cell): the shadow waits where it is until the cell's predicted
  speed becomes positive.
* downstream of the road's exit the shadow moves at v_fr (the CTM has a free-outflow boundary).

Units: SI throughout (m, s, m/s, m/s², veh/m, veh/s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from jadsumo.control.forecast import equilibrium_speed
from jadsumo.estimation.ctm import CTMGrid
from jadsumo.numeric import FloatArray

__all__ = [
    "ShadowResult",
    "advance_shadow",
    "shadow_from_speeds",
    "shadow_trajectory",
]


@dataclass(frozen=True, eq=False)
class ShadowResult:
    """A predicted shadow trajectory of the AbV.

    Attributes:
        times_s: t0 + kΔt_s [s], k = 0..K (read-only).
        positions_m: Shadow position at ``times_s`` [m] (read-only; ``[0] = p0``).
        t_ep_s: Predicted absorbing end time [s] (eq. 16): when the shadow reaches ``p_ep``,
            exact for the piecewise-constant speed model; ``None`` if it does not within the
            horizon, or if it starts at or beyond ``p_ep`` (eq. 16 needs t_ep > t0).
        carried_m: Position at ``t0 + carry_s`` [m] if ``carry_s`` was given, else ``None``.
        carried_v_mps: Speed at ``t0 + carry_s`` [m/s] for a shadow with a speed state
            (:mod:`jadsumo.control.shadow_bounded`); ``None`` for the paper's shadow, whose
            speed is its cell's.
        waypoints: ``(x_m, t_s)`` points before p_ep the AbV is to reach no earlier than
            ``t_s`` (``jad.waypoints = "loops"``,
            :func:`jadsumo.control.count_end.count_waypoints`); empty otherwise.
    """

    times_s: FloatArray
    positions_m: FloatArray
    t_ep_s: float | None
    carried_m: float | None
    carried_v_mps: float | None = None
    waypoints: tuple[tuple[float, float], ...] = ()


def _cell_of(p: float, grid: CTMGrid) -> int:
    """Index of the cell holding ``p`` (a boundary belongs to the downstream cell); n past the
    exit."""
    if p >= grid.length_m:
        return grid.n_cells
    edges = grid.edges_m
    i = min(int(p // grid.cell_m), grid.n_cells - 1)
    while i > 0 and p < edges[i]:
        i -= 1
    while i < grid.n_cells and p >= edges[i + 1]:
        i += 1
    return i


def _move(
    p: float,
    i: int,
    tau: float,
    v_cells: FloatArray,
    v_exit: float,
    edges: FloatArray,
    p_ep: float,
    t_start: float,
) -> tuple[float, int, float | None]:
    """Move the shadow for ``tau`` [s] through cells of constant speeds ``v_cells`` (eqs. 13-15).

    Returns the new position, cell index and the time p_ep was reached (or None).
    """
    n = v_cells.shape[0]
    remaining = tau
    elapsed = 0.0
    hit: float | None = None
    while remaining > 0.0:
        v = float(v_cells[i]) if i < n else v_exit
        if not v > 0.0:  # stopped (v_e = 0): the shadow waits for the rest of the step
            break
        p_db = float(edges[i + 1]) if i < n else math.inf  # downstream boundary of cell i
        d = max(p_db - p, 0.0)
        if v * remaining > d:  # eq. 14, first case: p_temp passes the boundary
            seg_t = d / v  # eq. 15, Δt'_s
            p_new = p_db
            i_new = i + 1
        else:  # eq. 13/14, second case: stays in the cell
            seg_t = remaining
            p_new = min(p + v * remaining, p_db)
            i_new = i
        if hit is None and p < p_ep <= p_new:
            hit = t_start + elapsed + (p_ep - p) / v
        p, i = p_new, i_new
        elapsed += seg_t
        remaining -= seg_t
    return p, i, hit


def _split_duration(duration_s: float, step_s: float) -> tuple[int, float]:
    """``duration_s`` as full steps plus a remainder in [0, step_s) (multiples to 1e-9)."""
    q = duration_s / step_s
    k = round(q)
    if abs(q - k) <= 1e-9 * max(1.0, q):
        return int(k), 0.0
    k = math.floor(q)
    return k, duration_s - k * step_s


def _check_speeds(speeds: ArrayLike, grid: CTMGrid) -> FloatArray:
    v = np.asarray(speeds, dtype=np.float64)
    if v.ndim != 2 or v.shape[0] < 1 or v.shape[1] != grid.n_cells:
        raise ValueError(f"states: shape {v.shape}, expected (n_rows >= 1, {grid.n_cells})")
    return v


def _check_p0(p0_m: float) -> None:
    if not (math.isfinite(p0_m) and p0_m >= 0.0):
        raise ValueError(f"p0_m: {p0_m!r} m, must be finite and >= 0")


def _carry(p0: float, speeds: FloatArray, grid: CTMGrid, v_exit: float, duration_s: float) -> float:
    """Shadow position after ``duration_s`` through the rows of ``speeds``."""
    if not (math.isfinite(duration_s) and duration_s >= 0.0):
        raise ValueError(f"duration_s: {duration_s!r} s, must be finite and >= 0")
    n_full, rem = _split_duration(duration_s, grid.step_s)
    n_rows = speeds.shape[0]
    horizon = (n_rows - 1) * grid.step_s
    if n_full + (1 if rem > 0.0 else 0) > n_rows - 1:
        raise ValueError(
            f"duration_s: {duration_s:g} s exceeds the prediction horizon {horizon:g} s "
            f"({n_rows - 1} steps of {grid.step_s:g} s)"
        )
    p, i = p0, _cell_of(p0, grid)
    edges = grid.edges_m
    for k in range(n_full):
        p, i, _ = _move(p, i, grid.step_s, speeds[k], v_exit, edges, math.inf, 0.0)
    if rem > 0.0:
        p, i, _ = _move(p, i, rem, speeds[n_full], v_exit, edges, math.inf, 0.0)
    return p


def shadow_from_speeds(
    p0_m: float,
    t0_s: float,
    speeds: ArrayLike,
    grid: CTMGrid,
    v_exit_mps: float,
    p_ep_m: float,
    carry_s: float | None = None,
) -> ShadowResult:
    """Shadow trajectory through given cell speeds (eqs. 13-16); see :func:`shadow_trajectory`.

    Args:
        p0_m: Shadow position at t0 [m].
        t0_s: Current time t [s].
        speeds: Cell speeds [m/s], shape ``(K + 1, n_cells)``; row k holds during
            [t0 + kΔt_s, t0 + (k+1)Δt_s) (row K, the end of the horizon, is not used).
        grid: CTM grid (cell boundaries and Δt_s).
        v_exit_mps: Speed downstream of the road's exit [m/s].
        p_ep_m: Absorbing end point [m].
        carry_s: If given, also return the position at ``t0 + carry_s`` (<= K·Δt_s).
    """
    _check_p0(p0_m)
    v = _check_speeds(speeds, grid)
    n_rows = v.shape[0]
    times = t0_s + grid.step_s * np.arange(n_rows, dtype=np.float64)
    pos = np.empty(n_rows)
    pos[0] = p0_m
    p, i = float(p0_m), _cell_of(p0_m, grid)
    edges = grid.edges_m
    t_ep: float | None = None
    for k in range(n_rows - 1):
        p, i, hit = _move(p, i, grid.step_s, v[k], v_exit_mps, edges, p_ep_m, float(times[k]))
        pos[k + 1] = p
        if t_ep is None and hit is not None:
            t_ep = hit
    carried = None if carry_s is None else _carry(p0_m, v, grid, v_exit_mps, carry_s)
    times.setflags(write=False)
    pos.setflags(write=False)
    return ShadowResult(times_s=times, positions_m=pos, t_ep_s=t_ep, carried_m=carried)


def shadow_trajectory(
    p0_m: float,
    t0_s: float,
    states: ArrayLike,
    grid: CTMGrid,
    theta: ArrayLike,
    p_ep_m: float,
    carry_s: float | None = None,
) -> ShadowResult:
    """Shadow trajectory of the AbV and the predicted absorbing end time (paper eqs. 13-16).

    Each step Δt_s the shadow moves at the equilibrium speed of its cell in the state at the
    start of the step: ``p_temp = p + v_e,i·Δt_s`` (eq. 13). If ``p_temp`` passes the
    downstream boundary ``p_db`` of cell i, the step is split: ``Δt' = (p_db − p)/v_e,i``
    (eq. 15) in cell i, the rest ``Δt_s − Δt'`` at the next cell's v_e (eq. 14); this is repeated
    when the rest crosses further boundaries. A cell with ``v_e = 0`` holds the shadow until its
    speed is positive again. Past the exit the shadow moves at v_fr.

    ``t_ep`` (eq. 16) is interpolated inside the segment where the shadow passes ``p_ep``:
    ``t_ep = t_seg + (p_ep − p_seg)/v_e``, exact for this piecewise-constant speed model.

    Args:
        p0_m: Shadow position at t0 [m] (the AbV's position at JAD start, later the carried
            shadow position, see :func:`advance_shadow`).
        t0_s: Current time t [s].
        states: Predicted densities [veh/m], shape ``(K + 1, n_cells)``, row k at t0 + kΔt_s
            (from :func:`jadsumo.control.forecast.predict_states`).
        grid: CTM grid (with ρ_jam).
        theta: ``[v_fr, rho_cr_nor, rho_cr_sag]`` used for the prediction.
        p_ep_m: Absorbing end point [m].
        carry_s: If given (e.g. ΔT_m), also return the position at exactly ``t0 + carry_s``.

    Returns:
        Positions at t0 + kΔt_s, t_ep (``None`` if p_ep is not reached within K·Δt_s or
        ``p0 >= p_ep``; a caller whose carried shadow has passed p_ep keeps its last t_ep), and
        the carried position.
    """
    speeds = equilibrium_speed(np.asarray(states, dtype=np.float64), theta, grid)
    v_fr = float(np.asarray(theta, dtype=np.float64)[0])
    return shadow_from_speeds(p0_m, t0_s, speeds, grid, v_fr, p_ep_m, carry_s)


def advance_shadow(
    p_m: float,
    states: ArrayLike,
    grid: CTMGrid,
    theta: ArrayLike,
    duration_s: float,
) -> float:
    """Carry the shadow forward by ``duration_s`` [s] through predicted states (eqs. 13-15).

    Used between observation periods: the shadow at t, moved through the states predicted at t,
    gives its position at ``t + ΔT_m``, the start of the next prediction. ``duration_s`` need not
    be a multiple of Δt_s (the last partial step uses the row it starts in), but must not exceed
    the horizon ``K·Δt_s`` of ``states`` (shape ``(K + 1, n_cells)``).

    Returns:
        The shadow position [m] at ``t + duration_s``.
    """
    _check_p0(p_m)
    speeds = _check_speeds(equilibrium_speed(states, theta, grid), grid)
    v_fr = float(np.asarray(theta, dtype=np.float64)[0])
    return _carry(float(p_m), speeds, grid, v_fr, duration_s)
