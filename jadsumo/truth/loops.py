"""Induction-loop measurement from the platoon mirror: counts, time occupancy and speed.

SUMO's E1 loop (``MSInductLoop``) books a vehicle's occupancy, and counts it in
``getLastIntervalVehicleNumber``, only when the vehicle *leaves* the loop. A vehicle standing on
the loop when the period ends contributes nothing to that period, so in a jam a loop that was
covered 57 % of a 60-s period can report 2 %, and a loop under a standing queue reports 0 %
and no speed. The estimator needs the period's true time occupancy, so jadsumo measures the
loops itself, every truth step, from the positions it already integrates (the mirror of
:mod:`jadsumo.sim.clock`, equal to SUMO's state bit for bit):

* **count**: vehicles whose *front* crossed the loop in the period (``p_old < x <= p_new``,
  SUMO's entry condition); flow = count / ΔT_m;
* **time occupancy**: the fraction of the period during which a vehicle body covers the loop
  point, front in ``[x, x + L)`` (detector length 0, as the loops of ``network.write_loops``).
  Within a step SUMO moves a vehicle at its new speed (Euler: ``p_new = p_old + v·Δt``), so the
  front is linear in time and the entry and exit times inside the step are exact. Bodies never
  overlap on the single lane (the truth model keeps every gap >= 0, counted in
  ``collisions``), so the sum of the vehicles' covering times is the time the loop is covered;
  it is capped at the period all the same;
* **speed**: the distance the covering vehicles travelled while on the loop over the time they
  covered it, i.e. the space-mean (harmonic-mean) speed of the vehicles on the loop; 0 m/s
  under a standing queue, NaN when no vehicle touched the loop in the period.

The sub-step geometry is done by :func:`accumulate_loops` (numba; a few µs per step for a
full road); :class:`LoopMeter` holds the per-period sums.
"""

from __future__ import annotations

import numpy as np

from jadsumo.numeric import FloatArray, njit

COUNT, OCCUPIED_S, COVERED_M = 0, 1, 2  # rows of the accumulator


@njit
def accumulate_loops(
    pos: FloatArray,
    v: FloatArray,
    dt: float,
    loop_pos: FloatArray,
    length: float,
    acc: FloatArray,
) -> None:
    """Add one truth step of a platoon to the loop sums, in place.

    Each vehicle's front moved from ``pos - v·dt`` to ``pos`` at the constant speed ``v`` during
    the step (SUMO's Euler update of an imposed speed). For every loop at ``x``:

    * ``acc[0]`` += vehicles whose front crossed it: ``pos - v·dt < x <= pos``;
    * ``acc[1]`` += time [s] a body covered it: front in ``[x, x + L)``; the overlap ℓ of the
      front's path with that interval over ``v`` (at most ``dt``), or ``dt`` for a vehicle
      standing on the loop;
    * ``acc[2]`` += the distance ℓ [m] the fronts travelled in ``[x, x + L)``.

    Args:
        pos: Front positions after the step [m], front vehicle first (descending).
        v: Speeds during the step [m/s] (>= 0), same order.
        dt: Step length [s].
        loop_pos: Loop positions [m], ascending, in the same coordinate as ``pos``.
        length: Vehicle length L [m].
        acc: Accumulator, shape (3, number of loops).
    """
    n = pos.shape[0]
    for j in range(loop_pos.shape[0]):
        x = loop_pos[j]
        x_end = x + length
        # vehicles [0, lo) have their front at or beyond the loop (pos is descending)
        lo, hi = 0, n
        while lo < hi:
            mid = (lo + hi) // 2
            if pos[mid] >= x:
                lo = mid + 1
            else:
                hi = mid
        # from the rearmost of them forwards, until a vehicle started beyond x + L (the old
        # positions are ordered too: gaps are >= 0)
        i = lo - 1
        while i >= 0:
            p1 = pos[i]
            vi = v[i]
            p0 = p1 - vi * dt
            if p0 >= x_end:
                break
            if vi > 0.0:
                if p0 < x:
                    acc[0, j] += 1.0
                covered = min(p1, x_end) - max(p0, x)
                if covered > 0.0:
                    acc[1, j] += min(covered / vi, dt)
                    acc[2, j] += covered
            else:  # standing with the front in [x, x + L)
                acc[1, j] += dt
            i -= 1


class LoopMeter:
    """Per-period loop sums of a run, fed every truth step by :func:`accumulate_loops`.

    Args:
        loop_lane_pos_m: Loop positions in the mirror's coordinate (SUMO lane positions), asc.
        length_m: Vehicle length [m].
    """

    def __init__(self, loop_lane_pos_m: FloatArray, length_m: float) -> None:
        self.loop_pos = np.ascontiguousarray(loop_lane_pos_m, dtype=float)
        if np.any(np.diff(self.loop_pos) <= 0):
            raise ValueError("loop positions must be strictly increasing")
        self.length_m = float(length_m)
        self.acc = np.zeros((3, self.loop_pos.size))

    def step(self, pos: FloatArray, v: FloatArray, dt: float) -> None:
        """One truth step (see :func:`accumulate_loops`)."""
        accumulate_loops(pos, v, dt, self.loop_pos, self.length_m, self.acc)

    def read(self, period_s: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The period's (count, time occupancy [%], speed [m/s]) per loop; resets the sums."""
        return period_readings(self.acc, period_s, reset=True)


def period_readings(
    acc: FloatArray, period_s: float, *, reset: bool = False
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(count, time occupancy [%], space-mean speed [m/s], NaN if unoccupied) from the sums."""
    count = acc[COUNT].copy()
    occupied = acc[OCCUPIED_S]
    occ_pct = 100.0 * np.minimum(occupied, period_s) / period_s
    with np.errstate(invalid="ignore", divide="ignore"):
        speed = np.where(occupied > 0.0, acc[COVERED_M] / occupied, np.nan)
    if reset:
        acc[:] = 0.0
    return count, occ_pct, speed
