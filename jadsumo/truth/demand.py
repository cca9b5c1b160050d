"""Arrival times at the entrance from a piecewise-linear mean inflow (pure numpy, seeded).

The mean inflow q(t) [veh/s] is linear between the knots of ``[demand]`` and constant after the
last one. Its integral Λ(t) is the expected number of arrivals by t. Arrivals are

* ``"poisson"``: a non-homogeneous Poisson process, drawn by time rescaling — unit-rate
  exponential gaps E_k, arrival k at Λ⁻¹(E_1 + … + E_k);
* ``"uniform"``: evenly spaced in Λ, arrival k at Λ⁻¹(k − ½) (a deterministic reference; the
  paper's corridor does not break down at 2000 veh/h with these).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np

from jadsumo.numeric import FloatArray


def cumulative_demand(
    t_s: FloatArray, knots_s: FloatArray, flow_vps: FloatArray, horizon_s: float
) -> FloatArray:
    """Λ(t) = ∫₀ᵗ q(τ) dτ [veh] for the piecewise-linear q, exactly (trapezoids are exact)."""
    grid = np.union1d(np.asarray(knots_s, dtype=float), [horizon_s])
    grid = grid[grid <= horizon_s]
    q_grid = np.interp(grid, knots_s, flow_vps)
    lam_grid = np.concatenate(([0.0], np.cumsum(np.diff(grid) * (q_grid[1:] + q_grid[:-1]) / 2)))
    t = np.asarray(t_s, dtype=float)
    # inside each linear piece Λ is quadratic: integrate from the piece's start
    idx = np.clip(np.searchsorted(grid, t, side="right") - 1, 0, len(grid) - 1)
    q0 = q_grid[idx]
    q_t = np.interp(t, knots_s, flow_vps)
    out: FloatArray = lam_grid[idx] + (t - grid[idx]) * (q0 + q_t) / 2
    return out


def arrival_times(
    knots_s: Sequence[float] | FloatArray,
    flow_veh_h: Sequence[float] | FloatArray,
    horizon_s: float,
    kind: Literal["poisson", "uniform"],
    rng: np.random.Generator,
    resolution_s: float = 0.01,
) -> FloatArray:
    """Arrival times [s] in [0, horizon_s), sorted.

    Args:
        knots_s: times of the piecewise-linear demand profile [s], starting at 0.
        flow_veh_h: mean inflow at the knots [veh/h].
        horizon_s: end of the simulation [s].
        kind: ``"poisson"`` (random, seeded by ``rng``) or ``"uniform"``.
        rng: the random generator (use ``np.random.default_rng(seed)``).
        resolution_s: grid on which Λ is inverted (linear interpolation between exact values).
    """
    knots = np.asarray(knots_s, dtype=float)
    flow = np.asarray(flow_veh_h, dtype=float) / 3600.0
    grid = np.arange(0.0, horizon_s + resolution_s, resolution_s)
    lam = cumulative_demand(grid, knots, flow, horizon_s)
    total = float(lam[-1])
    if kind == "poisson":
        n_draw = int(total + 10 * np.sqrt(total + 1) + 10)
        marks = np.cumsum(rng.exponential(1.0, size=n_draw))
        marks = marks[marks < total]
    else:
        marks = np.arange(0.5, total, 1.0)
    # Λ is non-decreasing; where q = 0 it is flat, and np.interp then picks the first grid point
    times: FloatArray = np.interp(marks, lam, grid)
    return times[times < horizon_s]
