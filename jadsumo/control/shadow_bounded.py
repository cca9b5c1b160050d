"""The shadow trajectory with bounded acceleration: the AbV's shadow cannot leave a queue faster
than the AbV itself can accelerate on the road's grade (``jad.shadow = "bounded"``).

The paper's shadow (:mod:`jadsumo.control.shadow`, eqs. 13-15) takes the equilibrium speed
``v_e,i`` of its cell the moment it enters it. Out of a queue that is a jump from the queue's
speed to free flow at a cell boundary, which no vehicle can make: on this road the queue's head
stands where the upgrade begins, and vehicles leave it accelerating slowly uphill (the diagnosis
of the end-point bias in ``docs/experiments.md``). Here the shadow is a point with a speed
state: every sub-step h (``SUBSTEPS`` per CTM step Δt_s) it takes

    v ← min(v_e,i(t), v + a_free(v, p)·h),   a_free = α·(1 − (v/v_des)^δ) − θ·G(p),

the free-road term of the AbV's own IDM+ (eqs. 2-4) with the road gradient and no gradient
compensation (its rate λ is ≤ 5e-4 1/s: it builds over minutes, not over the seconds a vehicle
takes to leave the queue). It brakes at once to a slower cell (as eqs. 13-15 do) and never
accelerates beyond what its engine allows; in free flow it holds the cell's v_e as the paper's
shadow does. Positions follow the trapezoidal rule while it accelerates and its new speed while
it brakes; a sub-step that runs into a slower cell continues from the cell's edge at that
cell's speed (as eq. 15 splits a step); t_ep is interpolated inside the sub-step in which the
shadow passes p_ep. This is an approximation at the sub-step's resolution (h = 0.25 s:
≤ 7 m at free-flow speed), not the exact event algorithm of the paper's piecewise-constant
model, and it carries the shadow's speed from one period to the next with its position.

:func:`shadow_through` chooses between the two by ``jad.shadow`` (the controller's
prediction and its offline replay).

Pure Python on scalars (about 7 200 sub-steps over a 30-min horizon, a few ms). SI units.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from jadsumo.control.forecast import equilibrium_speed
from jadsumo.control.shadow import ShadowResult
from jadsumo.control.shadow import shadow_trajectory as walk_shadow
from jadsumo.estimation.ctm import CTMGrid
from jadsumo.numeric import FloatArray
from jadsumo.scenario.schema import Driver, Road, Scenario
from jadsumo.truth.drivers import driver_at
from jadsumo.truth.profile import grade_at

__all__ = ["SUBSTEPS", "bounded_shadow", "free_road_accel", "shadow_through"]

SUBSTEPS = 12
"""Sub-steps of the shadow per CTM step Δt_s (h = Δt_s/12 = 0.25 s at the default 3 s)."""


def free_road_accel(v_mps: float, pos_m: float, driver: Driver, road: Road) -> float:
    """The free-road IDM+ acceleration with the road gradient, no compensation [m/s²]:
    ``α·(1 − (v/v_des)^δ) − θ·G(p)`` (paper eqs. 2-4 without the interaction term)."""
    g = grade_at(pos_m, road)
    free = driver.alpha_mps2 * (1.0 - (max(v_mps, 0.0) / driver.v_des_mps) ** driver.delta)
    return free - driver.theta_mps2 * g


def bounded_shadow(
    p0_m: float,
    v0_mps: float,
    t0_s: float,
    speeds: ArrayLike,
    grid: CTMGrid,
    v_exit_mps: float,
    p_ep_m: float,
    driver: Driver,
    road: Road,
    carry_s: float | None = None,
) -> ShadowResult:
    """The shadow through the predicted cell speeds with bounded acceleration.

    Args:
        p0_m: Shadow position at t0 [m].
        v0_mps: Its speed at t0 [m/s] (the AbV's at JAD start, then the carried one).
        t0_s: Current time t [s].
        speeds: Equilibrium cell speeds [m/s], shape ``(K + 1, n_cells)``, row k holding
            during [t0 + kΔt_s, t0 + (k+1)Δt_s).
        grid: The CTM grid.
        v_exit_mps: Speed cap downstream of the road's exit [m/s].
        p_ep_m: Absorbing end point [m].
        driver: The AbV's IDM+ parameters (α, δ, v_des, θ).
        road: The road (its gradient).
        carry_s: If given (a whole number of sub-steps), also return the position and speed
            at ``t0 + carry_s``.

    Returns:
        A :class:`ShadowResult` (positions at t0 + kΔt_s; ``carried_v_mps`` with
        ``carried_m``).
    """
    v_cells = np.asarray(speeds, dtype=np.float64)
    if v_cells.ndim != 2 or v_cells.shape[1] != grid.n_cells or v_cells.shape[0] < 1:
        raise ValueError(f"speeds: shape {v_cells.shape}, expected (K + 1, {grid.n_cells})")
    if not (math.isfinite(p0_m) and p0_m >= 0.0 and math.isfinite(v0_mps) and v0_mps >= 0.0):
        raise ValueError(f"p0_m, v0_mps: {p0_m!r}, {v0_mps!r}: must be finite and >= 0")
    n_rows, n = v_cells.shape[0], grid.n_cells
    h = grid.step_s / SUBSTEPS
    carry_at = None if carry_s is None else round(carry_s / h)
    times = t0_s + grid.step_s * np.arange(n_rows, dtype=np.float64)
    pos = np.empty(n_rows)
    p, v = p0_m, v0_mps
    pos[0] = p
    t_ep: float | None = None
    carried: tuple[float, float] | None = (p, v) if carry_at == 0 else None
    rows = v_cells.tolist()
    for k in range(n_rows - 1):
        row = rows[k]
        for m in range(SUBSTEPS):
            i = min(int(p // grid.cell_m), n)
            v_e = row[i] if i < n else v_exit_mps
            v_new = max(min(v_e, v + free_road_accel(v, p, driver, road) * h), 0.0)
            p_new = p + (0.5 * (v + v_new) if v_new > v else v_new) * h  # brakes at once
            edge = (i + 1) * grid.cell_m
            v_next = (row[i + 1] if i + 1 < n else v_exit_mps) if i < n else v_new
            if p_new > edge and v_next < v_new:  # into a slower cell: its speed from the edge
                tau = (edge - p) / max(0.5 * (v + v_new) if v_new > v else v_new, 1e-12)
                p_new, v_new = edge + v_next * (h - tau), v_next
            if t_ep is None and p < p_ep_m <= p_new:
                t_ep = t0_s + (k * SUBSTEPS + m) * h + (p_ep_m - p) / (p_new - p) * h
            p, v = p_new, v_new
            if carry_at is not None and k * SUBSTEPS + m + 1 == carry_at:
                carried = (p, v)
        pos[k + 1] = p
    if carry_at is not None and carried is None:
        horizon = (n_rows - 1) * grid.step_s
        raise ValueError(f"carry_s: {carry_s:g} s exceeds the horizon {horizon:g} s")
    times.setflags(write=False)
    pos.setflags(write=False)
    return ShadowResult(
        times_s=times,
        positions_m=pos,
        t_ep_s=t_ep if p0_m < p_ep_m else None,
        carried_m=None if carried is None else carried[0],
        carried_v_mps=None if carried is None else carried[1],
    )


def shadow_through(
    states: FloatArray,
    theta: FloatArray,
    scenario: Scenario,
    grid: CTMGrid,
    p0_m: float,
    v0_mps: float | None,
    t_s: float,
    carry_s: float | None = None,
) -> ShadowResult:
    """The shadow from ``p0_m`` at ``t_s`` through predicted CTM ``states`` (rows every Δt_s,
    parameters ``theta``) by the motion model of ``jad.shadow``; a bounded shadow without a
    speed starts at its cell's. The controller's prediction, and its offline replay
    (:func:`jadsumo.analysis.plan_sources.replay_predictions`)."""
    jad = scenario.jad
    if jad.shadow == "paper":
        return walk_shadow(p0_m, t_s, states, grid, theta, jad.p_ep_m, carry_s)
    speeds = equilibrium_speed(states, theta, grid)
    if v0_mps is None:
        v0_mps = float(speeds[0, min(int(p0_m // grid.cell_m), grid.n_cells - 1)])
    driver = driver_at(scenario, t_s)
    return bounded_shadow(
        p0_m, v0_mps, t_s, speeds, grid, float(theta[0]), jad.p_ep_m, driver, scenario.road,
        carry_s,
    )  # fmt: skip
