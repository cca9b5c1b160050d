"""One run: network, co-simulation, tables and metrics, into a run directory (all or nothing)."""

from __future__ import annotations

import json
import math
import time
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from jadsumo import __version__
from jadsumo.assimilation import PeriodicEstimation, estimation_products
from jadsumo.controller import JADController
from jadsumo.cosim import simulate
from jadsumo.jad import OUTCOME_TOLERANCE_S, classify_outcome, held_up_time
from jadsumo.metrics import (
    VEH_S_PER_VEH_H,
    att_set,
    att_window,
    count_stops,
    insertion_delay,
    road_totals,
    travel_scores,
)
from jadsumo.network import ABV_ID, build_network, demand_arrivals
from jadsumo.rundir import (
    OutputRefused,
    atomic_dir,
    claim_output,
    directory_kind,
    write_json,
    write_marker,
    write_parquet,
    write_toml,
)
from jadsumo.scenario import Scenario, ScenarioError, first_difference, load_scenario
from jadsumo.sumo import sumo_command


def provenance(command: list[str], run_dir: Path) -> dict[str, Any]:
    """Versions and the SUMO command (paths relative to the run directory)."""
    rel = [c.replace(str(run_dir) + "/", "") for c in command]
    rel[0] = Path(rel[0]).name
    return {
        "jadsumo_version": __version__,
        "sumo_version": metadata.version("eclipse-sumo"),
        "libsumo_version": metadata.version("libsumo"),
        "sumo_command": rel,
    }


def kept_result(out: Path, kind: str, scenario: Scenario) -> dict[str, Any] | None:
    """The metrics of a complete ``kind`` directory at ``out`` made from the same resolved
    ``scenario`` (it is kept, not rewritten), or None if there is no such directory.

    Raises :class:`OutputRefused` when ``out`` holds a complete one of a different scenario.
    """
    if directory_kind(out) != kind or not (out / "metrics.json").is_file():
        return None
    try:
        old = load_scenario(out / "scenario.toml").to_dict()
        metrics: dict[str, Any] = json.loads((out / "metrics.json").read_text("utf-8"))
    except (ScenarioError, OSError, ValueError) as exc:
        raise OutputRefused(
            f"--out {str(out)!r}: holds a broken jadsumo {kind} ({exc}); pass --force to replace it"
        ) from None
    diff = first_difference(old, scenario.to_dict())
    if diff is not None:
        raise OutputRefused(
            f"--out {str(out)!r}: holds a jadsumo {kind} of a different scenario ({diff}); "
            "pass --force to replace it, or name another directory"
        )
    return metrics


def run_scenario(
    scenario: Scenario, out: Path, *, progress: bool = True, force: bool = False
) -> dict[str, Any]:
    """Run ``scenario`` into the run directory ``out``; returns the metrics.

    A JAD run (``jad.enabled``) is paired with its no-JAD twin (``jad.twin``): the same scenario
    with the controller off, run first into ``out/twin/``; its AbV gives the true absorbing end
    time. The directory is written atomically: if anything fails, nothing is left behind.
    ``out`` must be new, empty, or (with ``force``) a jadsumo run directory; anything else
    raises :class:`OutputRefused` before anything runs.
    """
    with atomic_dir(out, "run", replace=force) as tmp:
        twin_metrics = None
        if scenario.jad.enabled and scenario.jad.twin:
            twin = scenario.replace({"jad.enabled": False})
            (tmp / "twin").mkdir()
            twin_metrics = _execute(twin, tmp / "twin", progress)
            write_marker(tmp / "twin", "run")
        metrics = _execute(scenario, tmp, progress)
        if twin_metrics is not None:
            metrics.update(jad_metrics(scenario, tmp, tmp / "twin"))
            write_json(metrics, tmp / "metrics.json")
    return metrics


def _execute(scenario: Scenario, tmp: Path, progress: bool) -> dict[str, Any]:
    """One simulation with its estimator (and controller), all files written into ``tmp``."""
    wall0 = time.perf_counter()
    files = build_network(scenario, tmp / "net")
    command = sumo_command(scenario, files.net, files.routes, files.loops)
    estimation = PeriodicEstimation(scenario)
    jad = JADController(scenario, estimation) if scenario.jad.enabled else None
    rec, stats, timings = simulate(
        scenario, files, command, progress=progress, estimation=estimation, jad=jad
    )
    travel = rec.travel_times()
    traj = rec.trajectory_table()
    det = rec.detector_table()
    estimates, params, est_metrics = estimation_products(estimation, traj, det)
    scheduled = pd.Series(
        demand_arrivals(scenario), index=[f"v{k:05d}" for k in range(files.n_vehicles)]
    )
    write_parquet(traj, tmp / "trajectories.parquet")
    write_parquet(det, tmp / "detectors.parquet")
    write_parquet(estimates, tmp / "estimates.parquet")
    write_parquet(params, tmp / "parameters.parquet")
    write_parquet(travel, tmp / "travel_times.parquet")
    if jad is not None:
        write_parquet(jad.predictions_table(), tmp / "predictions.parquet")
        write_parquet(jad.abv_table(), tmp / "abv.parquet")
    doc = scenario.to_dict()
    doc["provenance"] = provenance(command, tmp)
    write_toml(doc, tmp / "scenario.toml")
    n_loaded = files.n_vehicles + (1 if scenario.jad.abv else 0)
    metrics: dict[str, Any] = {
        **travel_metrics(scenario, travel, traj),
        "n_vehicles": int(travel["arrive_s"].notna().sum()),  # that left the road
        "n_inserted": len(travel),
        "n_not_inserted": n_loaded - len(travel),
        "max_insertion_delay_s": round(insertion_delay(travel, scheduled), 6),
        "collisions": stats.collisions,
        "sumo_collisions": stats.sumo_collisions,
        "safety_clips": stats.safety_clips,
        "vehicle_steps": stats.vehicle_steps,
        "speed_commands": stats.speed_commands,
        "max_sync_error_m": stats.max_sync_error_m,
        "max_sync_error_mps": stats.max_sync_error_mps,
        **est_metrics,
        "jad_warnings": [] if jad is None else jad.warnings,
        "timings_s": timings.as_dict(),
        "wall_s": round(time.perf_counter() - wall0, 3),
    }
    write_json(metrics, tmp / "metrics.json")
    return metrics


def _num(x: float, digits: int | None = None) -> float | None:
    """A metric for JSON: None for NaN, else ``x`` (rounded to ``digits`` if given)."""
    if math.isnan(x):
        return None
    return float(x) if digits is None else round(float(x), digits)


def free_flow_travel_time(scenario: Scenario) -> float:
    """The road's free-flow travel time [s], the reference of the delay: length / v_des."""
    return scenario.road.length_m / scenario.driver.v_des_mps


def travel_metrics(scenario: Scenario, travel: pd.DataFrame, traj: pd.DataFrame) -> dict[str, Any]:
    """ATT, AFC, TTS and delay of one run over its vehicle set (:mod:`jadsumo.metrics`), the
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
        "att_s": _num(sc["att_s"], 6),
        "afc_ml": _num(sc["afc_ml"], 6),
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
        out.update(abv_metrics(travel, traj))
    return out


def abv_metrics(travel: pd.DataFrame, traj: pd.DataFrame, suffix: str = "") -> dict[str, Any]:
    """The AbV's own ``abv_travel_time<suffix>_s``, ``abv_fuel<suffix>_ml`` (None unless it
    left the road) and ``abv_stops<suffix>`` (:func:`jadsumo.metrics.count_stops` on its
    trajectory samples: the same sampling in a JAD run and its twin, which has no
    ``abv.parquet``; None if it never entered)."""
    row = travel[travel["vehicle"] == ABV_ID]
    speeds = traj[traj["vehicle"] == ABV_ID].sort_values("t_s", kind="stable")["speed_mps"]
    tt = float(row["travel_time_s"].iloc[0]) if len(row) else math.nan
    fuel = float(row["fuel_ml"].iloc[0]) if len(row) else math.nan
    return {
        f"abv_travel_time{suffix}_s": _num(tt, 6),
        f"abv_fuel{suffix}_ml": _num(fuel, 6),
        f"abv_stops{suffix}": count_stops(speeds.to_numpy()) if len(row) else None,
    }


def twin_comparison(scenario: Scenario, run: Path, twin: Path) -> dict[str, Any]:
    """A JAD run (j) against its no-JAD twin (nj) over their common vehicle set.

    The set and its window are :func:`jadsumo.metrics.att_set` over both runs' tables:
    ``att_j_s, att_nj_s, afc_j_ml, afc_nj_ml`` over it, ``delta_att_s`` = ATT_nj − ATT_j,
    ``delta_afc_ml`` = AFC_nj − AFC_j, ``delta_tts_veh_h`` = TTS_nj − TTS_j (= the delay
    difference over the set), ``delta_att_vehicles``, ``delta_att_window_s``;
    ``delta_delay_total_veh_h``: the difference of the road totals (every vehicle, those still
    on the road at the end included); and the twin's AbV (``abv_*_nj``). Positive deltas =
    JAD helped.
    """
    tj = pd.read_parquet(run / "travel_times.parquet")
    tn = pd.read_parquet(twin / "travel_times.parquet")
    window = att_window(scenario.output.att_window_s, [tj, tn], scenario.duration_s)
    ids, _ = att_set([tj, tn], window)
    free_s = free_flow_travel_time(scenario)
    j, nj = travel_scores(tj, ids, free_s), travel_scores(tn, ids, free_s)
    cols = ["t_s", "vehicle", "pos_m", "speed_mps"]
    trj = pd.read_parquet(run / "trajectories.parquet", columns=cols)
    trn = pd.read_parquet(twin / "trajectories.parquet", columns=cols)
    ends = (scenario.duration_s, scenario.road.length_m, scenario.driver.v_des_mps)
    delay_j = road_totals(tj, trj, *ends)[1]
    delay_nj = road_totals(tn, trn, *ends)[1]
    return {
        "att_j_s": _num(j["att_s"]),
        "att_nj_s": _num(nj["att_s"]),
        "afc_j_ml": _num(j["afc_ml"]),
        "afc_nj_ml": _num(nj["afc_ml"]),
        "delta_att_s": _num(nj["att_s"] - j["att_s"]),
        "delta_afc_ml": _num(nj["afc_ml"] - j["afc_ml"]),
        "delta_tts_veh_h": (nj["tts_s"] - j["tts_s"]) / VEH_S_PER_VEH_H,
        "delta_att_vehicles": len(ids),
        "delta_att_window_s": list(window),
        "delta_delay_total_veh_h": (delay_nj - delay_j) / VEH_S_PER_VEH_H,
        **abv_metrics(tn, trn, "_nj"),
    }


def _crossing_time(traj: pd.DataFrame, vehicle: str, x: float) -> float | None:
    """When ``vehicle``'s front reaches chainage x (linear between samples), or None."""
    tr = traj[traj["vehicle"] == vehicle].sort_values("t_s")
    p = tr["pos_m"].to_numpy()
    t = tr["t_s"].to_numpy()
    hit = np.flatnonzero((p[:-1] < x) & (p[1:] >= x))
    if hit.size == 0:
        return None
    i = int(hit[0])
    return float(t[i] + (x - p[i]) / (p[i + 1] - p[i]) * (t[i + 1] - t[i]))


def jad_metrics(scenario: Scenario, run: Path, twin: Path) -> dict[str, Any]:
    """Control outcome of a JAD run against its no-JAD twin.

    ``t_ep_true_s``: when the uncontrolled AbV (twin) reaches p_ep; ``arrival_s``: when the
    controlled one does; ``arrival_error_s`` = arrival − true end time; ``t_ep_final_s``: the
    last prediction made before the AbV arrived (the end time it steered for);
    ``plan_error_s`` = t_ep_final − true end time; ``abv_min_speed_mps``: its lowest speed
    between p_jst and p_ep; ``abv_held_up_s``: how long its own IDM+ braked it harder than
    slow-in ever does (``a_si_min``; crash avoidance, eq. 18: slower traffic right ahead).

    ``outcome`` (:func:`jadsumo.jad.classify_outcome`, tolerance ``OUTCOME_TOLERANCE_S``):
    ``over`` if the AbV arrived more than the tolerance late (a gap left behind the jam);
    ``under`` if it ran into the jam — on a single lane it cannot pass the vehicles ahead, so
    an early AbV does not arrive early, it queues: this is detected as its speed dropping below
    ``jad.v_si_min_mps`` (lower than slow-in ever commands) or as a plan more than the
    tolerance early together with IDM+ braking harder than slow-in (``abv_held_up_s`` > 0) —
    else ``proper``. Plus the travel metrics of :func:`twin_comparison` (``delta_att_s`` =
    ATT_nj − ATT_j, ``delta_afc_ml`` = AFC_nj − AFC_j over the vehicle set of
    :mod:`jadsumo.metrics`, common to both runs, …).
    """
    p_ep = scenario.jad.p_ep_m
    traj_j = pd.read_parquet(
        run / "trajectories.parquet", columns=["t_s", "vehicle", "pos_m", "speed_mps"]
    )
    traj_n = pd.read_parquet(twin / "trajectories.parquet", columns=["t_s", "vehicle", "pos_m"])
    t_true = _crossing_time(traj_n, ABV_ID, p_ep)
    t_arr = _crossing_time(traj_j, ABV_ID, p_ep)
    abv_j = traj_j[traj_j["vehicle"] == ABV_ID]
    on = abv_j[abv_j["pos_m"].between(scenario.jad.p_jst_m, p_ep)]
    v_min = float(on["speed_mps"].min()) if len(on) else None
    pred = pd.read_parquet(run / "predictions.parquet")
    before = pred[(pred["t_s"] <= (t_arr if t_arr is not None else np.inf))]["t_ep_s"].dropna()
    t_final = float(before.iloc[-1]) if len(before) else None
    abv = pd.read_parquet(run / "abv.parquet")
    slow = abv[abv["mode"] == "slow-in"]
    held = held_up_time(
        slow["speed_mps"].to_numpy(),
        slow["v_cmd_mps"].to_numpy(),
        scenario.jad.a_si_min_mps2,
        scenario.driver.step_s,
        scenario.jad.control_step_s,
    )
    err = None if t_true is None or t_arr is None else t_arr - t_true
    outcome = (
        "none"
        if t_true is None or t_arr is None
        else classify_outcome(
            t_arr,
            t_true,
            planned_s=t_final,
            held_up=held > 0.0,
            crawled=v_min is not None and v_min < scenario.jad.v_si_min_mps,
        )
    )
    return {
        "t_ep_true_s": t_true,
        "t_ep_final_s": t_final,
        "arrival_s": t_arr,
        "arrival_error_s": err,
        "plan_error_s": None if t_true is None or t_final is None else t_final - t_true,
        "outcome": outcome,
        "outcome_tolerance_s": OUTCOME_TOLERANCE_S,
        "abv_min_speed_mps": v_min,
        "abv_held_up_s": held,
        **twin_comparison(scenario, run, twin),
    }


def default_estimate_dir(run_dir: Path, method: str) -> Path:
    return run_dir / f"estimate-{method}"


def estimate_scenario(run_dir: Path, method: str, overrides: list[str]) -> Scenario:
    """The scenario an estimate of ``run_dir`` with ``method`` and ``overrides`` is made from."""
    return load_scenario(run_dir / "scenario.toml", [*overrides, f"estimation.method='{method}'"])


def estimate_run(
    run_dir: Path,
    method: str,
    overrides: list[str],
    out: Path | None = None,
    *,
    force: bool = False,
) -> tuple[Path, dict[str, Any]]:
    """Re-run only the estimation over a finished run's recorded loop data.

    The run's resolved scenario with ``estimation.method = method`` and the overrides; the
    loop data are ``detectors.parquet`` exactly as fed during the run (noise included), so the
    same settings reproduce the run's own estimates. Writes ``estimates.parquet``,
    ``parameters.parquet``, ``scenario.toml`` and ``metrics.json`` into ``out`` (default
    ``RUN_DIR/estimate-<method>``), atomically; an existing estimate is replaced only with
    ``force`` (see :func:`kept_result` for keeping one of the same settings).
    """
    base = estimate_scenario(run_dir, method, overrides)
    traj = pd.read_parquet(run_dir / "trajectories.parquet")
    det = pd.read_parquet(run_dir / "detectors.parquet")
    out = default_estimate_dir(run_dir, method) if out is None else out
    claim_output(out, "estimate", replace=force)  # before the estimation runs
    wall0 = time.perf_counter()
    estimation = PeriodicEstimation(base)
    estimation.feed(det)
    estimates, params, metrics = estimation_products(estimation, traj, det)
    metrics["wall_s"] = round(time.perf_counter() - wall0, 3)
    with atomic_dir(out, "estimate", replace=force) as tmp:
        write_parquet(estimates, tmp / "estimates.parquet")
        write_parquet(params, tmp / "parameters.parquet")
        doc = base.to_dict()
        doc["provenance"] = {"jadsumo_version": __version__, "estimated_from": str(run_dir)}
        write_toml(doc, tmp / "scenario.toml")
        write_json(metrics, tmp / "metrics.json")
    return out, metrics
