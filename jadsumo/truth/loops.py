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
full road; :func:`accumulate_loop_steps` books several truth steps in one call);
:class:`LoopMeter` holds the per-period sums. What the estimator receives is the
loops' true readings through the measurement model of ``[detectors]``
(:class:`LoopMeasurement`: seeded noise and loop faults), which returns both, fed and true, as
one :class:`LoopReading`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from jadsumo.numeric import FloatArray, njit
from jadsumo.scenario.schema import Detectors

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


@njit
def accumulate_loop_steps(
    pos_hist: FloatArray,
    v_hist: FloatArray,
    n_steps: int,
    n: int,
    dt: float,
    loop_pos: FloatArray,
    length: float,
    acc: FloatArray,
) -> None:
    """:func:`accumulate_loops` for each of ``n_steps`` truth steps of an ``n``-vehicle platoon
    in turn: row m of ``pos_hist``/``v_hist`` holds the positions and speeds after step m
    (:func:`jadsumo.truth.substep_kernel.advance_substeps`). The same sums as step by step."""
    for m in range(n_steps):
        accumulate_loops(pos_hist[m, :n], v_hist[m, :n], dt, loop_pos, length, acc)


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

    def steps(
        self, pos_hist: FloatArray, v_hist: FloatArray, n_steps: int, n: int, dt: float
    ) -> None:
        """``n_steps`` truth steps of ``n`` vehicles at once (see :func:`accumulate_loop_steps`)."""
        accumulate_loop_steps(
            pos_hist, v_hist, n_steps, n, dt, self.loop_pos, self.length_m, self.acc
        )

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


@dataclass(frozen=True)
class LoopReading:
    """One period of loop data per loop: what the estimator receives and the truth beside it.

    Attributes:
        flow_veh_h: Flow fed to the estimator [veh/h] (noise and faults applied; NaN: none).
        occupancy_pct: Time occupancy fed to the estimator [%] (idem).
        speed_mps: Space-mean speed [m/s] as reported (faults applied; NaN: no vehicle).
        flow_raw_veh_h: The loops' true flow, count / ΔT_m [veh/h].
        occupancy_raw_pct: The loops' true time occupancy [%].
        fault: ``"ok"`` or the fault in force (``detectors.fault``), per loop.
    """

    flow_veh_h: FloatArray
    occupancy_pct: FloatArray
    speed_mps: FloatArray
    flow_raw_veh_h: FloatArray
    occupancy_raw_pct: FloatArray
    fault: NDArray[Any]


class LoopMeasurement:
    """The loops' measurement model (``[detectors]``): true readings in, what the estimator
    receives out.

    * noise: flow + N(0, ``flow_noise_sd_veh_h``) clipped below at 0, then occupancy +
      N(0, ``occupancy_noise_sd_pct``) clipped to [0, 100], each drawn only if its sd > 0, from
      the detector-noise stream ``default_rng([seed, 1])``;
    * faults: in the periods ending in (``fault_from_s``, ``fault_until_s``] the loops at
      ``fault_loops_m`` (nominal chainages) return NaN flow, occupancy and speed
      (``"dropout"``, ``"nan"``) or repeat the previous period's reported values
      (``"stuck"``; from the second period on).

    Args:
        detectors: The scenario's ``[detectors]``.
        nominal_m: The loops' nominal chainages [m] (``Scenario.loop_positions_m``), in order.
        seed: The scenario's seed.
    """

    def __init__(self, detectors: Detectors, nominal_m: Sequence[float], seed: int) -> None:
        self.det = detectors
        self.rng = np.random.default_rng([seed, 1])  # detector noise stream
        nominal = np.array(nominal_m, dtype=float)
        self.faulty = np.isin(np.round(nominal, 6), np.round(detectors.fault_loops_m, 6))
        self.last: LoopReading | None = None

    def measure(
        self, t: float, n_veh: FloatArray, occ_pct: FloatArray, speed: FloatArray
    ) -> LoopReading:
        """The reading of the period ending at ``t`` [s] from the loops' count, time occupancy
        [%] and space-mean speed [m/s] (:meth:`LoopMeter.read`)."""
        det = self.det
        flow = n_veh * 3600.0 / det.period_s
        f_noisy = flow.copy()
        o_noisy = occ_pct.copy()
        if det.flow_noise_sd_veh_h > 0:
            noise = self.rng.normal(0.0, det.flow_noise_sd_veh_h, flow.size)
            f_noisy = np.maximum(0.0, f_noisy + noise)
        if det.occupancy_noise_sd_pct > 0:
            noise = self.rng.normal(0.0, det.occupancy_noise_sd_pct, occ_pct.size)
            o_noisy = np.clip(o_noisy + noise, 0.0, 100.0)
        spd = speed.copy()
        status = np.full(flow.size, "ok", dtype=object)
        if det.fault != "none" and det.fault_from_s < t <= det.fault_until_s:
            hit = self.faulty
            status[hit] = det.fault
            if det.fault in ("dropout", "nan"):
                f_noisy[hit] = o_noisy[hit] = spd[hit] = np.nan
            elif det.fault == "stuck" and self.last is not None:
                last = self.last
                f_noisy[hit] = last.flow_veh_h[hit]
                o_noisy[hit] = last.occupancy_pct[hit]
                spd[hit] = last.speed_mps[hit]
        self.last = LoopReading(f_noisy, o_noisy, spd, flow, occ_pct.copy(), status)
        return self.last
