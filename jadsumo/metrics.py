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
