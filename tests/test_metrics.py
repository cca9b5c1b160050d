"""Scores computed from run tables."""

from __future__ import annotations

import numpy as np
import pandas as pd

from jadsumo.metrics import average_travel_time, cell_densities


def test_average_travel_time_counts_only_finished_vehicles() -> None:
    travel = pd.DataFrame(
        {
            "vehicle": ["a", "b", "c"],
            "depart_s": [0.0, 10.0, 20.0],
            "arrive_s": [370.0, 390.0, np.nan],
        }
    )
    travel["travel_time_s"] = travel.arrive_s - travel.depart_s
    att, n = average_travel_time(travel)
    assert n == 2 and att == (370.0 + 380.0) / 2


def test_cell_densities_of_a_uniform_platoon() -> None:
    """Vehicles every 40 m moving at 20 m/s: 25 veh/km in every cell, at every time."""
    rows = []
    for t in np.arange(0.0, 31.0, 1.0):
        pos = np.arange(0.0, 2000.0, 40.0) + 20.0 * t + 0.5
        pos = pos[pos < 2000.0]
        rows += [(t, f"v{i}", p) for i, p in enumerate(pos)]
    traj = pd.DataFrame(rows, columns=["t_s", "vehicle", "pos_m"])
    # a 100 m cell holds 2 or 3 vehicles by phase; over a 2 s window (one 40 m spacing at
    # 20 m/s, two samples) the time mean is exactly 100/40 = 2.5 veh
    dens = cell_densities(traj, np.array([4.0, 30.0]), 100.0, 20, 2.0)
    assert dens.shape == (2, 20)
    np.testing.assert_allclose(dens[1, 7:], 0.025, atol=1e-12)  # 30 s: tail at 600.5 m
    np.testing.assert_allclose(dens[0, 1:], 0.025, atol=1e-12)
    assert dens[1, :5].sum() == 0.0  # the first 500 m are empty by then
