"""The loops' waypoints of a JAD run (``jad.waypoints = "loops"``), replayed offline: when the
counts said the AbV's uncontrolled self would pass each loop, when the AbV passed it, and when
its twin did.

The controller does not record its waypoints (``predictions.parquet`` holds t_ep); they follow
from what it does record, as its end time does (:mod:`jadsumo.analysis.plan_sources`): the
CTM run ahead from each analysis (:func:`~jadsumo.analysis.plan_sources.predicted_states`)
and the loops' counts (:class:`~jadsumo.analysis.loop_counts.LoopCounts`), through the same
:func:`jadsumo.control.count_end.count_waypoints`. SI units.
"""

from __future__ import annotations

import math

import pandas as pd

from jadsumo.analysis.loop_counts import LoopCounts
from jadsumo.analysis.outcome import vehicle_crossing
from jadsumo.analysis.plan_sources import RunRecords, predicted_states
from jadsumo.control.count_end import count_waypoints

__all__ = ["replay_waypoints", "waypoint_arrivals"]


def replay_waypoints(rec: RunRecords, abv: int = 1) -> pd.DataFrame:
    """``abv, t_s, x_m, due_s``: the waypoints of AbV ``abv`` at each of its predictions."""
    c = LoopCounts.of(rec.scenario, rec.grid, rec.detectors, rec.dispatches_s, abv)
    pred = rec.predictions[rec.predictions["abv"] == abv].sort_values("t_s")
    rows: list[tuple[int, float, float, float]] = []
    for t_s in pred["t_s"].to_numpy(dtype=float):
        states, theta = predicted_states(rec, t_s)
        k = c.period(t_s)
        ways = count_waypoints(
            states, theta, rec.grid, t_s, p_ep_m=rec.scenario.jad.p_ep_m,
            boundaries=c.layout.boundary_index, cumulative_veh=c.cumulative_veh[k],
            rank_veh=c.rank_veh,
        )  # fmt: skip
        rows.extend((abv, t_s, x, due) for x, due in ways)
    return pd.DataFrame(rows, columns=["abv", "t_s", "x_m", "due_s"])


def waypoint_arrivals(rec: RunRecords, abv: int = 1) -> pd.DataFrame:
    """``x_m, t_s, due_s, arrival_s, true_s, early_s``, one row per loop AbV ``abv`` reached
    with a waypoint for it: the last prediction's before it got there (``t_s``, its
    ``due_s``), when it passed (``arrival_s``), when the twin's uncontrolled AbV did
    (``true_s``; NaN if it never did), and ``early_s = due_s − arrival_s`` (> 0: the AbV
    passed the loop before the waypoint let it)."""
    ways = replay_waypoints(rec, abv)
    track = rec.abv[rec.abv["abv"] == abv]
    vehicles = track["vehicle"].dropna()
    out: list[tuple[float, float, float, float, float]] = []
    if len(vehicles):
        vehicle = str(vehicles.iloc[0])
        for x in sorted(set(ways["x_m"].to_numpy(dtype=float))):
            arrival = vehicle_crossing(track, vehicle, x)
            if arrival is None:
                continue
            at = ways[(ways["x_m"] == x) & (ways["t_s"] <= arrival)]
            if at.empty:
                continue
            t_s, due = at[["t_s", "due_s"]].to_numpy(dtype=float)[-1]
            true = vehicle_crossing(rec.twin_trajectories, vehicle, x)
            out.append((x, float(t_s), float(due), arrival, math.nan if true is None else true))
    df = pd.DataFrame(out, columns=["x_m", "t_s", "due_s", "arrival_s", "true_s"])
    df["early_s"] = df["due_s"] - df["arrival_s"]
    return df
