"""One run: network, co-simulation, tables and metrics, into a run directory (all or nothing)."""

from __future__ import annotations

import json
import os
import shutil
import time
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from jadsumo import __version__
from jadsumo.analysis.estimation_scores import estimation_products
from jadsumo.analysis.outcome import jad_metrics
from jadsumo.analysis.travel import insertion_delay, travel_metrics
from jadsumo.control.oracle import TwinOracle
from jadsumo.control.registry import Controller, make_controller
from jadsumo.estimation.periodic import PeriodicEstimation
from jadsumo.experiments.prefix import TwinStart, shares_prefix, splice_sumo_outputs, start_point
from jadsumo.rundir import (
    OutputRefused,
    RunDataError,
    atomic_dir,
    claim_output,
    directory_kind,
    read_table,
    write_json,
    write_marker,
    write_parquet,
    write_toml,
)
from jadsumo.scenario.errors import ScenarioError
from jadsumo.scenario.loading import first_difference, load_scenario, parse_override
from jadsumo.scenario.schema import Scenario
from jadsumo.sim.checkpoint import SUMO_STATE_OPTIONS, CheckpointWriter
from jadsumo.sim.clock import simulate
from jadsumo.sim.network import build_network, demand_arrivals, loop_ids
from jadsumo.sim.sumo import sumo_command
from jadsumo.sim.sumo_files import SUMO_DIR, SumoOutputs, write_sumocfg
from jadsumo.threads import single_threaded_blas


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


TWIN_CHECKPOINTS = ".twin-checkpoints"
"""Where a single JAD run's own twin keeps its checkpoints (inside the run's temporary
directory; removed before it is complete)."""


def run_scenario(
    scenario: Scenario,
    out: Path,
    *,
    progress: bool = True,
    force: bool = False,
    checkpoints: Path | None = None,
    start: TwinStart | None = None,
) -> dict[str, Any]:
    """Run ``scenario`` into the run directory ``out``; returns the metrics.

    A JAD run (``jad.enabled``) is paired with its no-JAD twin (``jad.twin``): the same scenario
    with the controller off, run first into ``out/twin/``; its AbV gives the true absorbing end
    time, and the JAD run starts from its state at the trigger (:mod:`jadsumo.experiments.prefix`).
    The directory is written atomically: if anything fails, nothing is left behind.
    ``out`` must be new, empty, or (with ``force``) a jadsumo run directory; anything else
    raises :class:`OutputRefused` before anything runs. In a sweep, a twin shared by other runs
    writes its checkpoints into ``checkpoints``, and a JAD run scored against a shared twin
    may ``start`` from it.
    """
    with atomic_dir(out, "run", replace=force) as tmp:
        twin_metrics = None
        if scenario.jad.enabled and scenario.jad.twin:
            twin = scenario.replace({"jad.enabled": False})
            (tmp / "twin").mkdir()
            own = tmp / TWIN_CHECKPOINTS if shares_prefix(scenario, twin) else None
            twin_metrics = _execute(twin, tmp / "twin", progress, checkpoints=own)
            write_marker(tmp / "twin", "run")
            start = None if own is None else TwinStart(tmp / "twin", own)
        oracle = None
        if twin_metrics is not None and scenario.jad.uses_twin_traffic:
            oracle = twin_oracle(scenario, tmp / "twin")
        metrics = _execute(scenario, tmp, progress, oracle, checkpoints=checkpoints, start=start)
        if twin_metrics is not None:
            metrics.update(jad_metrics(scenario, tmp, tmp / "twin"))
            write_json(metrics, tmp / "metrics.json")
        shutil.rmtree(tmp / TWIN_CHECKPOINTS, ignore_errors=True)
    return metrics


def twin_oracle(scenario: Scenario, twin: Path) -> TwinOracle:
    """The oracle of ``jad.prediction = "oracle"``: the twin's true traffic
    (:class:`~jadsumo.control.oracle.TwinOracle`)."""
    travel = read_table(twin / "travel_times.parquet", ["vehicle", "depart_s"])
    traj = read_table(twin / "trajectories.parquet", ["t_s", "vehicle", "pos_m"])
    return TwinOracle(travel, traj, scenario.jad.p_ep_m)


@single_threaded_blas()
def _execute(
    scenario: Scenario,
    tmp: Path,
    progress: bool,
    oracle: TwinOracle | None = None,
    *,
    checkpoints: Path | None = None,
    start: TwinStart | None = None,
) -> dict[str, Any]:
    """One simulation with its estimator (and controller), all files written into ``tmp``;
    BLAS at one thread meanwhile (:func:`~jadsumo.threads.single_threaded_blas`). With
    ``checkpoints`` it writes one there at every loop period; with ``start`` (a JAD run) it
    starts from the twin's at its trigger where it can (:mod:`jadsumo.experiments.prefix`)."""
    wall0 = time.perf_counter()
    outputs = SumoOutputs(tmp / SUMO_DIR, scenario.output.fcd_period_s)
    outputs.folder.mkdir()
    files = build_network(scenario, tmp / "net", outputs.loop_file(tmp / "net"))
    extra = [*outputs.options(), *(SUMO_STATE_OPTIONS if checkpoints is not None else ())]
    command = sumo_command(scenario, files.net, files.routes, files.loops, extra=extra)
    write_sumocfg(command, outputs.sumocfg, scenario.name)
    estimation = PeriodicEstimation(scenario)
    jad = make_controller(scenario, estimation, oracle) if scenario.jad.enabled else None
    restart = (
        None if start is None or jad is None else start_point(scenario, start, estimation, jad)
    )
    writer = None if checkpoints is None else CheckpointWriter(checkpoints, scenario)
    rec, stats, timings = simulate(
        scenario, files, command, progress=progress, estimation=estimation, jad=jad,
        checkpoints=writer, restart=restart,
    )  # fmt: skip
    if restart is not None:
        assert start is not None
        splice_sumo_outputs(start.twin / SUMO_DIR, outputs.folder, restart.k * scenario.sumo_step_s)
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
    if restart is not None:
        assert start is not None
        doc["provenance"]["started_from"] = {
            "twin": os.path.relpath(start.twin, tmp),
            "t_s": restart.k * scenario.sumo_step_s,
        }
    write_toml(doc, tmp / "scenario.toml")
    n_loaded = files.n_vehicles + (1 if scenario.jad.extra_vehicle else 0)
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
        **({} if jad is None else dispatch_metrics(scenario, jad)),
        "jad_warnings": [] if jad is None else jad.warnings,
        "timings_s": timings.as_dict(),
        "wall_s": round(time.perf_counter() - wall0, 3),
    }
    write_json(metrics, tmp / "metrics.json")
    return metrics


def dispatch_metrics(scenario: Scenario, jad: Controller) -> dict[str, Any]:
    """How the AbVs were dispatched (from the controller's ``dispatch_table``):
    ``abv_vehicle`` (the first AbV's id), ``abv_dispatch_s`` (fixed: its scheduled departure;
    trigger: when the trigger fired, None if it never did), ``abv_dispatch_delay_s`` (trigger:
    the predicted delay to p_ep that fired it); and for every AbV that entered (one in single
    mode) ``n_abvs``, ``abv_vehicles``, ``abv_dispatches_s`` and ``abv_ranks_veh`` (the
    entrance loop's count at its trigger dispatch: the vehicles ahead of it; None if fixed)."""
    table = jad.dispatch_table()
    first = table.iloc[0] if len(table) else None
    entered = table[table["vehicle"].notna()]
    ranks = entered["rank_veh"] if "rank_veh" in entered else pd.Series(np.nan, entered.index)
    return {
        "abv_vehicle": None if first is None or pd.isna(first["vehicle"]) else first["vehicle"],
        "abv_dispatch": scenario.jad.dispatch,
        "abv_dispatch_s": None if first is None else float(first["dispatch_s"]),
        "abv_dispatch_delay_s": None
        if first is None or pd.isna(first["dispatch_delay_s"])
        else float(first["dispatch_delay_s"]),
        "n_abvs": len(entered),
        "abv_vehicles": [str(v) for v in entered["vehicle"]],
        "abv_dispatches_s": [float(t) for t in entered["dispatch_s"]],
        "abv_ranks_veh": [None if pd.isna(r) else float(r) for r in ranks],
    }


def check_detectors_match(scenario: Scenario, det: pd.DataFrame, run_dir: Path) -> None:
    """Raise :class:`RunDataError` unless ``detectors.parquet`` is what ``scenario`` records:
    the same loops, periods of ``detectors.period_s`` inside the run (catches a
    ``scenario.toml`` edited after the run)."""
    ids = sorted(set(det["detector"]))
    want = sorted(loop_ids(scenario))
    where = f"{run_dir / 'scenario.toml'} does not match {run_dir / 'detectors.parquet'}"
    if ids != want:
        raise RunDataError(
            f"{where}: {len(want)} loops in the scenario, {len(ids)} in the data "
            "(was scenario.toml edited after the run?)"
        )
    times = np.unique(det["t_s"].to_numpy(dtype=float))
    period = scenario.detectors.period_s
    off = np.abs(times / period - np.round(times / period))
    if len(times) and (off.max() > 1e-6 or times.max() > scenario.duration_s + 1e-6):
        raise RunDataError(
            f"{where}: periods end at {times.min():g}..{times.max():g} s, not every "
            f"detectors.period_s = {period:g} s within duration_s = {scenario.duration_s:g} "
            "(was scenario.toml edited after the run?)"
        )


def default_estimate_dir(run_dir: Path, method: str) -> Path:
    return run_dir / f"estimate-{method}"


#: the sections whose fields a re-estimate of recorded loop data can honour: the filter's
#: settings and the CTM it runs on; everything else (the road, the drivers, the loops' period,
#: noise and faults, the controller) made the recorded data and cannot change after the fact
ESTIMATE_SECTIONS = ("estimation", "ctm")


def estimate_scenario(run_dir: Path, method: str, overrides: list[str]) -> Scenario:
    """The scenario an estimate of ``run_dir`` with ``method`` and ``overrides`` is made from.

    Raises:
        ScenarioError: an override outside :data:`ESTIMATE_SECTIONS`.
    """
    for item in overrides:
        key, _ = parse_override(item)
        if key.split(".")[0] not in ESTIMATE_SECTIONS:
            raise ScenarioError(
                f"--set {key}: cannot change when re-estimating recorded loop data; only "
                f"{', '.join(s + '.*' for s in ESTIMATE_SECTIONS)} fields can"
            )
    return load_scenario(run_dir / "scenario.toml", [*overrides, f"estimation.method='{method}'"])


@single_threaded_blas()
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
    traj = read_table(run_dir / "trajectories.parquet")
    det = read_table(run_dir / "detectors.parquet")
    check_detectors_match(base, det, run_dir)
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
