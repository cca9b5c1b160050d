"""A JAD run against its no-JAD twin: ATT, AFC, TTS and delay over their common
vehicle set.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from jadsumo.analysis.travel import (
    abv_metrics,
    abv_vehicle,
    accelerating_time,
    att_set,
    att_window,
    free_flow_travel_time,
    json_number,
    road_totals,
    travel_scores,
)
from jadsumo.rundir import read_table
from jadsumo.scenario.schema import Scenario
from jadsumo.units import VEH_S_PER_VEH_H


def twin_comparison(scenario: Scenario, run: Path, twin: Path) -> dict[str, Any]:
    """A JAD run (j) against its no-JAD twin (nj) over their common vehicle set.

    The set and its window are :func:`jadsumo.analysis.travel.att_set` over both runs' tables:
    ``att_j_s, att_nj_s, afc_j_ml, afc_nj_ml`` over it, ``delta_att_s`` = ATT_nj − ATT_j,
    ``delta_afc_ml`` = AFC_nj − AFC_j, ``delta_tts_veh_h`` = TTS_nj − TTS_j (= the delay
    difference over the set), ``delay_j_veh_h``, ``delay_nj_veh_h`` (each run's delay over the
    set) and ``delay_reduction_pct`` (the twin's delay that JAD took away, None without one),
    ``delta_att_vehicles``, ``delta_att_window_s``;
    ``delta_delay_total_veh_h``: the difference of the road totals (every vehicle, those still
    on the road at the end included); ``accel_j_veh_h``, ``accel_nj_veh_h``: the time the set
    spent accelerating in each run (:func:`~jadsumo.analysis.travel.accelerating_time`, where
    fuel goes beyond cruising); and the twin's AbV (``abv_*_nj``: the JAD run's AbV, the
    same vehicle uncontrolled). Positive deltas =
    JAD helped.
    """
    tj = read_table(run / "travel_times.parquet")
    tn = read_table(twin / "travel_times.parquet")
    window = att_window(scenario.output.att_window_s, [tj, tn], scenario.duration_s)
    ids, _ = att_set([tj, tn], window)
    free_s = free_flow_travel_time(scenario)
    j, nj = travel_scores(tj, ids, free_s), travel_scores(tn, ids, free_s)
    cols = ["t_s", "vehicle", "pos_m", "speed_mps", "accel_mps2"]
    trj = read_table(run / "trajectories.parquet", [*cols, "is_abv"])
    trn = read_table(twin / "trajectories.parquet", cols)
    period = scenario.output.trajectory_period_s
    ends = (scenario.duration_s, scenario.road.length_m, scenario.driver.v_des_mps)
    delay_j = road_totals(tj, trj, *ends)[1]
    delay_nj = road_totals(tn, trn, *ends)[1]
    return {
        "att_j_s": json_number(j["att_s"]),
        "att_nj_s": json_number(nj["att_s"]),
        "afc_j_ml": json_number(j["afc_ml"]),
        "afc_nj_ml": json_number(nj["afc_ml"]),
        "delta_att_s": json_number(nj["att_s"] - j["att_s"]),
        "delta_afc_ml": json_number(nj["afc_ml"] - j["afc_ml"]),
        "delta_tts_veh_h": (nj["tts_s"] - j["tts_s"]) / VEH_S_PER_VEH_H,
        "delay_j_veh_h": j["delay_s"] / VEH_S_PER_VEH_H,
        "delay_nj_veh_h": nj["delay_s"] / VEH_S_PER_VEH_H,
        "delay_reduction_pct": json_number(
            100.0 * (nj["delay_s"] - j["delay_s"]) / nj["delay_s"]
            if nj["delay_s"] > 0
            else math.nan
        ),
        "delta_att_vehicles": len(ids),
        "delta_att_window_s": list(window),
        "delta_delay_total_veh_h": (delay_nj - delay_j) / VEH_S_PER_VEH_H,
        "accel_j_veh_h": accelerating_time(trj, ids, period) / VEH_S_PER_VEH_H,
        "accel_nj_veh_h": accelerating_time(trn, ids, period) / VEH_S_PER_VEH_H,
        **abv_metrics(tn, trn, "_nj", vehicle=abv_vehicle(trj)),
    }
