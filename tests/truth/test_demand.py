"""Arrival processes from the piecewise-linear demand."""

from __future__ import annotations

import numpy as np
from scipy.integrate import quad

from jadsumo.scenario.loading import load_scenario
from jadsumo.sim.network import demand_arrivals
from jadsumo.truth.demand import arrival_times, cumulative_demand

KNOTS = np.array([0.0, 600.0, 1200.0, 3000.0, 3600.0, 7200.0])
FLOW_H = np.array([1200.0, 1200.0, 2000.0, 2000.0, 1100.0, 1100.0])


def test_cumulative_demand_is_the_exact_integral() -> None:
    q = FLOW_H / 3600
    for t in (0.0, 300.0, 900.0, 1200.0, 2000.0, 3333.3, 7200.0):
        exact, _ = quad(
            lambda x: np.interp(x, KNOTS, q), 0.0, t, points=KNOTS[KNOTS < t], limit=200
        )
        lam = cumulative_demand(np.array([t]), KNOTS, q, 7200.0)[0]
        assert abs(lam - exact) < 1e-9
    # by hand: 600 s at 1200 veh/h = 200 veh; the ramp to 2000 adds 600*(1200+2000)/2/3600
    lam_1200 = cumulative_demand(np.array([1200.0]), KNOTS, q, 7200.0)[0]
    assert abs(lam_1200 - (200.0 + 600 * 1600 / 3600)) < 1e-12


def test_uniform_arrivals_are_evenly_spaced() -> None:
    t = arrival_times([0.0], [1800.0], 100.0, "uniform", np.random.default_rng(0))
    assert len(t) == 50  # 1800 veh/h for 100 s
    np.testing.assert_allclose(np.diff(t), 2.0, atol=1e-9)
    assert abs(t[0] - 1.0) < 1e-9  # Λ⁻¹(0.5)


def test_poisson_arrivals_count_and_gaps() -> None:
    rng = np.random.default_rng(123)
    t = arrival_times([0.0], [1800.0], 36000.0, "poisson", rng)
    # expected 18000; the seeded draw is within 3 sd (sd = sqrt(18000) = 134)
    assert abs(len(t) - 18000) < 3 * np.sqrt(18000)
    gaps = np.diff(t)
    assert np.all(gaps >= 0)
    # exponential gaps: mean 2 s, coefficient of variation 1
    assert abs(gaps.mean() - 2.0) < 0.05
    assert abs(gaps.std() / gaps.mean() - 1.0) < 0.03


def test_arrivals_are_seeded_and_follow_the_profile() -> None:
    s = load_scenario("default", ["demand.arrivals='poisson'"])
    a, b = demand_arrivals(s), demand_arrivals(s)
    np.testing.assert_array_equal(a, b)
    c = demand_arrivals(s.replace({"seed": s.seed + 1}))
    assert len(c) != len(a) or not np.array_equal(a, c)
    # arrivals in the plateau come at about 2000 veh/h
    s2 = load_scenario(
        "default", ["demand.time_s=[0.0, 600.0]", "demand.flow_veh_h=[1200.0, 1200.0]"]
    )
    n = np.histogram(demand_arrivals(s2), bins=[0, 3600, 7200])[0]
    assert all(abs(k - 1200) < 3 * np.sqrt(1200) for k in n)
