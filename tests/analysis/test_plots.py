"""The time-space diagram's segments: joined where the colour cannot tell them apart, never
across vehicles, and still on the tracks."""

from __future__ import annotations

import numpy as np
from matplotlib.colors import Normalize

from jadsumo.analysis.plots import speed_segments

NORM = Normalize(0.0, 25.6)  # 256 bands of 0.1 m/s


def _track(t: np.ndarray, v: np.ndarray, x0: float = 0.0) -> np.ndarray:
    """Positions of a track sampled at ``t`` with speeds ``v`` (trapezoidal)."""
    dx = np.diff(t) * (v[:-1] + v[1:]) / 2
    return x0 + np.r_[0.0, np.cumsum(dx)]


def test_constant_speed_is_one_segment_per_max_samples() -> None:
    t = np.arange(0.0, 151.0)  # 151 samples, 150 segments
    v = np.full(t.size, 20.0)
    x = _track(t, v)
    segs, speeds = speed_segments(t, x, v, np.zeros(t.size, dtype=int), NORM, max_samples=60)
    assert segs.shape == (3, 2, 2)  # 60 + 60 + 30 segments
    np.testing.assert_array_equal(segs[:, 0, 0], [0.0, 60.0, 120.0])
    np.testing.assert_array_equal(segs[:, 1, 0], [60.0, 120.0, 150.0])
    np.testing.assert_allclose(segs[:, :, 1], segs[:, :, 0] * 20.0)  # on the track
    np.testing.assert_allclose(speeds, 20.0)


def test_never_joins_two_vehicles() -> None:
    t = np.r_[np.arange(10.0), np.arange(10.0)]
    v = np.full(20, 20.0)
    x = np.r_[_track(t[:10], v[:10]), _track(t[10:], v[10:], x0=500.0)]
    veh = np.repeat(["a", "b"], 10)
    segs, _ = speed_segments(t, x, v, veh, NORM)
    assert len(segs) == 2
    np.testing.assert_allclose(segs[0], [[0.0, 0.0], [9.0, 180.0]])
    np.testing.assert_allclose(segs[1], [[0.0, 500.0], [9.0, 680.0]])


def test_a_colour_change_starts_a_segment_and_the_speed_is_the_runs_mean() -> None:
    t = np.arange(0.0, 7.0)
    v = np.array([20.0, 20.02, 20.04, 20.06, 5.0, 5.0, 5.0])  # the first three in one band
    x = _track(t, v)
    segs, speeds = speed_segments(t, x, v, np.zeros(7, dtype=int), NORM)
    mids = (v[:-1] + v[1:]) / 2
    bands = np.floor(mids / 0.1)
    assert len(segs) == len(np.flatnonzero(np.diff(bands))) + 1
    # the first run joins samples 0..3 (three segments of one band), its speed their mean
    np.testing.assert_allclose(segs[0], [[0.0, x[0]], [3.0, x[3]]])
    np.testing.assert_allclose(speeds[0], mids[:3].mean())
    # the tracks are covered: each segment starts where the last one ended
    np.testing.assert_array_equal(segs[1:, 0], segs[:-1, 1])
    np.testing.assert_array_equal(segs[-1, 1], [6.0, x[6]])


def test_joined_segments_stay_within_the_bands_bound() -> None:
    """A slowly varying speed: every sample lies within band x duration of its segment."""
    rng = np.random.default_rng(7)
    t = np.arange(0.0, 600.0)
    v = np.clip(20.0 + np.cumsum(rng.normal(0.0, 0.02, t.size)), 0.0, 25.6)
    x = _track(t, v)
    segs, _ = speed_segments(t, x, v, np.zeros(t.size, dtype=int), NORM, max_samples=60)
    assert len(segs) < t.size / 3  # joined
    for (t0, x0), (t1, x1) in segs:
        inside = (t >= t0) & (t <= t1)
        chord = x0 + (x1 - x0) * (t[inside] - t0) / (t1 - t0)
        assert np.abs(x[inside] - chord).max() <= 0.1 * (t1 - t0) + 1e-9
