"""The fused sub-steps (jadsumo.truth.substep_kernel) against the per-step path they replace.

The per-step path is the clock's sub-stepped loop before issue 12's fused kernel: one
``advance_platoon`` call per truth step into fresh speed and acceleration arrays, then the loops'
``accumulate_loops`` on the new positions and speeds. The fused calls must give the same
positions, speeds, compensated gradients, accelerations, fuel and loop sums bit for bit
(uint64 views: -0.0 differs from 0.0), and the same counts.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from jadsumo.scenario.schema import Driver, Road
from jadsumo.truth.kernel import advance_platoon, kernel_driver
from jadsumo.truth.loops import accumulate_loop_steps, accumulate_loops
from jadsumo.truth.road import grade
from jadsumo.truth.substep_kernel import advance_substeps, landing_speeds

TABLE_LANE = np.concatenate(([0.0], np.arange(8600.0, 8901.0, 1.0), [10000.0]))
TABLE_GRADE = grade(TABLE_LANE, Road())
LOOPS = np.array([7000.0, 8000.0, 8500.0, 8700.0, 8900.0, 9000.0, 9500.0])
DT = 0.01


def bits(a: Any) -> Any:
    a = np.asarray(a)
    return a.view(np.uint64) if a.dtype == np.float64 else a


def assert_bitwise(a: Any, b: Any, name: str) -> None:
    assert np.asarray(a).shape == np.asarray(b).shape, name
    bad = np.flatnonzero(bits(a).ravel() != bits(b).ravel())
    assert bad.size == 0, f"{name}: {bad.size} differ, first at {bad[:5]}"


def platoon(seed: int, n: int, p: Driver) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A seeded platoon over the sag and the loops: a queue (small gaps, slow or standing, some
    exactly 0 m/s) behind free traffic (long gaps, some cruising at v_des with G_c = G), gaps
    >= 0 (the loops' premise), the front beyond the table's end."""
    rng = np.random.default_rng(seed)
    queue = rng.random(n) < 0.5
    gaps = np.where(queue, rng.uniform(0.5, 8.0, n), rng.uniform(20.0, 120.0, n))
    gaps[rng.random(n) < 0.05] = 0.0
    pos = 10050.0 - np.cumsum(np.concatenate(([0.0], gaps[1:] + p.length_m)))
    v = np.where(queue, rng.uniform(0.0, 8.0, n), rng.uniform(15.0, 27.0, n))
    v[queue & (rng.random(n) < 0.2)] = 0.0
    g = np.interp(pos, TABLE_LANE, TABLE_GRADE)
    gc = g - rng.uniform(0.0, 0.03, n)
    cruise = ~queue & (rng.random(n) < 0.3)
    v[cruise], gc[cruise] = p.v_des_mps, g[cruise]
    return pos, v, gc


def per_step(
    state: tuple[np.ndarray, ...], p: Driver, steps: int, abv: int, a_cmd: float
) -> tuple[Any, ...]:
    """The clock's sub-stepped loop before the fused kernel."""
    pos, v, gc, fuel, acc = (x.copy() for x in state)
    d, n = kernel_driver(p), pos.size
    n_clip = n_neg = 0
    accel = np.empty(n)
    for _ in range(steps):
        v_new, accel, idx = np.empty(n), np.empty(n), np.empty(n, dtype=np.intp)
        _, c, g = advance_platoon(
            pos, v, gc, TABLE_LANE, TABLE_GRADE, d, DT, 0, abv, a_cmd, v_new, accel, idx, fuel
        )
        v = v_new
        accumulate_loops(pos, v, DT, LOOPS, p.length_m, acc)
        n_clip, n_neg = n_clip + c, n_neg + g
    return pos, v, gc, accel, fuel, acc, n_clip, n_neg


def fused(
    state: tuple[np.ndarray, ...], p: Driver, steps: int, abv: int, a_cmd: float
) -> tuple[Any, ...]:
    pos, v, gc, fuel, acc = (x.copy() for x in state)
    n = pos.size
    accel, pos_h, v_h = np.empty(n), np.empty((steps + 2, n)), np.empty((steps + 2, n))
    n_clip, n_neg = advance_substeps(
        pos, v, gc, TABLE_LANE, TABLE_GRADE, kernel_driver(p), DT, steps, abv, a_cmd, accel,
        fuel, pos_h, v_h,
    )  # fmt: skip
    accumulate_loop_steps(pos_h, v_h, steps, n, DT, LOOPS, p.length_m, acc)
    assert_bitwise(pos_h[steps - 1], pos, "last history row = positions")
    assert_bitwise(v_h[steps - 1], v, "last history row = speeds")
    return pos, v, gc, accel, fuel, acc, n_clip, n_neg


NAMES = ("pos", "v", "gc", "accel", "fuel", "loop sums", "n_clipped", "n_negative")


@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("model, delta", [("idm+", 4.0), ("idm", 4.0), ("idm+", 1.7)])
@pytest.mark.parametrize("abv, a_cmd", [(-1, np.nan), (40, np.nan), (40, -0.8), (0, 0.6)])
def test_fused_substeps_equal_the_per_step_path(
    seed: int, model: str, delta: float, abv: int, a_cmd: float
) -> None:
    """30 SUMO steps of 10 truth sub-steps (then 7 and 1): the same state bit for bit."""
    p = replace(Driver(), model=model, delta=delta)  # type: ignore[arg-type]
    pos, v, gc = platoon(seed, 150, p)
    rng = np.random.default_rng(seed + 100)
    a = (pos, v, gc, rng.uniform(0.0, 50.0, pos.size), np.zeros((3, LOOPS.size)))
    b = a
    for steps in [10] * 30 + [7, 1]:
        ra, rb = per_step(a, p, steps, abv, a_cmd), fused(b, p, steps, abv, a_cmd)
        for name, x, y in zip(NAMES, ra, rb, strict=True):
            assert_bitwise(x, y, f"{name} after {steps} steps")
        a = b = (ra[0], ra[1], ra[2], ra[4], ra[5])
    # the platoon did something: braked into the queue, crossed loops, burnt fuel
    assert ra[5][0].sum() >= 3 and ra[5][1].sum() > 0 and np.all(ra[4] > 0)
    assert np.any(ra[3] < -0.5)


def test_fused_substeps_reject_bad_sizes() -> None:
    pos, v, gc = platoon(1, 5, Driver())
    d, e = kernel_driver(Driver()), np.empty(5)
    for steps, rows in ((0, 3), (4, 3)):
        with pytest.raises(ValueError):
            advance_substeps(
                pos, v, gc, TABLE_LANE, TABLE_GRADE, d, DT, steps, -1, np.nan, e, np.zeros(5),
                np.empty((rows, 5)), np.empty((rows, 5)),
            )  # fmt: skip


def test_landing_speeds_equal_the_numpy_path() -> None:
    """v = max((p_truth - p_SUMO)/Δt_SUMO, 0), sent if changed or fresh, SUMO's position
    advanced by it; ties at zero (-0.0), standstill round-off and NaN included."""
    rng = np.random.default_rng(5)
    n, dts = 200, 0.1
    sumo = rng.uniform(0.0, 9000.0, n)
    pos = sumo + rng.uniform(0.0, 2.5, n)
    pos[:20] = sumo[:20]  # standing: 0.0
    pos[20:30] = sumo[20:30] - 1e-13  # round-off below: -> 0.0
    pos[30:35] = np.nextafter(sumo[30:35], -np.inf)
    pos[35] = np.nan
    sent = np.where(rng.random(n) < 0.5, (pos - sumo) / dts, rng.uniform(0.0, 25.0, n))
    sent[:10] = -0.0
    for n_fresh in (0, 3, n + 5):
        want_v = np.maximum((pos - sumo) / dts, 0.0)
        send = want_v != sent
        send[n - min(n_fresh, n) :] = True
        want_pos = sumo + want_v * dts
        got_pos, v_out, idx = sumo.copy(), np.empty(n), np.empty(n, dtype=np.intp)
        k = landing_speeds(pos, got_pos, sent, dts, n_fresh, v_out, idx)
        assert_bitwise(v_out, want_v, "speeds")
        assert_bitwise(idx[:k], np.flatnonzero(send), "sent")
        assert_bitwise(got_pos, want_pos, "SUMO's positions")
        assert 50 < k < n or n_fresh > n
