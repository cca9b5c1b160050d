"""The oracle (``jad.prediction = "oracle"``): end times and dispatch from the twin's true
traffic instead of the estimate.

The no-JAD twin drives the same vehicles uncontrolled, so the twin's trajectory of the AbV's
vehicle *is* the true shadow of the paper (the path the AbV would take without JAD), and the
time it reaches p_ep the true end time. The oracle's trigger uses the same rule as the
estimate's: it fires when the next vehicle to enter would, in the twin, reach p_ep at least
``jad.trigger_delay_s`` later than at the desired speed. It separates what estimation costs
from what the control design can reach. For a second AbV of a sequential run the twin is the
traffic without any AbV: the earlier AbVs have changed the jam it meets, which the oracle does
not know (it is an upper bound for the first AbV, a reference for the later ones).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from jadsumo.control.shadow import ShadowResult
from jadsumo.numeric import FloatArray

__all__ = ["TwinOracle", "crossing_time"]


def crossing_time(t_s: FloatArray, pos_m: FloatArray, x_m: float) -> float | None:
    """When a trajectory sampled at ``t_s`` (ascending) with front positions ``pos_m`` first
    reaches chainage ``x_m``, linear between the samples; None if it never does."""
    hit = np.flatnonzero((pos_m[:-1] < x_m) & (pos_m[1:] >= x_m))
    if hit.size == 0:
        return None
    i = int(hit[0])
    return float(t_s[i] + (x_m - pos_m[i]) / (pos_m[i + 1] - pos_m[i]) * (t_s[i + 1] - t_s[i]))


class TwinOracle:
    """The twin's departures, and each vehicle's trajectory and crossing of p_ep."""

    def __init__(self, travel: pd.DataFrame, traj: pd.DataFrame, p_ep_m: float) -> None:
        """``travel``: the twin's ``travel_times`` (``vehicle, depart_s``); ``traj``: its
        ``trajectories`` (``t_s, vehicle, pos_m``)."""
        dep = travel.dropna(subset=["depart_s"]).sort_values("depart_s", kind="stable")
        self.depart_s: FloatArray = dep["depart_s"].to_numpy(dtype=np.float64)
        self.vehicles: list[str] = [str(v) for v in dep["vehicle"]]
        self.p_ep_m = p_ep_m
        self._paths: dict[str, tuple[FloatArray, FloatArray]] = {}
        for vid, tr in traj.sort_values("t_s", kind="stable").groupby("vehicle", sort=False):
            self._paths[str(vid)] = (
                tr["t_s"].to_numpy(dtype=np.float64),
                tr["pos_m"].to_numpy(dtype=np.float64),
            )

    def next_vehicle(self, t_s: float) -> str | None:
        """The first vehicle to enter after ``t_s`` in the twin, or None."""
        i = int(np.searchsorted(self.depart_s, t_s, side="right"))
        return self.vehicles[i] if i < len(self.vehicles) else None

    def crossing_s(self, vehicle: str, x_m: float) -> float | None:
        """When ``vehicle`` reaches chainage ``x_m`` in the twin (linear between samples)."""
        path = self._paths.get(vehicle)
        return None if path is None else crossing_time(*path, x_m)

    def delay_s(self, t_s: float, v_free_mps: float) -> float | None:
        """The twin's delay to p_ep of the next vehicle to enter after ``t_s``: its crossing of
        p_ep minus ``t_s`` minus p_ep at ``v_free_mps``; None if it never reaches p_ep."""
        vid = self.next_vehicle(t_s)
        t_ep = None if vid is None else self.crossing_s(vid, self.p_ep_m)
        return None if t_ep is None else t_ep - t_s - self.p_ep_m / v_free_mps

    def shadow(self, vehicle: str, t_s: float, carry_s: float) -> ShadowResult:
        """The twin's vehicle as the shadow: its position now and ``carry_s`` later, and its
        crossing of p_ep as t_ep (None if it does not reach it, or passed it already)."""
        t, p = self._paths.get(vehicle, (np.array([t_s]), np.array([0.0])))
        pos = np.interp([t_s, t_s + carry_s], t, p)
        t_ep = self.crossing_s(vehicle, self.p_ep_m)
        if t_ep is not None and t_ep <= t_s:
            t_ep = None
        times = np.array([t_s, t_s + carry_s])
        times.flags.writeable = False
        pos.flags.writeable = False
        return ShadowResult(times, pos, t_ep, float(pos[1]), math.nan)
