"""Breakdown criteria of a jadsumo run directory (the sag jam: forms, sits, dissolves, discharges).

Everything is computed from the run directory alone: ``scenario.toml`` (geometry, driver, duration,
demand and seed), ``detectors.parquet`` (60-s loops), ``trajectories.parquet``,
``travel_times.parquet`` and ``metrics.json``. Loops are addressed by their nominal chainage
(``loop_08500`` -> 8500.0).

1. forms at the sag: a loop within 1000 m upstream of the sag begin (8000, 8500 m) drops below
   12 m/s, and the first loop ever to drop below 12 m/s lies between 1000 m upstream of the sag
   begin and 500 m past the sag end;
2. head at the sag end: the median over the jam periods (60-s intervals in which the 8500 m loop
   reads < 15 m/s) of the most downstream position of a vehicle slower than 15 m/s is within
   300 m of the sag end;
3. dissolves: every loop > 20 m/s in the last 10 min, no loop within 1500 m of the entrance ever
   < 20 m/s, and no insertion delay beyond plain entrance queueing (see ``_insertion_delays``);
4. discharge: the mean flow at 9000 and 9500 m over the jam periods is 15-25 % below the IDM+
   capacity v_des/(s0 + v_des T + L).
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

# thresholds of the calibration brief
UPSTREAM_JAM_MPS = 12.0  # criterion 1: a loop just upstream of the sag drops below this
CONGESTED_MPS = 15.0  # loop 8500 m "congested" / a vehicle is "slow" (jam head)
FREE_MPS = 20.0  # criterion 3: every loop above this at the end / near the entrance
FINAL_WINDOW_S = 600.0  # criterion 3: "by the end" = the last 10 minutes
ENTRANCE_ZONE_M = 1500.0  # criterion 3: the queue tail must stay out of this zone
UPSTREAM_ZONE_M = 1000.0  # criterion 1: loops within this distance upstream of the sag begin
HEAD_TOL_M = 300.0  # criterion 2: jam head within this of the sag end
MAX_EXCESS_INSERTION_DELAY_S = 10.0  # criterion 3: delay beyond plain entrance queueing
FIRST_ZONE_DOWNSTREAM_M = 500.0  # criterion 1: the first slow loop is at most this past the sag end
DROP_RANGE_PCT = (15.0, 25.0)  # criterion 4


def capacity_veh_h(driver: dict[str, Any]) -> float:
    """IDM+ equilibrium maximum flow v_des / (s0 + v_des T + L) [veh/h] (models.md §1)."""
    v = driver["v_des_mps"]
    return 3600.0 * v / (driver["s0_m"] + v * driver["T_s"] + driver["length_m"])


def _nominal_pos(det: pd.DataFrame) -> pd.Series:
    """Nominal loop chainage [m] from the id (``loop_08500`` -> 8500); the end loops sit 10 m in."""
    return det["detector"].str.removeprefix("loop_").astype(float)


def _insertion_delays(run_dir: Path, jam_t: pd.Index, period: float) -> dict[str, float]:
    """Insertion delays, split into plain entrance queueing and the excess caused by the jam.

    SUMO inserts at most one vehicle per ``h`` seconds (h = the smallest departure headway in
    the run, 1.5 s here), so random (Poisson) arrivals queue at the entrance even on an empty
    road: an ideal single server with headway h gives ``depart_k = max(sched_k, depart_{k-1} + h)``.
    The excess of the actual delay over this ideal one is what a queue reaching the entrance adds.
    """
    from jadsumo.scenario.loading import load_scenario
    from jadsumo.sim.network import demand_arrivals

    nan = float("nan")
    sched = demand_arrivals(load_scenario(run_dir / "scenario.toml"))
    travel = pd.read_parquet(run_dir / "travel_times.parquet").sort_values("depart_s")
    if len(travel) < 2:
        return {"at_s": nan, "during_jam_s": nan, "ideal_s": nan, "excess_s": nan}
    k = travel["vehicle"].str.removeprefix("v").astype(int).to_numpy()
    t_sched = sched[k]
    dep = travel["depart_s"].to_numpy()
    delay = dep - t_sched
    h = float(np.min(np.diff(dep)))
    ideal = np.empty_like(sched)
    last = -np.inf
    for i, s in enumerate(sched):  # a few thousand vehicles: a plain loop is fast enough
        last = max(s, last + h)
        ideal[i] = last
    ideal_delay = (ideal - sched)[k]
    in_jam = np.zeros(len(k), dtype=bool)
    if len(jam_t):
        in_jam = (t_sched > float(jam_t.min()) - period) & (t_sched <= float(jam_t.max()))
    return {
        "at_s": float(t_sched[int(np.argmax(delay))]),
        "during_jam_s": float(delay[in_jam].max()) if in_jam.any() else 0.0,
        "ideal_s": float(ideal_delay.max()),
        "excess_s": float(np.max(delay - ideal_delay)),
    }


def breakdown_report(
    run_dir: Path,
    *,
    upstream_loops_m: tuple[float, ...] | None = None,
    reference_loop_m: float | None = None,
    discharge_loops_m: tuple[float, ...] = (9000.0, 9500.0),
) -> dict[str, Any]:
    """The numbers behind the four breakdown criteria, and whether each holds.

    Args:
        run_dir: a complete run directory.
        upstream_loops_m: loops for criterion 1 (default: those within 1000 m upstream of the
            sag begin, i.e. 8000 and 8500 m).
        reference_loop_m: the loop whose congestion (60-s speed < 15 m/s) defines the jam
            periods (default: the last loop upstream of the sag begin, 8500 m).
        discharge_loops_m: loops downstream of the sag whose flow is the queue discharge.

    Returns:
        A flat dict of numbers (SI units, flows in veh/h) plus ``passes``: criterion -> bool.
    """
    run_dir = Path(run_dir)
    scen = tomllib.loads((run_dir / "scenario.toml").read_text("utf-8"))
    metrics = json.loads((run_dir / "metrics.json").read_text("utf-8"))
    road, driver = scen["road"], scen["driver"]
    duration = float(scen["duration_s"])
    period = float(scen["detectors"]["period_s"])
    sag_begin, sag_end = float(road["sag_begin_m"]), float(road["sag_end_m"])

    det = pd.read_parquet(run_dir / "detectors.parquet")
    det["nominal_m"] = _nominal_pos(det)
    speed = det.pivot(index="t_s", columns="nominal_m", values="speed_mps")  # NaN = no vehicle
    flow = det.pivot(index="t_s", columns="nominal_m", values="flow_veh_h")
    loops = speed.columns.to_numpy()

    if upstream_loops_m is None:
        sel = (loops < sag_begin) & (loops >= sag_begin - UPSTREAM_ZONE_M)
        upstream_loops_m = tuple(float(x) for x in loops[sel])
    if reference_loop_m is None:
        reference_loop_m = float(loops[loops < sag_begin].max())

    # 1. the jam forms at the sag ------------------------------------------------------------
    up = speed[list(upstream_loops_m)]
    up_min_by_loop = up.min()
    up_loop = float(up_min_by_loop.idxmin()) if up_min_by_loop.notna().any() else float("nan")
    up_min = float(up_min_by_loop.min())
    slow = speed < UPSTREAM_JAM_MPS
    first = slow.any(axis=1)
    if first.any():
        t_first = float(first.idxmax())
        first_loops = [float(x) for x in loops[slow.loc[t_first].to_numpy()]]
    else:
        t_first, first_loops = float("nan"), []

    # jam periods: the reference loop is congested
    ref = speed[reference_loop_m]
    jam_t = ref.index[(ref < CONGESTED_MPS).to_numpy()]
    jam_minutes = len(jam_t) * period / 60.0

    # 2. the jam head, from trajectories during the jam periods --------------------------------
    head = {"median": float("nan"), "p10": float("nan"), "p90": float("nan")}
    if len(jam_t):
        cols = ["t_s", "pos_m", "speed_mps"]
        traj = pd.read_parquet(run_dir / "trajectories.parquet", columns=cols)
        # a trajectory sample belongs to the loop interval (t_end - period, t_end]
        t_end = np.ceil(traj["t_s"].to_numpy() / period - 1e-9) * period
        in_jam = np.isin(np.round(t_end, 6), np.round(jam_t.to_numpy(dtype=float), 6))
        sl = traj[in_jam & (traj["speed_mps"].to_numpy() < CONGESTED_MPS)]
        if not sl.empty:
            heads = sl.groupby("t_s")["pos_m"].max()
            head = {
                "median": float(heads.median()),
                "p10": float(heads.quantile(0.1)),
                "p90": float(heads.quantile(0.9)),
            }

    # 3. it dissolves and the tail stays inside ------------------------------------------------
    final = speed[speed.index > duration - FINAL_WINDOW_S]
    final_by_loop = final.min()
    final_min = float(final_by_loop.min())
    final_loop = float(final_by_loop.idxmin())
    entrance = speed[[x for x in loops if x <= ENTRANCE_ZONE_M]]
    entrance_min = float(entrance.min().min())
    ever_slow = (speed < FREE_MPS).any()
    tail_m = float(loops[ever_slow.to_numpy()].min()) if ever_slow.any() else float("nan")
    any_slow_t = (speed < FREE_MPS).any(axis=1)
    t_clear = float(any_slow_t[any_slow_t].index.max()) if any_slow_t.any() else float("nan")
    max_delay = float(metrics["max_insertion_delay_s"])
    delays = _insertion_delays(run_dir, jam_t, period)

    # 4. queue discharge below the normal capacity ---------------------------------------------
    cap = capacity_veh_h(driver)
    discharge = {
        x: float(flow.loc[jam_t, x].mean()) if len(jam_t) else float("nan")
        for x in discharge_loops_m
    }
    q_dis = float(np.mean(list(discharge.values())))
    drop_pct = 100.0 * (1.0 - q_dis / cap)
    drop_by_loop = {x: 100.0 * (1.0 - q / cap) for x, q in discharge.items()}

    passes = {
        "1_forms_at_sag": bool(up_min < UPSTREAM_JAM_MPS)
        and bool(first_loops)
        and all(
            sag_begin - UPSTREAM_ZONE_M <= x <= sag_end + FIRST_ZONE_DOWNSTREAM_M
            for x in first_loops
        ),
        "2_head_at_sag_end": bool(abs(head["median"] - sag_end) <= HEAD_TOL_M),
        "3_dissolves": bool(final_min > FREE_MPS)
        and bool(entrance_min > FREE_MPS)
        and delays["excess_s"] < MAX_EXCESS_INSERTION_DELAY_S,
        "4_discharge_drop": all(
            DROP_RANGE_PCT[0] <= d <= DROP_RANGE_PCT[1] for d in drop_by_loop.values()
        ),
    }
    return {
        "upstream_min_speed_mps": up_min,
        "upstream_min_loop_m": up_loop,
        "upstream_min_by_loop_mps": {float(k): float(v) for k, v in up_min_by_loop.items()},
        "first_breakdown_t_s": t_first,
        "first_breakdown_loops_m": first_loops,
        "jam_minutes_at_reference": jam_minutes,
        "jam_start_s": float(jam_t.min()) if len(jam_t) else float("nan"),
        "jam_end_s": float(jam_t.max()) if len(jam_t) else float("nan"),
        "jam_head_m": head["median"],
        "jam_head_p10_m": head["p10"],
        "jam_head_p90_m": head["p90"],
        "final_min_speed_mps": final_min,
        "final_min_loop_m": final_loop,
        "entrance_zone_min_speed_mps": entrance_min,
        "queue_tail_loop_m": tail_m,
        "last_slow_interval_end_s": t_clear,
        "max_insertion_delay_s": max_delay,
        "max_insertion_delay_at_s": delays["at_s"],
        "max_insertion_delay_during_jam_s": delays["during_jam_s"],
        "entrance_queue_delay_s": delays["ideal_s"],
        "excess_insertion_delay_s": delays["excess_s"],
        "discharge_veh_h": discharge,
        "discharge_mean_veh_h": q_dis,
        "capacity_a_veh_h": cap,
        "drop_pct": drop_pct,
        "drop_pct_by_loop": drop_by_loop,
        "collisions": int(metrics.get("collisions", 0)),
        "wall_s": float(metrics.get("wall_s", float("nan"))),
        "passes": passes,
    }
