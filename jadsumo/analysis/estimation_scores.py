"""The estimator scored against the truth: true cell densities and speeds
from the trajectories (Edie), the fundamental diagram the loops show, density RMSE, and how
often the truth lies within the estimator's own ±2 sd.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from jadsumo.control.forecast import JAM_SPEED_MPS
from jadsumo.estimation.periodic import PeriodicEstimation
from jadsumo.numeric import FloatArray
from jadsumo.truth.profile import main_sag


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


# A cell counts as congested for the density RMSE when its true space-mean speed over the CTM
# step before the analysis is below this: the 60-s loop speed that marks a jam in
# :func:`true_fundamental_diagram` (15 m/s; free flow here is 24-27 m/s, the sag queue 0-12 m/s).
CONGESTED_BELOW_MPS = JAM_SPEED_MPS


def estimation_products(
    est: PeriodicEstimation, traj: pd.DataFrame, detectors: pd.DataFrame
) -> tuple[pd.DataFrame, pd.DataFrame, dict[str, object]]:
    """``estimates.parquet`` and ``parameters.parquet`` tables and the estimation metrics.

    The truth for scoring: cell densities and space-mean speeds from the trajectories over the
    CTM step before each analysis time (:func:`cell_densities`, :func:`cell_speeds`), and the
    FD the loops show (:func:`true_fundamental_diagram`). The congested RMSE is over the cells
    whose true speed is below :data:`CONGESTED_BELOW_MPS` (:func:`congested_density_rmse`).
    """
    s = est.scenario
    d = s.driver
    args = (traj, est.times_s, est.grid.cell_m, est.grid.n_cells)
    true_rho = cell_densities(*args, window_s=s.ctm.step_s)
    true_v = cell_speeds(*args, window_s=s.ctm.step_s)
    estimates = est.estimates_table(true_rho, true_v)
    params = est.parameters_table()
    cap_nor = 3600.0 * d.v_des_mps / (d.s0_m + d.v_des_mps * d.T_s + d.length_m)
    sag_begin_m, sag_end_m = main_sag(s.road)
    fd = true_fundamental_diagram(
        detectors,
        sag_begin_m=sag_begin_m,
        sag_end_m=sag_end_m,
        capacity_nor_veh_h=cap_nor,
    )
    rmse, _ = density_rmse(estimates, congested_above_veh_km=np.inf)
    rmse_cong, n_cong = congested_density_rmse(estimates, CONGESTED_BELOW_MPS)
    within, within_cong = density_coverage(estimates, CONGESTED_BELOW_MPS)
    final = params.iloc[-1] if len(params) else None

    def last(col: str) -> float | None:
        return None if final is None else _finite(float(final[col]))

    metrics: dict[str, object] = {
        "estimation_method": est.method,
        "density_rmse_veh_km": _finite(rmse),
        "density_rmse_congested_veh_km": _finite(rmse_cong),
        "congested_below_mps": CONGESTED_BELOW_MPS,
        "congested_cell_analyses": n_cong,
        "density_within_2sd": _finite(within),
        "innovation_nis": _mean_nis(est),
        "density_within_2sd_congested": _finite(within_cong),
        "v_fr_final_mps": last("v_fr_mps"),
        "rho_cr_nor_final_veh_km": last("rho_cr_nor_veh_km"),
        "rho_cr_sag_final_veh_km": last("rho_cr_sag_veh_km"),
        "fd_true": {k: _finite(float(v)) for k, v in fd.items()},
        "covariance_min_eigenvalue": _finite(est.min_eig),
        "covariance_max_asymmetry": est.max_asym,
    }
    return estimates, params, metrics


def cell_speeds(
    traj: pd.DataFrame,
    times_s: FloatArray,
    cell_m: float,
    n_cells: int,
    window_s: float,
) -> FloatArray:
    """Ground-truth space-mean speed [m/s] of each cell from the trajectories (Edie).

    For each time t in ``times_s``: the total distance over the total time the vehicles whose
    front lies in [i·Δx, (i+1)·Δx) spent there during (t − window, t]; with trajectory samples
    every Δ that is Σ v_k·Δ / (n·Δ), the mean of the sampled speeds. NaN for a cell without
    a vehicle sample in the window. Shape (len(times_s), n_cells).
    """
    t = traj["t_s"].to_numpy()
    order = np.argsort(t, kind="stable")
    t = t[order]
    cell = np.floor(traj["pos_m"].to_numpy()[order] / cell_m).astype(np.int64)
    v = traj["speed_mps"].to_numpy()[order]
    ok = (cell >= 0) & (cell < n_cells)
    t, cell, v = t[ok], cell[ok], v[ok]
    out = np.full((len(times_s), n_cells), np.nan)
    eps = 1e-9
    for k, tk in enumerate(np.asarray(times_s, dtype=float)):
        lo, hi = np.searchsorted(t, [tk - window_s + eps, tk + eps])
        counts = np.bincount(cell[lo:hi], minlength=n_cells)
        dist = np.bincount(cell[lo:hi], weights=v[lo:hi], minlength=n_cells)
        seen = counts > 0
        out[k, seen] = dist[seen] / counts[seen]
    return out


def congested_density_rmse(est: pd.DataFrame, below_mps: float) -> tuple[float, int]:
    """Density RMSE [veh/km] over the congested cells and analyses, and how many they were.

    Congested = the cell's true space-mean speed (``true_speed_mps``, over the CTM step before
    the analysis) is below ``below_mps``; a cell without vehicles is not congested. Labelling
    by density instead (true density above ρ_cr) picks up mostly free-flow cells: a 100-m cell
    averaged over 3 s holds a handful of vehicles, so at 18-20 veh/km it reads 30-40 veh/km
    whenever one vehicle more is in it.
    """
    err = est["density_veh_km"] - est["true_density_veh_km"]
    cong = err.notna() & (est["true_speed_mps"] < below_mps)
    n = int(cong.sum())
    return (float(np.sqrt(np.mean(err[cong] ** 2))) if n else float("nan")), n


COVERAGE_SDS = 2.0
"""The band of :func:`density_coverage`: ±2 sd, which holds 95.4 % of a Gaussian error."""


def density_coverage(est: pd.DataFrame, below_mps: float) -> tuple[float, float]:
    """How often the true density lies within ±:data:`COVERAGE_SDS` of the estimator's own sd
    [fraction]: over all cell analyses with an sd, and over the congested ones (true speed
    below ``below_mps``, as :func:`congested_density_rmse`). A filter whose covariance holds
    its errors gives about 0.954 (a consistency check, in the spirit of the NEES); well below
    it, the sd is overconfident. NaN without an sd (the open loop)."""
    err = (est["density_veh_km"] - est["true_density_veh_km"]).abs()
    sd = est["density_sd_veh_km"]
    ok = err.notna() & sd.notna() & (sd > 0.0)
    inside = (err <= COVERAGE_SDS * sd).to_numpy()
    cong = ok & (est["true_speed_mps"] < below_mps)
    shares = [float(np.mean(inside[m.to_numpy()])) if m.any() else math.nan for m in (ok, cong)]
    return shares[0], shares[1]


def _mean_nis(est: PeriodicEstimation) -> float | None:
    """The mean normalised innovation squared per measurement over the run's analyses, if the
    estimator keeps it (the EKF: ``nis_per_measurement``); 1 for a filter whose predicted
    innovation covariance holds its innovations, above 1 an overconfident one. Unlike
    :func:`density_coverage` it needs no truth: it can be read on real loop data."""
    nis = getattr(est.estimator, "nis_per_measurement", None)
    return _finite(float(np.mean(nis))) if nis else None


def _finite(x: float) -> float | None:
    """JSON has no NaN: absent values are null."""
    return None if not np.isfinite(x) else x
