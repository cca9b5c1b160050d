"""The end time from the loops' counts (``jad.end_time = "count"``): Newell's cumulative count.

On a single lane no vehicle overtakes, so every loop sees the vehicles in the order they
entered. The AbV is the first vehicle to enter after its dispatch (``jad.dispatch =
"trigger"``); the entrance loop's count N_0 at that moment is its rank, the number of vehicles
ahead of it. At a loop j further on, the vehicles ahead of the AbV that have not passed yet are
N_0(t_d) − N_j(t), from measured counts alone. The AbV passes loop j when the flow across it
has carried those vehicles and half of its own length of the count (a loop's count steps by
one as a vehicle crosses; the fluid count is midway)::

    ∫_t^{t_j} q_j(s) ds = N_0(t_d) − N_j(t) + 1/2          (Newell 1993, cumulative curves)

and reaches p_ep, the loop being the last one at or before p_ep, after
``(p_ep − x_j) / v_j``, v_j the loop's last measured speed. q_j(s) is the flux across that
boundary in the CTM run ahead from the estimate (:func:`jadsumo.control.forecast.predict_states`),
so the estimate predicts the *rate* at which the queue ahead discharges, and the counts say
*how many* are ahead. The end time is never earlier than the shadow at v_fr from its position.

Why (``docs/experiments.md``, "Where the plan error comes from"): the speeds of the estimate
carry the shadow past vehicles the estimate does not hold (3–6 of them ahead of a young jam's
AbV), and the CTM's standing queue is not the truth's moving one; over the paper's DA runs the
shadow's last end time has an sd of about 8 s against the twin's, this one about 2 s.

The count is exact for loops that count without error. A loop period that is missing (NaN)
breaks it for good (the estimator's cumulative count is NaN from then on); the end time then
falls back to the shadow's. Pure numpy, SI units.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from jadsumo.control.confirm import loop_speeds
from jadsumo.control.count_fusion import fused_cumulative
from jadsumo.control.forecast import equilibrium_speed
from jadsumo.estimation.ctm import CTMGrid, receiving, sending
from jadsumo.estimation.periodic import PeriodicEstimation
from jadsumo.numeric import FloatArray
from jadsumo.scenario.schema import Scenario

__all__ = [
    "HALF_VEHICLE",
    "boundary_flows",
    "count_end_time",
    "count_loop",
    "count_warnings",
    "count_waypoints",
    "counted_end_time",
    "counted_waypoints",
    "end_time_from_counts",
    "fused_counts",
    "plan_end_time",
]

HALF_VEHICLE = 0.5
"""The fluid count at the instant a vehicle crosses a loop: midway through its step of one."""


def boundary_flows(states: ArrayLike, theta: ArrayLike, grid: CTMGrid, boundary: int) -> FloatArray:
    """The CTM flux [veh/s] across interior ``boundary`` (1..n_cells − 1; cells b − 1 → b) of
    each row of ``states`` (densities [veh/m], one row per step), ``min(S_b−1, R_b)``."""
    if not 1 <= boundary <= grid.n_cells - 1:
        raise ValueError(f"boundary: {boundary}, must be an interior one, 1..{grid.n_cells - 1}")
    rho = np.atleast_2d(np.asarray(states, dtype=np.float64))
    th = np.asarray(theta, dtype=np.float64)
    rc = grid.rho_cr_cells(th)
    s = sending(rho[:, boundary - 1], float(th[0]), rc[boundary - 1])
    r = receiving(rho[:, boundary], float(th[0]), rc[boundary], grid.rho_jam_vpm)
    out: FloatArray = np.minimum(s, r)
    return out


def count_end_time(flows_vps: ArrayLike, step_s: float, t_s: float, n_veh: float) -> float | None:
    """When ``flows_vps`` (one per step of ``step_s`` from ``t_s``, constant within a step)
    have carried ``n_veh`` vehicles [s], linear within the step; ``t_s`` for ``n_veh <= 0``;
    None if they do not within the steps given."""
    if not (math.isfinite(n_veh) and math.isfinite(t_s) and step_s > 0.0):
        raise ValueError(f"n_veh {n_veh!r}, t_s {t_s!r}, step_s {step_s!r}: finite, step > 0")
    if n_veh <= 0.0:
        return t_s
    q = np.asarray(flows_vps, dtype=np.float64).reshape(-1)
    carried = np.cumsum(q) * step_s
    k = int(np.searchsorted(carried, n_veh))  # the first step at whose end n_veh have passed
    if k >= q.size:
        return None
    before = float(carried[k - 1]) if k > 0 else 0.0
    return t_s + (k + (n_veh - before) / (float(q[k]) * step_s)) * step_s


def end_time_from_counts(
    states: ArrayLike,
    theta: ArrayLike,
    grid: CTMGrid,
    t_s: float,
    *,
    loop_boundary: int,
    ahead_veh: float,
    tail_m: float,
    tail_speed_mps: float,
) -> float | None:
    """The AbV's end time [s] (module docstring): the flux across ``loop_boundary`` in the
    predicted ``states`` (rows every Δt_s from ``t_s``) carries ``ahead_veh + 1/2`` vehicles
    (``ahead_veh`` = the vehicles ahead of the AbV not yet past the loop, by the counts), then
    ``tail_m`` at ``tail_speed_mps`` to p_ep. None if that is beyond the states' horizon."""
    if not (tail_m >= 0.0 and tail_speed_mps > 0.0):
        raise ValueError(f"tail_m {tail_m!r} >= 0 and tail_speed_mps {tail_speed_mps!r} > 0")
    rows = np.atleast_2d(np.asarray(states, dtype=np.float64))
    flows = boundary_flows(rows[:-1], theta, grid, loop_boundary)  # step k: from row k
    t_loop = count_end_time(flows, grid.step_s, t_s, ahead_veh + HALF_VEHICLE)
    return None if t_loop is None else t_loop + tail_m / tail_speed_mps


def count_loop(boundaries: ArrayLike, grid: CTMGrid, p_ep_m: float) -> int | None:
    """The index of the loop the end time counts at: the last one at or before p_ep, on an
    interior boundary (beyond the entrance); None if there is none."""
    ok = np.flatnonzero(_loops_up_to(boundaries, grid, p_ep_m))
    return int(ok[-1]) if ok.size else None


def _loops_up_to(boundaries: ArrayLike, grid: CTMGrid, p_ep_m: float) -> NDArray[np.bool_]:
    """Which loops (by their cell boundaries) stand at or before p_ep on an interior
    boundary (beyond the entrance): the ones the counts of this module are made at."""
    b = np.asarray(boundaries, dtype=np.int64).reshape(-1)
    out: NDArray[np.bool_] = (b * grid.cell_m <= p_ep_m + 1e-9) & (b >= 1) & (b <= grid.n_cells - 1)
    return out


def plan_end_time(
    states: ArrayLike,
    theta: ArrayLike,
    grid: CTMGrid,
    t_s: float,
    p0_m: float,
    *,
    p_ep_m: float,
    boundaries: ArrayLike,
    cumulative_veh: ArrayLike,
    rank_veh: float,
    flow_vps: ArrayLike,
    occupancy: ArrayLike,
    l_eff_m: float,
) -> float | None:
    """The AbV's end time from the counts at time ``t_s`` (the controller's and its replay's):
    at :func:`count_loop`, the vehicles ahead of it not yet past are ``rank_veh`` (the entrance
    loop's count when it entered) minus the loop's ``cumulative_veh``; the tail to p_ep at the
    loop's last speed q·L_eff/o (``flow_vps``, ``occupancy``; the estimate's speed of the cell
    after it when the loop shows none). Never earlier than the shadow at ``p0_m`` reaches p_ep
    at v_fr. None (the shadow's end time is used) without a count loop, with a broken count
    (NaN: a missing period) or one that puts the AbV past the loop already."""
    j = count_loop(boundaries, grid, p_ep_m)
    if j is None:
        return None
    ahead = rank_veh - float(np.asarray(cumulative_veh, dtype=np.float64)[j])
    if not (math.isfinite(ahead) and ahead >= 0.0):
        return None
    rows = np.atleast_2d(np.asarray(states, dtype=np.float64))
    b = int(np.asarray(boundaries)[j])
    v = float(
        loop_speeds(np.asarray(flow_vps)[j : j + 1], np.asarray(occupancy)[j : j + 1], l_eff_m)[0]
    )
    if not (math.isfinite(v) and v > 0.0):
        v = float(equilibrium_speed(rows[0], theta, grid)[b])
    th = np.asarray(theta, dtype=np.float64)
    t_end = end_time_from_counts(
        rows, th, grid, t_s, loop_boundary=b, ahead_veh=ahead, tail_m=p_ep_m - b * grid.cell_m,
        tail_speed_mps=max(v, 0.1),
    )  # fmt: skip
    if t_end is None:
        return None
    return max(t_end, t_s + max(p_ep_m - p0_m, 0.0) / float(th[0]))


def fused_counts(
    est: PeriodicEstimation, rank_veh: float, dispatched_s: float, t_s: float,
    abv_m: float | None, sd_veh: float,
) -> FloatArray:  # fmt: skip
    """The estimator's cumulative counts as the count end time takes them: with ``sd_veh``
    (``jad.count_sd_veh``) > 0, those of the loops ahead of the AbV (at ``abv_m``) combined
    with the estimate's vehicles between (:func:`jadsumo.control.count_fusion.fused_cumulative`;
    the rank summed the periods up to ``dispatched_s``, the counts those up to ``t_s``)."""
    e, period = est.estimator, est.scenario.detectors.period_s
    return fused_cumulative(
        est.cumulative_veh, est.layout.boundary_index * est.grid.cell_m, rank_veh, sd_veh=sd_veh,
        periods_rank=round(dispatched_s / period), periods_now=round(t_s / period),
        rho_vpm=e.densities, rho_sd_vpm=e.density_sd, edges_m=est.grid.edges_m, abv_m=abv_m,
    )  # fmt: skip


def counted_end_time(
    est: PeriodicEstimation, states: ArrayLike, t_s: float, p0_m: float, p_ep_m: float,
    rank_veh: float, cumulative_veh: ArrayLike | None = None,
) -> float | None:  # fmt: skip
    """:func:`plan_end_time` from the estimator's latest period: its cumulative counts (or
    ``cumulative_veh``, :func:`fused_counts`), its last loop data and θ (the controller's end
    time with ``jad.end_time = "count"``)."""
    if est.last_flow_vps is None or est.last_occupancy is None:
        return None
    cum = est.cumulative_veh if cumulative_veh is None else cumulative_veh
    return plan_end_time(
        states, est.estimator.theta, est.grid, t_s, p0_m, p_ep_m=p_ep_m,
        boundaries=est.layout.boundary_index, cumulative_veh=cum,
        rank_veh=rank_veh, flow_vps=est.last_flow_vps, occupancy=est.last_occupancy,
        l_eff_m=est.layout.l_eff_m,
    )  # fmt: skip


def count_waypoints(
    states: ArrayLike,
    theta: ArrayLike,
    grid: CTMGrid,
    t_s: float,
    *,
    p_ep_m: float,
    boundaries: ArrayLike,
    cumulative_veh: ArrayLike,
    rank_veh: float,
) -> tuple[tuple[float, float], ...]:
    """``(x_m, t_s)`` of every loop at or before p_ep the AbV has not passed yet (by the
    counts): when the CTM's flux across it, in the predicted ``states`` (rows every Δt_s
    from ``t_s``), has carried the ``rank_veh − cumulative_veh[j]`` vehicles ahead plus half
    of the AbV's own step, the module docstring's count at each loop in turn. That is when the
    AbV's uncontrolled self passes it; the slow-in speed reaches none earlier
    (``jad.waypoints = "loops"``, :func:`jadsumo.control.law.slow_in_speed`), so a jam the
    counts place upstream of p_ep (a moving one, not the sag's standing queue) bounds it too.
    A loop with a broken count (NaN) or beyond the horizon is left out."""
    b = np.asarray(boundaries, dtype=np.int64).reshape(-1)
    cum = np.asarray(cumulative_veh, dtype=np.float64).reshape(-1)
    rows = np.atleast_2d(np.asarray(states, dtype=np.float64))
    th = np.asarray(theta, dtype=np.float64)
    out = []
    for j in np.flatnonzero(_loops_up_to(b, grid, p_ep_m)):
        ahead = rank_veh - float(cum[j])
        if not (math.isfinite(ahead) and ahead >= 0.0):
            continue  # a broken count, or the AbV is past this loop
        flows = boundary_flows(rows[:-1], th, grid, int(b[j]))
        due = count_end_time(flows, grid.step_s, t_s, ahead + HALF_VEHICLE)
        if due is not None:
            out.append((float(b[j] * grid.cell_m), due))
    return tuple(out)


def counted_waypoints(
    est: PeriodicEstimation, states: ArrayLike, t_s: float, p_ep_m: float, rank_veh: float,
    cumulative_veh: ArrayLike | None = None,
) -> tuple[tuple[float, float], ...]:  # fmt: skip
    """:func:`count_waypoints` from the estimator's cumulative counts (or ``cumulative_veh``)
    and θ (the controller's with ``jad.waypoints = "loops"``)."""
    cum = est.cumulative_veh if cumulative_veh is None else cumulative_veh
    return count_waypoints(
        states, est.estimator.theta, est.grid, t_s, p_ep_m=p_ep_m,
        boundaries=est.layout.boundary_index, cumulative_veh=cum,
        rank_veh=rank_veh,
    )  # fmt: skip


def count_warnings(scenario: Scenario) -> list[str]:
    """Why the count end time of ``scenario`` may drift (its loops do not count exactly: flow
    noise, a stuck loop); empty for the shadow's end time or exact loops. The run's
    ``jad_warnings`` say it."""
    if scenario.jad.end_time != "count":
        return []
    d, out = scenario.detectors, []
    if d.flow_noise_sd_veh_h > 0.0 and scenario.jad.count_sd_veh == 0.0:
        out.append(
            f"jad.end_time = 'count' with detectors.flow_noise_sd_veh_h = "
            f"{d.flow_noise_sd_veh_h:g}: the counts drift as a random walk, and so does t_ep "
            "(jad.count_sd_veh > 0 combines them with the estimate)"
        )
    if d.fault == "stuck" and d.fault_loops_m:
        out.append(
            "jad.end_time = 'count' with detectors.fault = 'stuck': a stuck loop's repeated "
            "counts are wrong from then on, and so is t_ep"
        )
    return out
