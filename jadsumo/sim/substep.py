"""The sub-stepped SUMO step (``sumo.step_s`` a whole multiple ``sub`` of Δt_vt, issue 12).

Between two SUMO steps the truth makes ``sub`` steps of Δt_vt in compiled calls
(:func:`jadsumo.truth.substep_kernel.advance_substeps`, the loops booked at every one by
:meth:`jadsumo.truth.loops.LoopMeter.steps`); a SUMO step is split into several calls only
where a ``[driver]`` change takes effect or, with a controlled AbV on the road, the controller
decides (a control step; its command holds until the next), so the result is bit for bit the
per-step loop's (``tests/sim/test_substep.py``). Then every vehicle is sent the one speed whose
SUMO update, p + v·Δt_SUMO (Euler, speed mode 32), lands on the truth's position from SUMO's
own. :func:`sub_steps` is :meth:`jadsumo.sim.clock.CoSimulation.step`'s truth part in this mode.
"""

from __future__ import annotations

from time import perf_counter as clock
from typing import TYPE_CHECKING

import numpy as np

from jadsumo.numeric import FloatArray
from jadsumo.truth.substep_kernel import advance_substeps, landing_speeds

if TYPE_CHECKING:
    from jadsumo.sim.clock import CoSimulation

__all__ = ["advance_chunk", "chunk_end", "sub_steps"]


def sub_steps(run: CoSimulation, k: int, t0: float) -> float:
    """SUMO step k's truth: ``run.sub`` truth steps (the loops measure each), then the speeds
    that land SUMO on the truth are sent; returns the wall time at the end."""
    plat, loops, dt = run.plat, 0.0, run.dt
    n = len(plat.ids)
    plat.v, plat.accel = plat.v.copy(), np.empty(n)
    pos_h, v_h = np.empty((run.sub, n)), np.empty((run.sub, n))
    kt, end = k * run.sub, (k + 1) * run.sub
    while kt < end:
        run.driver_changes(kt)
        m = chunk_end(run, kt, end)
        advance_chunk(run, kt, m - kt, pos_h, v_h)
        t_l = clock()
        run.meter.steps(pos_h, v_h, m - kt, n, dt)
        loops += clock() - t_l
        kt = m
    v_sumo, idx = np.empty(n), np.empty(n, dtype=np.intp)
    n_send = landing_speeds(
        plat.pos, plat.sumo_pos, plat.v_sumo, run.dt_sumo, plat.n_fresh, v_sumo, idx
    )
    t1 = run.send_speeds(idx[:n_send], v_sumo)
    plat.v_sumo = v_sumo
    t2 = clock()
    run.tm.model += t1 - t0 - loops
    run.tm.loops += loops
    run.tm.set_speed += t2 - t1
    return t2


def chunk_end(run: CoSimulation, kt: int, end: int) -> int:
    """The first truth step after ``kt`` (at most ``end``) where a driver change takes effect
    or, with a controlled AbV on the road, the controller decides."""
    m = min(end, run.changes[0][0]) if run.changes else end
    if run.jad is not None and run.abv_on_road:
        m = min(m, (kt // run.every_ctrl + 1) * run.every_ctrl)
    return max(m, kt + 1)


def advance_chunk(
    run: CoSimulation, kt: int, steps: int, pos_h: FloatArray, v_h: FloatArray
) -> None:
    """Truth steps kt .. kt + steps - 1 in one compiled call, the AbV's command held (as
    :meth:`jadsumo.sim.clock.CoSimulation.advance` makes one step, the controller's record
    included); row m of ``pos_h``/``v_h`` receives the state after step kt + m."""
    plat, n = run.plat, len(run.plat.ids)
    t_c = clock()
    abv_i, abv_cmd = run.abv_command(kt, plat.v)
    v_abv = plat.v[abv_i] if abv_i >= 0 else np.nan  # a copy: plat.v is updated in place
    t_k = clock()
    n_clip, n_neg = advance_substeps(
        plat.pos, plat.v, plat.gc, run.table_lane, run.table_grade, run.kdriver, run.dt, steps,
        abv_i, abv_cmd, plat.accel, plat.fuel, pos_h, v_h,
    )  # fmt: skip
    run.tm.kernel += clock() - t_k
    if run.jad is not None:
        run.tm.control += t_k - t_c
    run.stats.safety_clips += n_clip
    run.stats.collisions += n_neg
    run.stats.vehicle_steps += n * steps
    if run.jad is not None and abv_i >= 0 and kt % run.every_ctrl == 0:
        v_rec = np.nan if run.abv_a is None else v_h[0, abv_i]
        run.jad.record(kt * run.dt, run.x_abv, v_abv, v_rec, run.mode)
