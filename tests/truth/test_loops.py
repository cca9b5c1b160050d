"""Loop measurement from the mirrored positions: closed forms and a brute-force reference; the
measurement model (noise, faults) between the loops and the estimator."""

from __future__ import annotations

import numpy as np
import pytest

from jadsumo.scenario.schema import Detectors
from jadsumo.truth.loops import LoopMeasurement, LoopMeter, accumulate_loops, period_readings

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


# --------------------------------------------------------------------------------------------
# The measurement model: noise and faults
# --------------------------------------------------------------------------------------------

NOMINAL = (0.0, 500.0, 1000.0)
COUNTS = np.array([20.0, 25.0, 30.0])
OCC = np.array([5.0, 99.5, 0.2])
SPEED = np.array([25.0, 1.0, np.nan])


def test_measurement_without_noise_or_fault_is_the_truth() -> None:
    m = LoopMeasurement(Detectors(), NOMINAL, seed=1)
    r = m.measure(60.0, COUNTS, OCC, SPEED)
    np.testing.assert_array_equal(r.flow_raw_veh_h, COUNTS * 3600.0 / 60.0)  # 1200, 1500, 1800
    np.testing.assert_array_equal(r.flow_veh_h, r.flow_raw_veh_h)
    np.testing.assert_array_equal(r.occupancy_pct, OCC)
    np.testing.assert_array_equal(r.occupancy_raw_pct, OCC)
    np.testing.assert_array_equal(r.speed_mps, SPEED)
    assert list(r.fault) == ["ok"] * 3
    # fresh arrays: the true readings are not the ones handed out
    assert r.occupancy_pct is not OCC and r.occupancy_raw_pct is not OCC


def test_noise_is_the_seeded_detector_stream() -> None:
    """Flow noise first, then occupancy noise, from default_rng([seed, 1]), clipped to >= 0 and
    to [0, 100]; two models of the same seed agree, each period draws anew."""
    det = Detectors(flow_noise_sd_veh_h=600.0, occupancy_noise_sd_pct=5.0)
    a, b = LoopMeasurement(det, NOMINAL, seed=7), LoopMeasurement(det, NOMINAL, seed=7)
    rng = np.random.default_rng([7, 1])
    for t in (60.0, 120.0):
        r = a.measure(t, COUNTS, OCC, SPEED)
        flow = COUNTS * 3600.0 / 60.0
        want_f = np.maximum(0.0, flow + rng.normal(0.0, 600.0, 3))
        want_o = np.clip(OCC + rng.normal(0.0, 5.0, 3), 0.0, 100.0)
        np.testing.assert_array_equal(r.flow_veh_h, want_f)
        np.testing.assert_array_equal(r.occupancy_pct, want_o)
        np.testing.assert_array_equal(r.flow_raw_veh_h, flow)  # the truth stays
        np.testing.assert_array_equal(r.occupancy_raw_pct, OCC)
        np.testing.assert_array_equal(r.speed_mps, SPEED)  # speed is not noised
        rb = b.measure(t, COUNTS, OCC, SPEED)
        np.testing.assert_array_equal(rb.flow_veh_h, r.flow_veh_h)
    assert not np.array_equal(r.flow_veh_h, flow)
    # only the flow noise: the occupancy draws are not taken from the stream
    only_flow = LoopMeasurement(Detectors(flow_noise_sd_veh_h=600.0), NOMINAL, seed=7)
    rng = np.random.default_rng([7, 1])
    for t in (60.0, 120.0):
        r = only_flow.measure(t, COUNTS, OCC, SPEED)
        want_f = np.maximum(0.0, COUNTS * 60.0 + rng.normal(0.0, 600.0, 3))
        np.testing.assert_array_equal(r.flow_veh_h, want_f)
        np.testing.assert_array_equal(r.occupancy_pct, OCC)


@pytest.mark.parametrize("kind", ["dropout", "nan"])
def test_dropout_and_nan_faults(kind: str) -> None:
    det = Detectors(fault=kind, fault_loops_m=(500.0,), fault_from_s=60.0, fault_until_s=180.0)
    m = LoopMeasurement(det, NOMINAL, seed=1)
    for t, in_fault in ((60.0, False), (120.0, True), (180.0, True), (240.0, False)):
        r = m.measure(t, COUNTS, OCC, SPEED)
        assert list(r.fault) == (["ok", kind, "ok"] if in_fault else ["ok"] * 3)
        for fed in (r.flow_veh_h, r.occupancy_pct, r.speed_mps):
            assert np.isnan(fed[1]) == in_fault
        assert r.flow_veh_h[0] == 1200.0 and r.occupancy_pct[2] == 0.2
        np.testing.assert_array_equal(r.flow_raw_veh_h, COUNTS * 60.0)  # the truth stays
        np.testing.assert_array_equal(r.occupancy_raw_pct, OCC)


def test_stuck_fault_repeats_the_last_reported_values() -> None:
    det = Detectors(fault="stuck", fault_loops_m=(0.0, 1000.0), fault_from_s=0.0,
                    fault_until_s=180.0)  # fmt: skip
    m = LoopMeasurement(det, NOMINAL, seed=1)
    # the first period has nothing to repeat: its values go through, marked stuck
    r1 = m.measure(60.0, COUNTS, OCC, SPEED)
    assert list(r1.fault) == ["stuck", "ok", "stuck"]
    np.testing.assert_array_equal(r1.flow_veh_h, COUNTS * 60.0)
    later = (COUNTS + 5.0, OCC / 2.0, SPEED + 1.0)
    for t in (120.0, 180.0):
        r = m.measure(t, *later)
        np.testing.assert_array_equal(r.flow_veh_h, [1200.0, 1800.0, 1800.0])
        np.testing.assert_array_equal(r.occupancy_pct, [5.0, 49.75, 0.2])
        np.testing.assert_array_equal(r.speed_mps, [25.0, 2.0, np.nan])
        np.testing.assert_array_equal(r.flow_raw_veh_h, later[0] * 60.0)
    r = m.measure(240.0, *later)  # the fault is over
    assert list(r.fault) == ["ok"] * 3
    np.testing.assert_array_equal(r.flow_veh_h, later[0] * 60.0)
