"""Loop measurement from the mirrored positions: closed forms and a brute-force reference."""

from __future__ import annotations

import numpy as np
import pytest

from jadsumo.truth.loops import LoopMeter, accumulate_loops, period_readings

L = 4.0
DT = 0.1
PERIOD = 60.0


def _drive(meter: LoopMeter, p0: float, speeds: np.ndarray) -> float:
    """One vehicle, Euler steps at the given speeds from front position p0; returns the end."""
    p = p0
    for v in speeds:
        p = p + v * DT
        meter.step(np.array([p]), np.array([v]), DT)
    return p


def test_single_vehicle_at_constant_speed_closed_form() -> None:
    """A vehicle crossing at constant v occupies the loop for (L + 0)/v (detector length 0):
    occupancy = L/v/ΔT, one count, speed v. Entry and exit fall inside steps."""
    x, v = 503.37, 13.7
    meter = LoopMeter(np.array([x]), L)
    _drive(meter, 480.011, np.full(round(PERIOD / DT), v))
    n, occ, spd = meter.read(PERIOD)
    assert n[0] == 1.0
    assert occ[0] == pytest.approx(100.0 * (L / v) / PERIOD, rel=1e-9)
    assert spd[0] == pytest.approx(v, rel=1e-9)
    # and the sums are reset for the next period
    n, occ, spd = meter.read(PERIOD)
    assert n[0] == 0.0 and occ[0] == 0.0 and np.isnan(spd[0])


def test_vehicle_standing_on_the_loop_reads_100_percent() -> None:
    """A vehicle standing with its body over the loop for a whole period: 100 %, no count,
    speed 0 (SUMO's E1 interval would read 0 % and no speed: the vehicle never leaves)."""
    meter = LoopMeter(np.array([1000.0]), L)
    _drive(meter, 1002.5, np.zeros(round(PERIOD / DT)))
    n, occ, spd = meter.read(PERIOD)
    assert (n[0], occ[0], spd[0]) == (0.0, 100.0, 0.0)


def test_standing_queue_bumper_to_bumper_is_covered_once() -> None:
    """Two vehicles standing with zero gap, their bumpers meeting at the loop: covered 100 %,
    not 200 % (a body covers x when its front is in [x, x + L))."""
    x = 1000.0
    meter = LoopMeter(np.array([x]), L)
    pos = np.array([x + L, x])  # leader's back and follower's front both at x
    for _ in range(round(PERIOD / DT)):
        meter.step(pos, np.zeros(2), DT)
    assert meter.read(PERIOD)[1][0] == 100.0


def test_stopping_on_the_loop_and_the_period_boundary() -> None:
    """Entry at 2.05 s into the period at 20 m/s, then standing: the loop is covered from the
    entry to the end of this period and the whole next one; the count is in the first."""
    x = 200.0
    meter = LoopMeter(np.array([x]), L)
    n_steps = round(PERIOD / DT)
    speeds = np.zeros(n_steps)
    speeds[:21] = 20.0  # front from 159 m to 201 m: crosses 200 m after 2.05 s
    _drive(meter, x - 41.0, speeds)
    n, occ, spd = meter.read(PERIOD)
    assert n[0] == 1.0
    assert occ[0] == pytest.approx(100.0 * (PERIOD - 2.05) / PERIOD, rel=1e-9)
    assert spd[0] == pytest.approx(1.0 / (PERIOD - 2.05), rel=1e-9)  # 1 m in 57.95 s
    _drive(meter, x + 1.0, np.zeros(n_steps))
    n, occ, spd = meter.read(PERIOD)
    assert (n[0], occ[0], spd[0]) == (0.0, 100.0, 0.0)


def _brute_force(
    pos_steps: list[np.ndarray], v_steps: list[np.ndarray], loops: np.ndarray, sub: int
) -> tuple[np.ndarray, np.ndarray]:
    """Counts and covered time from ``sub`` sub-samples per step (midpoint rule)."""
    occ = np.zeros(loops.size)
    count = np.zeros(loops.size)
    tau = (np.arange(sub) + 0.5) / sub * DT
    for p1, v in zip(pos_steps, v_steps, strict=True):
        p0 = p1 - v * DT
        front = p0[:, None] + v[:, None] * tau[None, :]  # (vehicles, sub)
        on = (front[:, :, None] >= loops) & (front[:, :, None] < loops + L)
        occ += on.sum(axis=(0, 1)) * (DT / sub)
        count += ((p0[:, None] < loops) & (p1[:, None] >= loops)).sum(axis=0)
    return count, occ


def test_random_platoon_matches_a_brute_force_reference() -> None:
    """Stop-and-go platoon of 30 vehicles (seeded), gaps >= 0, over 3 loops: the kernel's
    exact sub-step geometry agrees with 2000 sub-samples per step to the sampling error."""
    rng = np.random.default_rng(7)
    loops = np.array([100.0, 180.0, 260.0])
    n = 30
    pos = 300.0 - np.cumsum(rng.uniform(L + 0.5, L + 15.0, n))
    v = rng.uniform(0.0, 15.0, n)
    pos_steps, v_steps = [], []
    acc = np.zeros((3, loops.size))
    for _ in range(400):
        target = np.clip(v + rng.normal(0.0, 1.0, n), 0.0, 20.0)
        target[rng.random(n) < 0.2] = 0.0  # some stand still
        gap = np.concatenate(([np.inf], pos[:-1] - L - pos[1:]))
        v = np.minimum(target, gap / DT)  # the safety clip keeps gaps >= 0
        pos = pos + v * DT
        pos_steps.append(pos.copy())
        v_steps.append(v.copy())
        accumulate_loops(pos, v, DT, loops, L, acc)
    assert np.all(np.diff(-pos) >= L - 1e-9)
    count, occ_s = _brute_force(pos_steps, v_steps, loops, 2000)
    np.testing.assert_array_equal(acc[0], count)
    assert count.sum() >= 8
    # the midpoint rule errs by < DT/2000 at each entry and exit: 2 per crossing at most
    assert np.all(np.abs(acc[1] - occ_s) <= (2 * count + 2) * DT / 2000)
    n_read, occ_pct, spd = period_readings(acc, 400 * DT)
    np.testing.assert_array_equal(n_read, count)
    assert np.all(occ_pct > 10.0) and np.all((spd >= 0) & (spd < 20.0))
