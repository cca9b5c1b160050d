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


def average_fuel(travel: pd.DataFrame) -> float:
    """AFC [ml/veh]: mean VT-Micro fuel over the vehicles that left the road."""
    done = travel["fuel_ml"][travel["travel_time_s"].notna()].dropna()
    return float(done.mean()) if len(done) else math.nan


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


JAM_SPEED_MPS = 15.0  # a 60-s loop speed below this marks the loop as congested
FREE_OCCUPANCY_PCT = 5.0  # loop periods below this occupancy count as free flow


def true_fundamental_diagram(
    detectors: pd.DataFrame,
    *,
    sag_begin_m: float,
    sag_end_m: float,
    capacity_nor_veh_h: float,
) -> dict[str, float]:
    """The "true" triangular FD of the simulated traffic, as the loops show it.

    * ``v_fr_mps``: mean 60-s loop speed in free flow (occupancy < 5 %) upstream of the sag;
    * ``rho_cr_nor_veh_km``: the normal section's capacity (given: the IDM+ equilibrium maximum
      flow v_des/(s0 + v_des·T + L), which no loop can measure without a bottleneck there) over
      ``v_fr``;
    * ``rho_cr_sag_veh_km``: the queue discharge downstream of the sag (mean flow of the loops
      from the sag end on, over the periods when the last loop upstream of the sag is
      congested, speed < 15 m/s) over ``v_fr``; NaN when the sag never broke down.

    These are what a triangular CTM with common v_fr needs to reproduce the truth's capacities.
    """
    free = detectors[
        (detectors["occupancy_raw_pct"] < FREE_OCCUPANCY_PCT)
        & (detectors["pos_m"] < sag_begin_m)
        & detectors["speed_mps"].notna()
    ]
    v_fr = float(free["speed_mps"].mean()) if not free.empty else math.nan
    upstream = detectors[detectors["pos_m"] < sag_begin_m]["pos_m"].max()
    ref = detectors[detectors["pos_m"] == upstream].set_index("t_s")["speed_mps"]
    jam_t = ref.index[(ref < JAM_SPEED_MPS).to_numpy()]
    down = detectors[(detectors["pos_m"] >= sag_end_m) & detectors["t_s"].isin(jam_t)]
    q_sag = float(down["flow_raw_veh_h"].mean()) if len(jam_t) else math.nan
    return {
        "v_fr_mps": v_fr,
        "rho_cr_nor_veh_km": capacity_nor_veh_h / v_fr / 3.6,
        "rho_cr_sag_veh_km": q_sag / v_fr / 3.6,
        "sag_discharge_veh_h": q_sag,
        "jam_periods": len(jam_t),
    }


def density_rmse(est: pd.DataFrame, congested_above_veh_km: float) -> tuple[float, float]:
    """RMSE [veh/km] of the estimated vs the trajectory-derived cell densities: over all cells
    and analysis times, and over the congested ones only (true density above the threshold)."""
    err = est["density_veh_km"] - est["true_density_veh_km"]
    ok = err.notna()
    overall = float(np.sqrt(np.mean(err[ok] ** 2))) if ok.any() else math.nan
    cong = ok & (est["true_density_veh_km"] > congested_above_veh_km)
    congested = float(np.sqrt(np.mean(err[cong] ** 2))) if cong.any() else math.nan
    return overall, congested
