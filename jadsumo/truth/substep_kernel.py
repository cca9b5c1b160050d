"""The truth's sub-steps in one compiled call (numba): ``n_steps`` truth steps of the platoon.

In sub-stepped mode (SUMO's step a whole multiple of Δt_vt, :mod:`jadsumo.sim.substep`) the
truth makes ``sub`` = Δt_SUMO/Δt_vt steps between two SUMO steps. Driven from Python, each cost
a kernel dispatch, array allocations and the loops' call besides the step itself, as much as
the step at a hundred vehicles; :func:`advance_substeps` makes them all in one call. Each of
its steps is :func:`jadsumo.truth.kernel.advance_platoon` itself, on the same operands in the
same order (the speeds updated in place: the kernel allows ``v_new_out`` to be ``v``), so
positions, speeds, compensated gradients, accelerations and fuel are bit for bit those of the
per-step loop. The positions and speeds after every step go to ``pos_hist``/``v_hist``, from
which :func:`jadsumo.truth.loops.accumulate_loop_steps` books the loops step by step, as before
(a second compiled call, so that the run's timings still tell the loops from the model).

Within one call the driver parameters and the AbV's command are held: the clock splits a SUMO
step at the truth steps where a ``[driver]`` change takes effect or the controller decides (a
control step), so a control step shorter than SUMO's, or not aligned with it, stays exact.

The compiled cache is stamped with every compiled source (:func:`jadsumo.numeric.njit`), so an
edit of :mod:`jadsumo.truth.kernel` or :mod:`jadsumo.truth.fuel` recompiles this file too.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from jadsumo.numeric import njit
from jadsumo.truth.kernel import KernelDriver, advance_platoon

__all__ = ["advance_substeps", "landing_speeds"]


@njit
def advance_substeps(
    pos: NDArray[np.float64],
    v: NDArray[np.float64],
    gc: NDArray[np.float64],
    table_lane: NDArray[np.float64],
    table_grade: NDArray[np.float64],
    driver: KernelDriver,
    dt: float,
    n_steps: int,
    abv_index: int,
    abv_accel: float,
    accel_out: NDArray[np.float64],
    fuel_ml: NDArray[np.float64],
    pos_hist: NDArray[np.float64],
    v_hist: NDArray[np.float64],
) -> tuple[int, int]:
    """``n_steps`` truth steps of a platoon ordered front to back, in place.

    Equal bit for bit to::

        for m in range(n_steps):
            v_new = np.empty(n)
            advance_platoon(pos, v, gc, table_lane, table_grade, driver, dt, 0, abv_index,
                            abv_accel, v_new, accel_out, idx, fuel_ml)
            v = v_new;  pos_hist[m, :n] = pos;  v_hist[m, :n] = v

    Args:
        pos: Lane positions of the fronts [m]; advanced in place.
        v: Speeds [m/s]; overwritten with the speeds after the last step.
        gc: Compensated gradients G_c [-]; updated in place.
        table_lane, table_grade: The grade table (:func:`advance_platoon`).
        driver: The driver parameters, held over the ``n_steps``.
        dt: The truth step Δt_vt [s], > 0.
        n_steps: Truth steps to make, >= 1.
        abv_index: Index of the AbV, or -1.
        abv_accel: Its commanded acceleration [m/s²], held over the ``n_steps``, or NaN.
        accel_out: Output, the accelerations of the last step [m/s²].
        fuel_ml: In/out, cumulative fuel per vehicle [ml].
        pos_hist, v_hist: Output, shape (>= n_steps, >= n): row m the positions and speeds
            after step m (what the loops measure).

    Returns:
        ``(n_clipped, n_negative_gaps)`` summed over the steps.

    Raises:
        ValueError: If ``n_steps < 1`` or the history is too small (and as
            :func:`advance_platoon`).
    """
    n = pos.shape[0]
    if n_steps < 1:
        raise ValueError("n_steps must be >= 1")
    if (
        min(pos_hist.shape[0], v_hist.shape[0]) < n_steps
        or min(pos_hist.shape[1], v_hist.shape[1]) < n
    ):
        raise ValueError("pos_hist and v_hist must hold n_steps rows of the platoon")
    idx = np.empty(n, dtype=np.intp)
    n_clipped = 0
    n_negative = 0
    for m in range(n_steps):
        _, n_clip, n_neg = advance_platoon(
            pos, v, gc, table_lane, table_grade, driver, dt, 0, abv_index, abv_accel, v,
            accel_out, idx, fuel_ml,
        )  # fmt: skip
        n_clipped += n_clip
        n_negative += n_neg
        for i in range(n):
            pos_hist[m, i] = pos[i]
            v_hist[m, i] = v[i]
    return n_clipped, n_negative


@njit
def landing_speeds(
    pos: NDArray[np.float64],
    sumo_pos: NDArray[np.float64],
    v_sent: NDArray[np.float64],
    dt_sumo: float,
    n_fresh: int,
    v_out: NDArray[np.float64],
    idx_out: NDArray[np.intp],
) -> int:
    """The speeds that land SUMO's Euler step on the truth's positions, in one pass.

    Equal bit for bit to the numpy::

        v_out = np.maximum((pos - sumo_pos) / dt_sumo, 0.0)  # >= 0: SUMO keeps control
        send = (v_out != v_sent) | (index >= n - n_fresh)     # changed, or new to SUMO
        idx_out[:n_send] = np.flatnonzero(send)
        sumo_pos += v_out * dt_sumo                            # what SUMO's step will do

    Args:
        pos: The truth's positions [m] at the end of the SUMO step.
        sumo_pos: SUMO's positions [m] at its start; advanced in place.
        v_sent: The speeds SUMO was last sent [m/s].
        dt_sumo: SUMO's step [s].
        n_fresh: The last ``n_fresh`` vehicles are always sent (clamped to [0, n]).
        v_out: Output, the speeds to impose [m/s].
        idx_out: Output, ``[:n_send]`` the indices of those to send (ascending).

    Returns:
        ``n_send``.
    """
    n = pos.shape[0]
    first_forced = n - min(max(n_fresh, 0), n)
    n_send = 0
    for i in range(n):
        x = (pos[i] - sumo_pos[i]) / dt_sumo
        v = x if x != x else (x if x > 0.0 else 0.0)  # np.maximum(x, 0.0): 0.0 on a tie
        v_out[i] = v
        if v != v_sent[i] or i >= first_forced:
            idx_out[n_send] = i
            n_send += 1
        sumo_pos[i] = sumo_pos[i] + v * dt_sumo
    return n_send
