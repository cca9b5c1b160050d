"""Scores of a run computed from its tables (no plotting, no SUMO)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd


def average_travel_time(travel: pd.DataFrame) -> tuple[float, int]:
    """ATT [s/veh] over the vehicles that left the road, and how many they were.

    Travel time is exit time minus insertion time (SUMO's own definition); a vehicle still on
    the road at the end of the run is not counted.
    """
    done = travel["travel_time_s"].dropna()
    if done.empty:
        return math.nan, 0
    return float(done.mean()), int(done.size)


def insertion_delay(travel: pd.DataFrame, scheduled_s: pd.Series) -> float:
    """Largest delay [s] between a vehicle's scheduled arrival and its insertion into SUMO.

    A large value means the queue reached the entrance and the demand was not served.
    """
    if travel.empty:
        return 0.0
    sched = scheduled_s.reindex(travel["vehicle"]).to_numpy()
    return float(np.nanmax(travel["depart_s"].to_numpy() - sched))


def cell_densities(
    traj: pd.DataFrame,
    times_s: np.ndarray,
    cell_m: float,
    n_cells: int,
    window_s: float,
) -> np.ndarray:
    """Ground-truth cell densities [veh/m] from the trajectories (Edie's definition).

    For each time t in ``times_s`` the density of cell i is the time-mean number of vehicles
    whose front lies in [i·Δx, (i+1)·Δx) over the trajectory samples in (t − window, t],
    divided by Δx. With the window equal to the CTM step this is the density the CTM's cell
    averages stand for. Returns an array of shape (len(times_s), n_cells).
    """
    t = traj["t_s"].to_numpy()
    order = np.argsort(t, kind="stable")
    t = t[order]
    cell = np.floor(traj["pos_m"].to_numpy()[order] / cell_m).astype(np.int64)
    ok = (cell >= 0) & (cell < n_cells)
    t, cell = t[ok], cell[ok]
    sample_times = np.unique(traj["t_s"].to_numpy())
    out = np.zeros((len(times_s), n_cells))
    eps = 1e-9
    for k, tk in enumerate(np.asarray(times_s, dtype=float)):
        lo_s, hi_s = np.searchsorted(sample_times, [tk - window_s + eps, tk + eps])
        if hi_s == lo_s:
            continue  # no sample in the window (e.g. before the first vehicle)
        lo, hi = np.searchsorted(t, [tk - window_s + eps, tk + eps])
        counts = np.bincount(cell[lo:hi], minlength=n_cells)
        out[k] = counts / ((hi_s - lo_s) * cell_m)
    return out
