"""Scores of a run computed from its tables (no plotting, no SUMO)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike

from jadsumo.control.abv_plan import ABV_ID
from jadsumo.scenario.schema import Scenario
from jadsumo.units import VEH_S_PER_VEH_H

# --------------------------------------------------------------------------------------------
# Travel metrics over a stated vehicle set
#
# THE VEHICLE SET of ATT, AFC, TTS and delay (defined here, used by every run and by the
# comparison of a JAD run with its no-JAD twin): the vehicles
#
#   * inserted into the road (SUMO's depart) at a time in the window [t0, t1), and
#   * that left the road (reached the exit) before the run ended,
#
# in every run compared (a JAD run and its twin have the same arrivals and vehicle ids; the
# AbV counts like any other vehicle). The window is ``[output] att_window_s = [t0, t1]`` if
# given; otherwise it is automatic: t0 = 0 and t1 = the earliest insertion time of a vehicle
# still on the road at the end of any of the runs (the run's duration if every vehicle left),
# i.e. from the first departure to the last one that still had time to leave. Every vehicle
# inserted in the automatic window left the road, so none is dropped for being slow (no
# survivor bias); on one lane (first in, first out) the set is simply every vehicle that left
# the road in every run compared. Travel time = exit time − insertion time (SUMO's own
# definition; time queued at the entrance before insertion is not in it, see
# ``max_insertion_delay_s``).
# --------------------------------------------------------------------------------------------

STOP_BELOW_MPS = 0.1  # a stop: the speed falls below this (SUMO's halting speed) ...
MOVING_ABOVE_MPS = 1.0  # ... after having been above this since insertion or the last stop


def auto_att_window(travels: Sequence[pd.DataFrame], end_s: float) -> tuple[float, float]:
    """The automatic window [0, t1) of the vehicle set (see the definition above).

    Args:
        travels: ``travel_times`` tables of the runs compared (``vehicle, depart_s,
            arrive_s``; NaN ``arrive_s`` = still on the road at the end).
        end_s: The runs' duration [s]: t1 when every inserted vehicle left the road.

    Returns:
        ``(0.0, t1)`` [s].
    """
    t1 = end_s
    for tr in travels:
        unfinished = tr["depart_s"][tr["arrive_s"].isna()]
        if len(unfinished):
            t1 = min(t1, float(unfinished.min()))
    return 0.0, t1


def att_window(
    configured: Sequence[float], travels: Sequence[pd.DataFrame], end_s: float
) -> tuple[float, float]:
    """The window [s] of the vehicle set: ``configured`` (``[output] att_window_s``) if it
    holds two values, else :func:`auto_att_window`."""
    if len(configured) == 2:
        return float(configured[0]), float(configured[1])
    return auto_att_window(travels, end_s)


def att_set(travels: Sequence[pd.DataFrame], window: tuple[float, float]) -> tuple[pd.Index, int]:
    """The vehicle set of the travel metrics (see the definition above).

    Args:
        travels: ``travel_times`` tables of the runs compared.
        window: ``(t0, t1)`` [s]; insertion times in [t0, t1) belong to it.

    Returns:
        The ids of the vehicles inserted in the window and that left the road, in every run
        (in the order of the first table), and how many vehicles were inserted in the window
        in some run but are not in the set (0 in the automatic window unless insertion times
        differ between the runs).
    """
    t0, t1 = window
    inside: list[set[str]] = []
    done: list[set[str]] = []
    for tr in travels:
        dep = tr["depart_s"]
        in_w = tr["vehicle"][(dep >= t0) & (dep < t1)]
        inside.append(set(in_w))
        done.append(set(in_w[tr["arrive_s"][in_w.index].notna()]))
    common = set.intersection(*done) if done else set()
    first = travels[0]["vehicle"] if travels else pd.Series(dtype=str)
    ids = pd.Index([v for v in first if v in common], dtype=object, name="vehicle")
    excluded = len(set.union(*inside) - common) if inside else 0
    return ids, excluded


def travel_scores(
    travel: pd.DataFrame, vehicles: pd.Index, free_flow_s: float
) -> dict[str, float | int]:
    """ATT, AFC, TTS and delay of one run over a vehicle set.

    Args:
        travel: The run's ``travel_times`` table (``vehicle, travel_time_s, fuel_ml``).
        vehicles: The set (:func:`att_set`); all of them must have left the road.
        free_flow_s: Free-flow travel time [s] of the road (road length / v_des).

    Returns:
        ``att_s`` (mean travel time [s/veh]), ``afc_ml`` (mean VT-Micro fuel [ml/veh]),
        ``tts_s`` (total time spent, Σ travel time [veh·s]), ``delay_s`` (total delay,
        Σ (travel time − ``free_flow_s``) [veh·s]) and ``n``; NaN means and 0 totals for an
        empty set.
    """
    t = travel.set_index("vehicle").loc[vehicles]
    tt = t["travel_time_s"].to_numpy(dtype=float)
    if np.isnan(tt).any():
        raise ValueError("every vehicle of the set must have left the road")
    n = len(tt)
    tts = float(tt.sum())
    return {
        "att_s": tts / n if n else math.nan,
        "afc_ml": float(t["fuel_ml"].mean()) if n else math.nan,
        "tts_s": tts,
        "delay_s": tts - n * free_flow_s,
        "n": n,
    }


def positions_at(traj: pd.DataFrame, vehicles: Sequence[str], t_s: float) -> pd.Series:
    """Chainage [m] of ``vehicles`` at time ``t_s`` from their last trajectory sample at or
    before it, carried forward at the sampled speed (exact when a sample falls on ``t_s``);
    vehicles without a sample are left out."""
    tr = traj[traj["vehicle"].isin(list(vehicles)) & (traj["t_s"] <= t_s)]
    last = tr.sort_values("t_s", kind="stable").groupby("vehicle").tail(1).set_index("vehicle")
    return last["pos_m"] + last["speed_mps"] * (t_s - last["t_s"])


def road_totals(
    travel: pd.DataFrame,
    traj: pd.DataFrame,
    end_s: float,
    length_m: float,
    v_des_mps: float,
) -> tuple[float, float]:
    """Total time spent and total delay [veh·s] of every vehicle inserted in the run.

    Time spent on the road within [0, ``end_s``]: exit − insertion for a vehicle that left,
    ``end_s`` − insertion for one still on the road at the end. Delay: time spent minus the
    free-flow time of the distance covered, ``x / v_des``, with x = ``length_m`` for a vehicle
    that left and its chainage at the end (:func:`positions_at`) for one still on the road (a
    vehicle inserted after the last trajectory sample counts as covering its distance at
    v_des: no delay).
    """
    done = travel["arrive_s"].notna().to_numpy()
    dep = travel["depart_s"].to_numpy(dtype=float)
    spent = np.where(done, travel["arrive_s"].to_numpy(dtype=float), end_s) - dep
    on_road = travel["vehicle"][~done]
    pos = positions_at(traj, list(on_road), end_s).reindex(on_road)
    x = np.full(len(travel), length_m)
    free_x = v_des_mps * (end_s - travel["depart_s"][~done])
    x[~done] = np.clip(pos.fillna(free_x).to_numpy(dtype=float), 0.0, length_m)
    return float(spent.sum()), float((spent - x / v_des_mps).sum())


def count_stops(
    speed_mps: ArrayLike,
    stop_below_mps: float = STOP_BELOW_MPS,
    moving_above_mps: float = MOVING_ABOVE_MPS,
) -> int:
    """Number of stops in a speed series: a stop is the speed falling below
    ``stop_below_mps`` after it has been above ``moving_above_mps`` (since the start or the
    last stop). The hysteresis keeps a queue creeping around ``stop_below_mps`` from counting
    as many stops; a vehicle that starts at rest has its first stop only after moving.
    """
    v = np.asarray(speed_mps, dtype=float)
    state = np.where(v > moving_above_mps, 1, np.where(v < stop_below_mps, -1, 0))
    state = state[state != 0]  # moving (+1) or stopped (-1) samples, in order
    return int(np.count_nonzero((state[:-1] == 1) & (state[1:] == -1)))


ACCELERATING_MPS2 = 0.3
"""An acceleration [m/s²] above which a vehicle counts as accelerating (:func:`accelerating_time`):
well above the drift of a platoon in free flow, below IDM+'s 1.0 m/s² out of a queue."""


def accelerating_time(traj: pd.DataFrame, vehicles: pd.Index, period_s: float) -> float:
    """The time [s] the ``vehicles`` spent accelerating harder than :data:`ACCELERATING_MPS2`,
    from the trajectory samples (``accel_mps2``, the last truth step's) every ``period_s``:
    each sample above it stands for its period. VT-Micro's fuel rate grows steeply with the
    acceleration (at 20 m/s, +1 m/s² burns 3.8 times the cruising rate), so this is where a
    run's fuel goes beyond cruising."""
    sel = traj["vehicle"].isin(vehicles) & (traj["accel_mps2"] > ACCELERATING_MPS2)
    return float(sel.sum()) * period_s


def insertion_delay(travel: pd.DataFrame, scheduled_s: pd.Series) -> float:
    """Largest delay [s] between a vehicle's scheduled arrival and its insertion into SUMO.

    A large value means the queue reached the entrance and the demand was not served.
    """
    if travel.empty:
        return 0.0
    sched = scheduled_s.reindex(travel["vehicle"]).to_numpy()
    return float(np.nanmax(travel["depart_s"].to_numpy() - sched))


def json_number(x: float, digits: int | None = None) -> float | None:
    """A metric for JSON: None for NaN, else ``x`` (rounded to ``digits`` if given)."""
    if math.isnan(x):
        return None
    return float(x) if digits is None else round(float(x), digits)


def free_flow_travel_time(scenario: Scenario) -> float:
    """The road's free-flow travel time [s], the reference of the delay: length / v_des."""
    return scenario.road.length_m / scenario.driver.v_des_mps


def travel_metrics(scenario: Scenario, travel: pd.DataFrame, traj: pd.DataFrame) -> dict[str, Any]:
    """ATT, AFC, TTS and delay of one run over its vehicle set (:mod:`jadsumo.analysis.travel`), the
    road totals including the vehicles still on the road at the end, and the AbV's own
    metrics (runs with an AbV)."""
    window = att_window(scenario.output.att_window_s, [travel], scenario.duration_s)
    ids, excluded = att_set([travel], window)
    free_s = free_flow_travel_time(scenario)
    sc = travel_scores(travel, ids, free_s)
    tts_all, delay_all = road_totals(
        travel, traj, scenario.duration_s, scenario.road.length_m, scenario.driver.v_des_mps
    )
    out: dict[str, Any] = {
        "att_s": json_number(sc["att_s"], 6),
        "afc_ml": json_number(sc["afc_ml"], 6),
        "att_vehicles": sc["n"],
        "att_window_s": list(window),
        "att_excluded_vehicles": excluded,
        "free_flow_travel_time_s": round(free_s, 6),
        "tts_veh_h": round(sc["tts_s"] / VEH_S_PER_VEH_H, 6),
        "delay_veh_h": round(sc["delay_s"] / VEH_S_PER_VEH_H, 6),
        "tts_total_veh_h": round(tts_all / VEH_S_PER_VEH_H, 6),
        "delay_total_veh_h": round(delay_all / VEH_S_PER_VEH_H, 6),
    }
    if scenario.jad.abv:
        out.update(abv_metrics(travel, traj, vehicle=abv_vehicle(traj)))
    return out


def abv_vehicle(traj: pd.DataFrame) -> str | None:
    """The AbV's vehicle id in a trajectory table (its ``is_abv`` rows), or None: the extra
    vehicle ``abv`` of a fixed dispatch, the vehicle of the stream a trigger dispatch chose, or
    none (no AbV, or a trigger that never fired; the twin of a trigger run has none)."""
    ids = abv_vehicles(traj)
    return ids[0] if ids else None


def abv_vehicles(traj: pd.DataFrame) -> list[str]:
    """Every AbV's vehicle id in a trajectory table (its ``is_abv`` rows) in the order they
    entered (one in single mode; a sequential run's AbVs one after another)."""
    if "is_abv" not in traj.columns:
        return [ABV_ID] if (traj["vehicle"] == ABV_ID).any() else []
    rows = traj.loc[traj["is_abv"].to_numpy(dtype=bool), ["t_s", "vehicle"]]
    first = rows.groupby("vehicle", sort=False)["t_s"].min().sort_values(kind="stable")
    return [str(v) for v in first.index]


def abv_metrics(
    travel: pd.DataFrame, traj: pd.DataFrame, suffix: str = "", vehicle: str | None = ABV_ID
) -> dict[str, Any]:
    """The AbV's (``vehicle``'s) own ``abv_travel_time<suffix>_s``, ``abv_fuel<suffix>_ml``
    (None unless it left the road) and ``abv_stops<suffix>``
    (:func:`jadsumo.analysis.travel.count_stops` on its trajectory samples: the same sampling
    in a JAD run and its twin, which has no ``abv.parquet``; None if it never entered)."""
    row = travel[travel["vehicle"] == vehicle]
    speeds = traj[traj["vehicle"] == vehicle].sort_values("t_s", kind="stable")["speed_mps"]
    tt = float(row["travel_time_s"].iloc[0]) if len(row) else math.nan
    fuel = float(row["fuel_ml"].iloc[0]) if len(row) else math.nan
    return {
        f"abv_travel_time{suffix}_s": json_number(tt, 6),
        f"abv_fuel{suffix}_ml": json_number(fuel, 6),
        f"abv_stops{suffix}": count_stops(speeds.to_numpy()) if len(row) else None,
    }
