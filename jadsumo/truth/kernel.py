"""Fused, compiled truth step for the co-simulation loop (numba).

:func:`advance_platoon` does in one pass over the platoon what :mod:`jadsumo.sim.clock` did with
~40 small numpy calls per step: gaps and leader speeds from the mirrored positions, the grade
at each vehicle (``np.interp`` on the lane-position table), :func:`jadsumo.truth.idm.step_speeds`
(paper eqs. 2-6 with the safety clip), the collision count, the list of speeds to send to
SUMO, the Euler position update, and each vehicle's VT-Micro fuel for the step
(:func:`jadsumo.truth.fuel.vt_micro_rate_scalar`, accumulated into ``fuel_ml``). One vehicle,
the AbV, may instead follow a commanded acceleration (the JAD controller's, paper eq. 17)
under the same safety clip; :func:`idm_step_accel` gives the controller the AbV's own IDM+
acceleration of the step, from the same kernel.

Bit-for-bit equality with the numpy path. The kernel repeats the floating-point operations of
:func:`jadsumo.truth.idm.step_speeds` and its private helpers in the same order on the same
operands (``njit`` without ``fastmath``: no reassociation, no FMA contraction), so every
output is IEEE-identical to it. Points that needed care:

* ``np.minimum``/``np.maximum`` propagate NaN and return the *second* operand when the two
  compare equal (``-0.0`` vs ``0.0``); ``np.fmax`` ignores NaN. Python's ``min``/``max`` do
  neither, hence :func:`_np_minimum`, :func:`_np_maximum`, :func:`_np_fmax`.
* ``np.interp`` is reimplemented inline with numpy's index rule (the last node ``<= x``), its
  single-node, exact-node and end-node shortcuts, its slope formula and its NaN fallbacks.
* Division by a zero gap must give ``inf`` (acceleration ``-inf``, full stop), not raise:
  ``error_model="numpy"``.
* ``δ = 4`` and ``δ = 2`` are squarings, exact in both. For any other δ the kernel calls the C
  library's ``pow`` (correctly rounded in practice), whereas numpy's ``np.power`` on x86-64
  CPUs with AVX-512 uses its own SIMD (SVML) ``pow``, which differs from it by 1 ulp for ~5 %
  of the arguments; after scaling by α dt and adding to v this flips the last bit of the new
  speed in ~1 of 10^5 vehicle-steps. There the kernel agrees with ``truth.step_speeds`` to
  within rounding, and bit for bit with it evaluated with the C library's ``pow``.

The fuel is not part of the bit-for-bit contract: it agrees with the numpy
:func:`jadsumo.truth.fuel.vt_micro_rate` to < 1e-14 relative (FMA contraction inside the fuel
polynomial only, the C library's ``exp``). Computing it changes no other output.

The first call compiles the kernel (a few seconds); the machine code is stored in
``jadsumo/truth/__pycache__`` (or ``$NUMBA_CACHE_DIR``), so later processes only load it, until
this file, :mod:`jadsumo.truth.fuel` or another compiled source changes
(:func:`jadsumo.numeric.njit`): an edited fuel model is never run from a stale cache.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from jadsumo.numeric import njit
from jadsumo.scenario.schema import Driver
from jadsumo.truth.fuel import vt_micro_rate_scalar

__all__ = ["KernelDriver", "advance_platoon", "idm_step_accel", "kernel_driver"]


class KernelDriver(NamedTuple):
    """The driver parameters :func:`advance_platoon` reads, as one numba-friendly argument
    (a named tuple of plain floats; build it with :func:`kernel_driver`)."""

    length: float  # vehicle length [m]
    v_des: float  # desired speed v_des [m/s]
    alpha: float  # maximum acceleration α [m/s²]
    beta: float  # comfortable deceleration β [m/s²]
    delta: float  # free-road exponent δ [-]
    s0: float  # standstill gap s0 [m]
    T: float  # desired time headway T [s]
    theta: float  # gradient sensitivity θ [m/s²]
    lam: float  # gradient-compensation rate λ [1/s]
    model_is_idm: bool  # True: IDM (sum form); False: IDM+ (min form)


def kernel_driver(driver: Driver) -> KernelDriver:
    """The kernel's parameters from the scenario's ``[driver]`` (or a mid-run replacement)."""
    d = driver
    return KernelDriver(
        length=float(d.length_m), v_des=float(d.v_des_mps), alpha=float(d.alpha_mps2),
        beta=float(d.beta_mps2), delta=float(d.delta), s0=float(d.s0_m), T=float(d.T_s),
        theta=float(d.theta_mps2), lam=float(d.lambda_per_s), model_is_idm=d.model == "idm",
    )  # fmt: skip


@njit
def _np_minimum(a: float, b: float) -> float:
    """``np.minimum(a, b)``: NaN if either is NaN, ``b`` when ``a == b``."""
    if a != a:
        return a
    if b != b:
        return b
    return a if a < b else b


@njit
def _np_maximum(a: float, b: float) -> float:
    """``np.maximum(a, b)``: NaN if either is NaN, ``b`` when ``a == b``."""
    if a != a:
        return a
    if b != b:
        return b
    return a if a > b else b


@njit
def _np_fmax(a: float, b: float) -> float:
    """``np.fmax(a, b)``: the other operand if one is NaN, ``b`` when ``a == b``."""
    if a != a:
        return b
    if b != b:
        return a
    return a if a > b else b


@njit
def _py_min(a: float, b: float) -> float:
    """Python's ``min(a, b)``: ``b`` only if ``b < a`` (so NaN in ``b`` is never chosen)."""
    return b if b < a else a


@njit
def _py_max(a: float, b: float) -> float:
    """Python's ``max(a, b)``: ``b`` only if ``b > a`` (so NaN in ``b`` is never chosen)."""
    return b if b > a else a


@njit
def advance_platoon(
    pos: NDArray[np.float64],
    v: NDArray[np.float64],
    gc: NDArray[np.float64],
    table_lane: NDArray[np.float64],
    table_grade: NDArray[np.float64],
    driver: KernelDriver,
    dt: float,
    n_fresh: int,
    abv_index: int,
    abv_accel: float,
    v_new_out: NDArray[np.float64],
    accel_out: NDArray[np.float64],
    changed_idx_out: NDArray[np.intp],
    fuel_ml: NDArray[np.float64],
) -> tuple[int, int, int]:
    """One truth step for a platoon ordered front (index 0) to back, in place.

    Equal bit for bit to the numpy path of :func:`jadsumo.sim.clock.simulate`::

        gap = [inf, pos[:-1] - length - pos[1:]];  v_leader = [nan, v[:-1]]
        g = np.interp(pos, table_lane, table_grade)
        v_new, gc, accel, n_clipped = truth.step_speeds(v, gap, v_leader, g, gc, params, dt)
        n_negative_gaps = count(gap[1:] < 0)
        if abv_accel == abv_accel:  # a commanded AbV, a = abv_index, instead of its IDM+ step
            v_new[a] = min(max(0.0, v[a] + abv_accel * dt), max(0.0, gap[a] / dt))
            accel[a] = (v_new[a] - v[a]) / dt  # (and n_clipped counts its own clip)
        changed = flatnonzero((v_new != v) | (index >= n - n_fresh) | (commanded AbV))
        pos += v_new * dt
        fuel_ml += fuel.vt_micro_rate(v, accel) * dt * 1000

    with ``driver = kernel_driver(params)`` (see the module docstring for δ not in {1, 2, 4}).

    Why one fused function of ~150 lines: it is the co-simulation's hot loop (every vehicle,
    every Δt_vt). Split into helpers, numba does not inline a call that takes arrays (~25 ns
    each for refcounting), and split into passes (gaps, grades, IDM+, move) it would re-read
    the arrays and lose the interpolation segment hint carried from vehicle to vehicle. The
    positions are advanced in place, so the leader's position and speed before the step are
    carried in scalars through the same pass. And the bit-for-bit contract with
    :func:`jadsumo.truth.idm.step_speeds` is easiest to check with its operations in one
    place, in its order. The fuel has a loop of its own (see the comment there).

    Args:
        pos: Lane positions of the vehicle fronts [m]; advanced in place by ``v_new * dt``.
        v: Speeds v(t) [m/s]; read only (``v_new_out`` may be ``v`` itself).
        gc: Compensated gradients G_c(t - dt) [-]; overwritten with G_c(t) (eq. 6).
        table_lane: Lane positions of the grade table [m], sorted ascending, non-empty.
        table_grade: Grade at each ``table_lane`` node [-] (same length).
        driver: The driver parameters (:func:`kernel_driver`); gap = leader's front -
            ``driver.length`` - own front.
        dt: Time step [s], > 0.
        n_fresh: The last ``n_fresh`` vehicles are listed in ``changed_idx_out`` whatever
            their speed (new vehicles whose speed SUMO must be told once); clamped to
            ``[0, n]``.
        abv_index: Index of the AbV in the platoon, or -1 (none).
        abv_accel: The AbV's commanded acceleration [m/s²] for this step, or NaN: the AbV
            drives by IDM+ like everyone else. A commanded AbV moves at
            ``min(max(0, v + a dt), max(0, gap/dt))`` (Python's ``min``/``max``, the gap
            divided by dt: the clock's operations before this law moved into the kernel),
            its acceleration is ``(v_new - v)/dt``, it is always listed in
            ``changed_idx_out``, and its G_c, position and fuel are updated as everyone's.
        v_new_out: Output, speeds v(t + dt) [m/s]; length >= n; may alias ``v``.
        accel_out: Output, realised accelerations (v_new - v)/dt [m/s²]; length >= n.
        changed_idx_out: Output, int64, length >= n; ``[:n_changed]`` receives the indices
            (ascending) of the speeds to send to SUMO.
        fuel_ml: In/out, cumulative fuel per vehicle [ml]; length >= n. Each vehicle's
            VT-Micro fuel for this step is added in place:
            ``vt_micro_rate_scalar(v, accel) * dt * 1000`` with ``v`` = v(t), the speed at the
            START of the step, and ``accel`` = (v(t + dt) - v(t)) / dt, the value written to
            ``accel_out`` (rectangle rule, :func:`jadsumo.truth.fuel.fuel_ml`). Equal to the numpy
            :func:`jadsumo.truth.fuel.vt_micro_rate` to < 1e-14 relative. Must not alias any other
            array argument.

    Returns:
        ``(n_changed, n_clipped, n_negative_gaps)``: entries written to ``changed_idx_out``,
        vehicles whose speed the safety clip reduced (a commanded AbV's: below
        ``max(0, v + a dt)``), and followers whose gap before the move was negative
        (overlap).

    Raises:
        ValueError: If ``dt <= 0``, the table is empty or its two arrays differ in length, or
            an array (``fuel_ml`` included) is shorter than ``pos``.
    """
    n = pos.shape[0]
    if not dt > 0.0:
        raise ValueError("dt must be > 0")
    if table_lane.shape[0] == 0 or table_lane.shape[0] != table_grade.shape[0]:
        raise ValueError("table_lane and table_grade must be non-empty and of equal length")
    outs = (v_new_out.shape[0], accel_out.shape[0], changed_idx_out.shape[0], fuel_ml.shape[0])
    if min(v.shape[0], gc.shape[0], *outs) < n:
        raise ValueError("v, gc, fuel_ml and the output arrays must be at least as long as pos")

    length, T, s0, delta, model_is_idm = (
        driver.length, driver.T, driver.s0, driver.delta, driver.model_is_idm
    )  # fmt: skip
    # scalar factors, formed exactly as truth.step_speeds and its helpers form them
    inv_dt = 1.0 / dt
    inv_v_des = 1.0 / driver.v_des
    dv_factor = 0.5 / np.sqrt(driver.alpha * driver.beta)
    alpha_dt = driver.alpha * dt
    theta_dt = driver.theta * dt
    lam_dt = driver.lam * dt
    first_forced = n - min(max(n_fresh, 0), n)
    last = table_lane.shape[0] - 1
    v_start = np.empty(n)  # v(t) [m/s], kept for the fuel loop (v_new_out may alias v)

    n_changed = 0
    n_clipped = 0
    n_negative = 0
    j = 0  # interpolation segment hint
    pos_lead = 0.0  # the leader's position and speed before this step
    v_lead = np.nan
    for i in range(n):
        p_i = pos[i]
        v_i = v[i]
        if i == 0:
            gap = np.inf  # and v_lead = NaN
        else:
            gap = (pos_lead - length) - p_i
            if gap < 0.0:
                n_negative += 1
        # g = np.interp(p_i, table_lane, table_grade), numpy's algorithm step by step. Inline:
        # a helper taking the arrays costs ~25 ns a call in numba (refcounting, no inlining).
        if last == 0:  # numpy: fp[0] everywhere, even for NaN
            g = table_grade[0]
        elif p_i != p_i:
            g = p_i
        elif p_i > table_lane[last]:
            g = table_grade[last]
        elif p_i < table_lane[0]:
            g = table_grade[0]
        else:
            # numpy's segment: the last j with xp[j] <= x; try the previous vehicle's first
            if not (table_lane[j] <= p_i and (j == last or p_i < table_lane[j + 1])):
                if j > 0 and table_lane[j - 1] <= p_i < table_lane[j]:
                    j -= 1
                else:
                    lo = 0
                    hi = last + 1
                    while lo < hi:
                        mid = (lo + hi) >> 1
                        if p_i >= table_lane[mid]:
                            lo = mid + 1
                        else:
                            hi = mid
                    j = lo - 1
            if j == last or table_lane[j] == p_i:
                g = table_grade[j]
            else:
                slope = (table_grade[j + 1] - table_grade[j]) / (table_lane[j + 1] - table_lane[j])
                g = slope * (p_i - table_lane[j]) + table_grade[j]
                if g != g:  # numpy: NaN in one direction, try the other
                    g = slope * (p_i - table_lane[j + 1]) + table_grade[j + 1]
                    if g != g and table_grade[j] == table_grade[j + 1]:
                        g = table_grade[j]

        # eq. 6
        gc_next = _np_minimum(g, gc[i] + lam_dt)
        # eq. 4: s* = s0 + fmax(0, (dv c + T) v); NaN dv (no leader) gives s0
        t = (v_i - v_lead) * dv_factor
        t += T
        s = _np_fmax(t * v_i, 0.0)
        s += s0
        r = s / gap
        r = r * r
        # eq. 3: (v/v_des)^δ
        x = v_i * inv_v_des
        if delta == 4.0:
            x = x * x
            x = x * x
        elif delta == 2.0:
            x = x * x
        elif delta != 1.0:
            x = x**delta
        m = x + r if model_is_idm else _np_maximum(x, r)
        m = 1.0 - m
        m *= alpha_dt
        # eq. 5 times dt
        dg = g - gc_next
        dg *= theta_dt
        v_raw = m - dg
        v_raw += v_i
        if i == abv_index and abv_accel == abv_accel:
            # the AbV's commanded acceleration, under the same safety clip
            v_raw = _py_max(0.0, v_i + abv_accel * dt)
            v_next = _py_min(v_raw, _py_max(0.0, gap / dt))
            a_i = (v_next - v_i) / dt
            forced = True
        else:
            # non-negativity and safety clip
            v_next = _np_maximum(_np_minimum(v_raw, gap * inv_dt), 0.0)
            a_i = (v_next - v_i) * inv_dt
            forced = i >= first_forced
        if v_next < v_raw:
            n_clipped += 1

        accel_out[i] = a_i
        v_start[i] = v_i
        gc[i] = gc_next
        if v_next != v_i or forced:
            changed_idx_out[n_changed] = i
            n_changed += 1
        v_new_out[i] = v_next
        pos[i] = p_i + v_next * dt
        pos_lead = p_i
        v_lead = v_i
    # fuel in a loop of its own: the call to the C library's exp inside the loop above makes
    # the compiler save and restore every live float register (all caller-saved) around it,
    # and the branch on the sign of a mispredicts there: twice the cost
    for i in range(n):
        fuel_ml[i] += vt_micro_rate_scalar(v_start[i], accel_out[i]) * dt * 1000.0
    return n_changed, n_clipped, n_negative


def idm_step_accel(
    pos: NDArray[np.float64],
    v: NDArray[np.float64],
    gc: NDArray[np.float64],
    i: int,
    table_lane: NDArray[np.float64],
    table_grade: NDArray[np.float64],
    driver: KernelDriver,
    dt: float,
) -> float:
    """The acceleration [m/s²] vehicle ``i`` would realise this step by IDM+ (eqs. 2-6, safety
    clip included; what the JAD controller needs of the AbV before it decides): the kernel on
    copies of the slice [leader, i], bit for bit the whole platoon's step for ``i``."""
    lo = max(i - 1, 0)
    m = i + 1 - lo
    accel = np.empty(m)
    advance_platoon(
        pos[lo : i + 1].copy(), v[lo : i + 1], gc[lo : i + 1].copy(), table_lane, table_grade,
        driver, dt, 0, -1, np.nan, np.empty(m), accel, np.empty(m, dtype=np.intp), np.zeros(m),
    )  # fmt: skip
    return float(accel[-1])
