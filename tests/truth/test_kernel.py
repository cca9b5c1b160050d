"""Tests for jadsumo.truth.kernel: the fused numba step equals the numpy path of cosim bit for bit.

The fuel it accumulates equals jadsumo.truth.fuel.vt_micro_rate (numpy) at (v(t), accel) to 1e-12
relative (FMA contraction in the fuel polynomial, the C library's exp).

The reference is cosim.py's per-step numpy block (gaps, leader speeds, np.interp of the grade
table, truth.step_speeds, the collision count, the changed-speed indices, the Euler move).
Floats are compared through their bit patterns (uint64 views), which is stricter than
``np.array_equal`` (it also tells -0.0 from 0.0).

For δ not in {1, 2, 4} the truth model calls ``np.power``, which on AVX-512 CPUs is numpy's own
SIMD pow, 1 ulp off the C library's pow for ~5 % of the arguments; the kernel uses the C
library's pow. Those cases are compared bit for bit with truth.py evaluated with the C
library's pow (``math.pow``), and to within rounding with plain truth.py.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from jadsumo.scenario.schema import Driver, Road
from jadsumo.truth import idm as truth
from jadsumo.truth.fuel import vt_micro_rate, vt_micro_rate_scalar
from jadsumo.truth.idm import step_speeds
from jadsumo.truth.kernel import advance_platoon, idm_step_accel, kernel_driver
from jadsumo.truth.road import grade

FloatArray = truth.FloatArray
IntArray = np.ndarray[Any, np.dtype[np.intp]]
StepResult = tuple[FloatArray, FloatArray, FloatArray, FloatArray, IntArray, int, int]

ROAD = Road()
# the cosim's grade table: shape points at the entrance, every metre through the sag, the exit
TABLE_LANE = np.concatenate(([0.0], np.arange(8600.0, 8901.0, 1.0), [10000.0]))
TABLE_GRADE = grade(TABLE_LANE, ROAD)
P = Driver()
EXACT_DELTAS = (1.0, 2.0, 4.0)  # no np.power in truth.py


def assert_bitwise(a: Any, b: Any, name: str = "") -> None:
    a = np.asarray(a)
    b = np.asarray(b)
    assert a.dtype == b.dtype, name
    assert a.shape == b.shape, name
    if a.dtype == np.float64:
        bad = np.flatnonzero(a.view(np.uint64) != b.view(np.uint64))
        assert bad.size == 0, (
            f"{name}: {bad.size} differ, at {bad[:5]}: {a[bad[:5]]} vs {b[bad[:5]]}"
        )
    else:
        assert np.array_equal(a, b), name


class _NumpyWithLibmPow:
    """numpy, except that ``power`` is the C library's pow, element by element."""

    def __getattr__(self, name: str) -> Any:
        return getattr(np, name)

    @staticmethod
    def power(x: Any, y: float, out: FloatArray | None = None) -> FloatArray:
        xa = np.asarray(x, dtype=np.float64)
        res = np.array([math.pow(float(e), y) for e in xa.ravel()]).reshape(xa.shape)
        if out is None:
            return res
        out[...] = res
        return out


def reference_step(
    pos: FloatArray, v: FloatArray, gc: FloatArray, p: Driver, dt: float, n_fresh: int
) -> StepResult:
    """cosim.py's numpy block; returns (pos_next, v_new, gc_next, accel, idx, n_clip, n_neg)."""
    n = len(pos)
    length = p.length_m
    gap = np.empty(n)
    gap[0] = np.inf
    np.subtract(pos[:-1] - length, pos[1:], out=gap[1:])
    v_lead = np.empty(n)
    v_lead[0] = np.nan
    v_lead[1:] = v[:-1]
    g = np.interp(pos, TABLE_LANE, TABLE_GRADE)
    v_new, gc_next, accel, n_clip = step_speeds(v, gap, v_lead, g, gc, p, dt)
    n_neg = int(np.count_nonzero(gap[1:] < 0.0))
    changed = v_new != v
    if n_fresh:
        changed[n - n_fresh :] = True
    idx = np.flatnonzero(changed)
    pos_next = pos + v_new * dt
    return pos_next, v_new, gc_next, accel, idx, n_clip, n_neg


def kernel_call(
    pos: FloatArray,
    v: FloatArray,
    gc: FloatArray,
    p: Driver,
    dt: float,
    n_fresh: int,
    v_new: FloatArray,
    accel: FloatArray,
    idx: IntArray,
    fuel: FloatArray | None = None,
    abv_index: int = -1,
    abv_accel: float = np.nan,
) -> tuple[int, int, int]:
    if fuel is None:
        fuel = np.zeros(len(pos))
    return advance_platoon(
        pos, v, gc, TABLE_LANE, TABLE_GRADE, kernel_driver(p), dt, n_fresh, abv_index,
        abv_accel, v_new, accel, idx, fuel,
    )  # fmt: skip


SENTINEL = -12345.0
N_SPARE = 3  # output arrays are longer than the platoon: the tail must stay untouched


def kernel_step(
    pos: FloatArray, v: FloatArray, gc: FloatArray, p: Driver, dt: float, n_fresh: int
) -> StepResult:
    """The kernel on copies of the state, in the same return layout as reference_step.

    Also checks the fuel it adds to a running total (0 to 50 ml) against the numpy model.
    """
    n = len(pos)
    pos_k = pos.copy()
    gc_k = gc.copy()
    v_k = v.copy()
    v_new = np.full(n + N_SPARE, SENTINEL)
    accel = np.full(n + N_SPARE, SENTINEL)
    idx = np.full(n + N_SPARE, -7, dtype=np.intp)
    fuel0 = np.linspace(0.0, 50.0, n)
    fuel = np.concatenate((fuel0, np.full(N_SPARE, SENTINEL)))
    n_changed, n_clip, n_neg = kernel_call(
        pos_k, v_k, gc_k, p, dt, n_fresh, v_new, accel, idx, fuel
    )
    assert_bitwise(v_k, v)  # v is read only
    assert np.all(v_new[n:] == SENTINEL)
    assert np.all(accel[n:] == SENTINEL)
    assert np.all(idx[n_changed:] == -7)
    assert np.all(fuel[n:] == SENTINEL)
    want = fuel0 + vt_micro_rate(v, accel[:n]) * dt * 1000.0
    np.testing.assert_allclose(fuel[:n], want, rtol=1e-12, atol=0.0)
    return pos_k, v_new[:n], gc_k, accel[:n], idx[:n_changed], n_clip, n_neg


def assert_same_step(a: StepResult, b: StepResult) -> None:
    names = ("pos", "v_new", "gc", "accel", "changed_idx", "n_clipped", "n_negative_gaps")
    for name, x, y in zip(names, a, b, strict=True):
        if isinstance(x, np.ndarray):
            assert_bitwise(x, y, name)
        else:
            assert type(x) is int and type(y) is int, name
            assert x == y, name


def random_platoon(
    rng: np.random.Generator, n: int, p: Driver
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Positions (front to back), speeds and compensated gradients of a random platoon.

    Gaps log-uniform 0.1-300 m with some zero and negative (overlapping) ones, some positions
    on the table's nodes, platoons reaching beyond both ends of the table; speeds 0-27 with
    exact 0 and v_des; some vehicles cruising (v = v_des, G_c = G: speed unchanged for IDM+).
    """
    gaps = 10.0 ** rng.uniform(-1.0, np.log10(300.0), n)
    u = rng.random(n)
    gaps[u < 0.04] = -rng.uniform(0.0, 6.0, np.count_nonzero(u < 0.04))  # overlaps
    gaps[(u >= 0.04) & (u < 0.06)] = 0.0
    # n <= 50: ~2 km from the sag to past the exit; n = 500: ~20 km, from x < 0 to x > 10 km
    front = rng.uniform(8400.0, 10300.0) if n <= 50 else rng.uniform(10100.0, 12000.0)
    pos = front - np.cumsum(np.concatenate(([0.0], gaps[1:] + p.length_m)))
    on_node = rng.random(n) < 0.1
    pos[on_node] = np.round(pos[on_node])
    v = rng.uniform(0.0, 27.0, n)
    w = rng.random(n)
    v[w < 0.05] = 0.0
    v[(w >= 0.05) & (w < 0.1)] = p.v_des_mps
    g = np.interp(pos, TABLE_LANE, TABLE_GRADE)
    gc = g - rng.uniform(0.0, 0.04, n)
    z = rng.random(n)
    gc[z < 0.15] = g[z < 0.15]
    gc[(z >= 0.15) & (z < 0.25)] += 0.05  # above G: G_c(t) = G at once
    cruise = rng.random(n) < 0.1
    v[cruise] = p.v_des_mps
    gc[cruise] = g[cruise]
    return pos, v, gc


def _params(model: str, delta: float) -> Driver:
    return replace(P, model=model, delta=delta)  # type: ignore[arg-type]


# --------------------------------------------------------------------------------------------
# One step on random platoons
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [1, 2, 50, 500])
@pytest.mark.parametrize("n_fresh", [0, 3])
@pytest.mark.parametrize("dt", [0.1, 0.01])
@pytest.mark.parametrize("delta", [4.0, 3.5, 2.0, 1.0])
@pytest.mark.parametrize("model", ["idm+", "idm"])
def test_random_platoons_bitwise(
    model: str, delta: float, dt: float, n_fresh: int, n: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    if delta not in EXACT_DELTAS:
        monkeypatch.setattr(truth, "np", _NumpyWithLibmPow())
    p = _params(model, delta)
    rng = np.random.default_rng([n, n_fresh, int(dt * 100), int(delta * 10), len(model)])
    for _ in range(6):
        pos, v, gc = random_platoon(rng, n, p)
        ref = reference_step(pos, v, gc, p, dt, min(n_fresh, n))
        assert_same_step(kernel_step(pos, v, gc, p, dt, n_fresh), ref)


def test_random_platoons_cover_the_edge_cases() -> None:
    """The random platoons do reach every branch the bitwise test is meant to cover."""
    rng = np.random.default_rng([500, 3, 10, 40, 4])
    pos, v, gc = random_platoon(rng, 500, P)
    _, v_new, gc_next, _, idx, n_clip, n_neg = reference_step(pos, v, gc, P, 0.1, 3)
    assert n_clip > 0 and n_neg > 0
    assert 0 < len(idx) < 500  # some speeds unchanged
    assert np.any(v_new == 0.0)
    assert np.any(pos < 0.0) and np.any(pos > 10000.0)
    in_sag = (pos > 8600.0) & (pos < 8900.0)
    assert np.any(in_sag & (pos == np.round(pos)))  # on a node
    assert np.any(in_sag & (pos != np.round(pos)))
    g = np.interp(pos, TABLE_LANE, TABLE_GRADE)
    assert np.any(gc_next == g) and np.any(gc_next < g)


@pytest.mark.parametrize("model", ["idm+", "idm"])
def test_general_delta_matches_numpy_power_within_rounding(model: str) -> None:
    """δ = 3.5 with numpy's own pow: equal up to the last bit or so."""
    p = _params(model, 3.5)
    rng = np.random.default_rng(35)
    for dt in (0.1, 0.01):
        pos, v, gc = random_platoon(rng, 500, p)
        ref = reference_step(pos, v, gc, p, dt, 0)
        got = kernel_step(pos, v, gc, p, dt, 0)
        np.testing.assert_allclose(got[1], ref[1], rtol=0, atol=1e-13)  # v_new
        np.testing.assert_allclose(got[3], ref[3], rtol=0, atol=1e-13 / dt)  # accel
        np.testing.assert_allclose(got[0], ref[0], rtol=0, atol=1e-12)  # pos
        assert_bitwise(got[2], ref[2])  # gc does not involve δ
        assert got[6] == ref[6]


def test_v_new_out_may_alias_v() -> None:
    rng = np.random.default_rng(7)
    pos, v, gc = random_platoon(rng, 200, P)
    ref = reference_step(pos, v, gc, P, 0.1, 2)
    n = len(pos)
    pos_k, gc_k, v_k = pos.copy(), gc.copy(), v.copy()
    accel = np.empty(n)
    idx = np.empty(n, dtype=np.intp)
    n_changed, n_clip, n_neg = kernel_call(pos_k, v_k, gc_k, P, 0.1, 2, v_k, accel, idx)
    assert_same_step((pos_k, v_k, gc_k, accel, idx[:n_changed], n_clip, n_neg), ref)


# --------------------------------------------------------------------------------------------
# Closed loop through the sag
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("model", "delta", "dt"),
    [("idm+", 4.0, 0.1), ("idm", 4.0, 0.1), ("idm+", 3.5, 0.1), ("idm+", 4.0, 0.01)],
)
def test_closed_loop_stays_bitwise_identical(
    model: str, delta: float, dt: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    """2000 steps of a dense platoon through the sag: kernel state == numpy state every step.

    The kernel runs the way the co-simulation would use it: state arrays updated in place,
    ``v_new_out`` aliasing ``v``, output buffers reused, fuel accumulated over the run.
    """
    if delta not in EXACT_DELTAS:
        monkeypatch.setattr(truth, "np", _NumpyWithLibmPow())
    p = _params(model, delta)
    rng = np.random.default_rng(2000)
    n = 60
    gaps = rng.uniform(8.0, 30.0, n)
    front = 8400.0 if dt == 0.1 else 8650.0  # dt = 0.01: 20 s, stay in and around the sag
    pos = front - np.cumsum(np.concatenate(([0.0], gaps[1:] + p.length_m)))
    v = rng.uniform(18.0, 27.0, n)
    v[0] = p.v_des_mps
    gc = np.interp(pos, TABLE_LANE, TABLE_GRADE)
    pos_k, v_k, gc_k = pos.copy(), v.copy(), gc.copy()
    accel_k = np.empty(n)
    idx_k = np.empty(n, dtype=np.intp)
    fuel_k = np.zeros(n)
    fuel_ref = np.zeros(n)
    totals = np.zeros(3, dtype=np.int64)
    for k in range(2000):
        n_fresh = 3 if k == 0 else 0
        ref = reference_step(pos, v, gc, p, dt, n_fresh)
        fuel_ref += vt_micro_rate(v, ref[3]) * dt * 1000.0  # at v(t) and the accel over the step
        pos, v_new, gc, _accel, idx, n_clip, n_neg = ref
        n_changed, n_clip_k, n_neg_k = kernel_call(
            pos_k, v_k, gc_k, p, dt, n_fresh, v_k, accel_k, idx_k, fuel_k
        )
        assert_bitwise(pos_k, pos)
        assert_bitwise(v_k, v_new)
        assert_bitwise(gc_k, gc)
        assert_bitwise(accel_k, _accel)
        assert_bitwise(idx_k[:n_changed], idx)
        assert (n_clip_k, n_neg_k) == (n_clip, n_neg)
        totals += (len(idx), n_clip, n_neg)
        v = v_new
    # the run did go through the sag and past the end of the table (dt = 0.1)
    g_end = np.interp(pos, TABLE_LANE, TABLE_GRADE)
    assert np.any(gc < g_end)  # still compensating somewhere
    if dt == 0.1:
        assert pos[0] > 10000.0 and pos[-1] > 8900.0
    assert totals[0] > 0
    # fuel: accumulated in place at the speed before the move although v_new_out aliases v
    np.testing.assert_allclose(fuel_k, fuel_ref, rtol=1e-12, atol=0.0)
    assert np.all(fuel_k > 0.0)


# --------------------------------------------------------------------------------------------
# Interpolation, edge cases, validation
# --------------------------------------------------------------------------------------------


def kernel_grade(x: FloatArray, xp: FloatArray, fp: FloatArray) -> FloatArray:
    """The kernel's interpolated grade at positions ``x`` (in this order).

    With G_c(t - dt) = +inf, eq. 6 gives G_c(t) = min(G, inf) = G, bit for bit.
    """
    n = len(x)
    gc = np.full(n, np.inf)
    out = (np.empty(n), np.empty(n), np.empty(n, dtype=np.intp), np.zeros(n))
    advance_platoon(
        x.copy(), np.full(n, 20.0), gc, xp, fp, kernel_driver(P), 0.1, 0, -1, np.nan, *out
    )
    return gc


@pytest.mark.parametrize(
    ("xp", "fp"),
    [
        (TABLE_LANE, TABLE_GRADE),
        (TABLE_LANE / 1.0000123, TABLE_GRADE),  # lane positions: not on round numbers
        (np.array([1.0]), np.array([5.0])),
        (np.array([0.0, 1.0, 1.0, 2.0]), np.array([0.0, 5.0, 6.0, 7.0])),  # a tie
        (
            np.array([0.0, 1.0, 1.0, 1.0, 2.0, 3.0, 3.0]),
            np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]),
        ),
        (np.array([0.0, 2.0, 4.0]), np.array([-np.inf, np.inf, np.inf])),  # NaN fallbacks
        (np.array([-1e308, 1e308]), np.array([0.0, 1.0])),  # xp[1] - xp[0] = inf
    ],
)
def test_interp_matches_numpy(xp: FloatArray, fp: FloatArray) -> None:
    """Grades bit for bit as np.interp: nodes, midpoints, random points, beyond both ends, NaN,
    in platoon order (descending), ascending and shuffled (the segment hint is then wrong)."""
    rng = np.random.default_rng(len(xp))
    lo, hi = float(xp[0]), float(xp[-1])
    u = rng.uniform(-0.1, 1.1, 3000)
    k = rng.integers(0, max(len(xp) - 1, 1), 3000)  # points inside random segments
    w = rng.random(3000)
    with np.errstate(invalid="ignore", over="ignore"):
        in_segments = (1.0 - w) * xp[k] + w * xp[np.minimum(k + 1, len(xp) - 1)]
    x = np.concatenate(
        (
            xp,
            0.5 * xp[:-1] + 0.5 * xp[1:],
            (1.0 - u) * lo + u * hi if hi > lo else lo + u - 0.5,
            in_segments,
            [lo - 1.0, hi + 1.0, np.nan, -np.inf, np.inf, np.nextafter(hi, -np.inf)],
        )
    )
    descending = np.sort(x)[::-1].copy()  # NaN first
    for order in (descending, descending[::-1].copy(), rng.permutation(x)):
        assert_bitwise(kernel_grade(order, xp, fp), np.interp(order, xp, fp))


def test_zero_gap_at_standstill_stops_without_warning() -> None:
    # gap 0: s*/s = inf, a = -inf, v_next = 0 (not counted as a clip); gap < 0 counted
    pos = np.array([100.0, 96.0, 93.0])  # gaps: inf, 0, -1
    v = np.array([10.0, 5.0, 0.0])
    gc = np.interp(pos, TABLE_LANE, TABLE_GRADE)
    ref = reference_step(pos, v, gc, P, 0.1, 0)
    got = kernel_step(pos, v, gc, P, 0.1, 0)
    assert_same_step(got, ref)
    assert got[1][1] == 0.0 and got[1][2] == 0.0
    assert (got[5], got[6]) == (0, 1)
    assert np.array_equal(got[4], [0, 1])  # vehicle 2 stays at 0: unchanged


def test_empty_platoon() -> None:
    e = np.empty(0)
    gc = np.empty(0)
    i0 = np.empty(0, dtype=np.intp)
    out = kernel_call(e, e, gc, P, 0.1, 0, np.empty(0), np.empty(0), i0, np.empty(0))
    assert out == (0, 0, 0)
    # n_fresh larger than the platoon is clamped
    assert kernel_call(e, e, gc, P, 0.1, 5, e, e, i0, np.empty(0)) == (0, 0, 0)


def test_n_fresh_is_clamped_to_the_platoon() -> None:
    rng = np.random.default_rng(11)
    pos, v, gc = random_platoon(rng, 4, P)
    ref = reference_step(pos, v, gc, P, 0.1, 4)
    assert_same_step(kernel_step(pos, v, gc, P, 0.1, 10), ref)


def test_validation() -> None:
    n = 5
    pos = np.linspace(1000.0, 900.0, n)
    v = np.full(n, 20.0)
    gc = np.zeros(n)
    ok = (np.empty(n), np.empty(n), np.empty(n, dtype=np.intp))
    with pytest.raises(ValueError, match="dt must be > 0"):
        kernel_call(pos, v, gc, P, 0.0, 0, *ok)
    with pytest.raises(ValueError, match="at least as long"):
        kernel_call(pos, v, gc, P, 0.1, 0, ok[0], ok[1], np.empty(n - 1, dtype=np.intp))
    with pytest.raises(ValueError, match="at least as long"):
        kernel_call(pos, v, gc, P, 0.1, 0, np.empty(n - 1), ok[1], ok[2])
    with pytest.raises(ValueError, match="at least as long"):
        kernel_call(pos, v, gc, P, 0.1, 0, *ok, np.zeros(n - 1))
    with pytest.raises(ValueError, match="non-empty"):
        advance_platoon(
            pos, v, gc, TABLE_LANE, TABLE_GRADE[:-1], kernel_driver(P), 0.1, 0, -1, np.nan, *ok,
            np.zeros(n),
        )  # fmt: skip


# --------------------------------------------------------------------------------------------
# The AbV under command
# --------------------------------------------------------------------------------------------


def commanded_reference(
    pos: FloatArray, v: FloatArray, gc: FloatArray, p: Driver, dt: float, i: int, a: float
) -> tuple[StepResult, FloatArray]:
    """The clock's law before it moved into the kernel: the whole platoon by IDM+
    (reference_step), then the AbV's speed, acceleration, position and fuel overwritten in
    Python (Python's min/max, the gap divided by dt), the AbV appended to the changed list.
    Returns the step and the fuel added per vehicle [ml]."""
    pos_next, v_new, gc_next, accel, idx, n_clip, n_neg = reference_step(pos, v, gc, p, dt, 0)
    fuel = vt_micro_rate(v, accel) * dt * 1000.0
    p_lead = pos[i - 1] if i else np.inf
    gap = p_lead - p.length_m - pos[i]
    v_cmd = min(max(0.0, v[i] + a * dt), max(0.0, gap / dt))
    v_new, accel, pos_next = v_new.copy(), accel.copy(), pos_next.copy()
    v_new[i] = v_cmd
    accel[i] = (v_cmd - v[i]) / dt
    pos_next[i] = pos[i] + v_cmd * dt
    fuel[i] = vt_micro_rate_scalar(v[i], accel[i]) * dt * 1000.0
    idx = np.unique(np.append(idx, i))
    return (pos_next, v_new, gc_next, accel, idx, n_clip, n_neg), fuel


@pytest.mark.parametrize("a_cmd", [-1.0, -0.2, 0.0, 0.7, 30.0, -300.0])
def test_commanded_abv_is_the_clocks_law(a_cmd: float) -> None:
    """A commanded AbV moves exactly as the clock moved it when it overwrote the kernel's IDM+
    step (speed, acceleration, position and fuel bit for bit), everyone else as before; a
    command the gap cannot take is clipped to gap/dt (and counted), one below -v/dt stops."""
    rng = np.random.default_rng([7, int(a_cmd * 10) % 1000])
    clipped = 0
    for n in (1, 2, 50):
        for _ in range(4):
            pos, v, gc = random_platoon(rng, n, P)
            i = int(rng.integers(0, n))
            ref, fuel_ref = commanded_reference(pos, v, gc, P, 0.1, i, a_cmd)
            pos_k, v_k, gc_k = pos.copy(), v.copy(), gc.copy()
            v_new, accel = np.empty(n), np.empty(n)
            idx, fuel = np.empty(n, dtype=np.intp), np.zeros(n)
            n_changed, n_clip, n_neg = kernel_call(
                pos_k, v_k, gc_k, P, 0.1, 0, v_new, accel, idx, fuel, i, a_cmd
            )
            names = ("pos", "v_new", "gc", "accel", "changed_idx")
            got = (pos_k, v_new, gc_k, accel, idx[:n_changed])
            for name, x, y in zip(names, got, ref[:5], strict=True):
                assert_bitwise(x, y, name)
            assert_bitwise(fuel[i], fuel_ref[i], "fuel of the AbV")
            np.testing.assert_allclose(fuel, fuel_ref, rtol=1e-12, atol=0.0)
            assert n_neg == ref[6]
            # the clip count: everyone else's IDM+ clips, and the AbV's own instead of its
            # IDM+ one
            gap = (pos[i - 1] - P.length_m - pos[i]) if i else np.inf
            v_lead = v[i - 1] if i else np.nan
            g = np.interp(pos[i], TABLE_LANE, TABLE_GRADE)
            idm_clipped = step_speeds(v[i], gap, v_lead, g, gc[i], P, 0.1)[3]
            abv_clipped = int(v_new[i] < max(0.0, v[i] + a_cmd * 0.1))
            assert n_clip == ref[5] - idm_clipped + abv_clipped
            assert v_new[i] <= max(0.0, gap / 0.1)
            clipped += abv_clipped
    if a_cmd == 30.0:
        assert clipped > 0  # the clip did bind on the AbV


def test_commanded_abv_clip_is_counted() -> None:
    # AbV 2 m behind a stopped leader, commanded +200 m/s² from 10 m/s: 10 + 20 > 2/0.1 = 20
    pos = np.array([100.0, 94.0])
    v = np.array([0.0, 10.0])
    gc = np.interp(pos, TABLE_LANE, TABLE_GRADE)
    v_new, accel, idx = np.empty(2), np.empty(2), np.empty(2, dtype=np.intp)
    n_changed, n_clip, n_neg = kernel_call(pos, v, gc, P, 0.1, 0, v_new, accel, idx, None, 1, 200.0)
    assert v_new[1] == 20.0 and accel[1] == (20.0 - 10.0) / 0.1
    assert (n_clip, n_neg) == (1, 0)
    assert list(idx[:n_changed]) == [0, 1]


def test_uncommanded_abv_drives_by_idm() -> None:
    """NaN command: the AbV is a vehicle like any other (bit for bit the plain step)."""
    rng = np.random.default_rng(3)
    pos, v, gc = random_platoon(rng, 50, P)
    ref = kernel_step(pos, v, gc, P, 0.1, 0)
    n = len(pos)
    pos_k, gc_k = pos.copy(), gc.copy()
    v_new, accel, idx = np.empty(n), np.empty(n), np.empty(n, dtype=np.intp)
    n_changed, n_clip, n_neg = kernel_call(
        pos_k, v, gc_k, P, 0.1, 0, v_new, accel, idx, None, 17, np.nan
    )
    assert_same_step((pos_k, v_new, gc_k, accel, idx[:n_changed], n_clip, n_neg), ref)


def test_idm_step_accel_is_the_platoons() -> None:
    """The AbV's own IDM+ acceleration from the two-vehicle slice equals the whole platoon's
    step bit for bit, and leaves the platoon untouched."""
    rng = np.random.default_rng(5)
    for n in (1, 2, 60):
        pos, v, gc = random_platoon(rng, n, P)
        ref = reference_step(pos, v, gc, P, 0.1, 0)
        copies = (pos.copy(), v.copy(), gc.copy())
        for i in range(n):
            a = idm_step_accel(pos, v, gc, i, TABLE_LANE, TABLE_GRADE, kernel_driver(P), 0.1)
            assert type(a) is float
            assert_bitwise(np.float64(a), ref[3][i], f"vehicle {i}")
        for x, c in zip((pos, v, gc), copies, strict=True):
            assert_bitwise(x, c)


# --------------------------------------------------------------------------------------------
# Fuel
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [1, 2, 50, 200, 500])
@pytest.mark.parametrize("dt", [0.1, 0.01])
@pytest.mark.parametrize("model", ["idm+", "idm"])
def test_fuel_equals_numpy_vt_micro(model: str, dt: float, n: int) -> None:
    """fuel_ml += vt_micro_rate(v(t), accel) dt 1000, to 1e-12 relative, v_new_out aliasing v.

    The platoons reach the VT-Micro envelope's edges: speeds 0 (idle) and v_des, hard
    braking beyond -5 km/h/s (safety clip, full stops), accelerations of both signs and 0.
    """
    p = _params(model, 4.0)
    rng = np.random.default_rng([n, int(dt * 100), len(model), 99])
    worst = 0.0
    for _ in range(6):
        pos, v, gc = random_platoon(rng, n, p)
        ref = reference_step(pos, v, gc, p, dt, 0)
        want = vt_micro_rate(v, ref[3]) * dt * 1000.0
        v_k = v.copy()
        accel = np.empty(n)
        fuel = np.zeros(n)
        kernel_call(pos.copy(), v_k, gc.copy(), p, dt, 0, v_k, accel, np.empty(n, np.intp), fuel)
        assert_bitwise(accel, ref[3])
        assert_bitwise(v_k, ref[1])
        np.testing.assert_allclose(fuel, want, rtol=1e-12, atol=0.0)
        worst = max(worst, float(np.max(np.abs(fuel - want) / want)))
    assert worst < 1e-14  # in practice a few ulp


def test_fuel_of_stopped_and_braking_vehicles() -> None:
    """A stopped queue burns the idle rate; a vehicle braking at > 5 km/h/s is clipped to it."""
    dt = 0.1
    # leader starting from 0, two stopped at zero gap behind it, a fourth braking hard
    pos = np.array([100.0, 96.0, 92.0, 60.0])
    v = np.array([0.0, 0.0, 0.0, 20.0])
    gc = np.interp(pos, TABLE_LANE, TABLE_GRADE)
    fuel = np.full(4, 7.0)
    accel = np.empty(4)
    kernel_call(pos, v.copy(), gc, P, dt, 0, np.empty(4), accel, np.empty(4, np.intp), fuel)
    assert accel[0] > 0.0 and accel[1] == 0.0 and accel[2] == 0.0
    assert accel[3] < -5.0 / 3.6  # beyond the envelope
    np.testing.assert_allclose(fuel[0], 7.0 + vt_micro_rate(0.0, accel[0]) * 100.0, rtol=1e-14)
    idle_ml = 4.3746231194628516e-4 * dt * 1000.0  # F(0, 0) [L/s] dt [s] 1000 [ml/L]
    np.testing.assert_allclose(fuel[1:3], 7.0 + idle_ml, rtol=1e-15)
    clipped_ml = vt_micro_rate(20.0, -5.0 / 3.6) * dt * 1000.0
    np.testing.assert_allclose(fuel[3], 7.0 + clipped_ml, rtol=1e-14)
