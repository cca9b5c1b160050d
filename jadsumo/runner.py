"""One run: network, co-simulation, tables and metrics, into a run directory (all or nothing)."""

from __future__ import annotations

import math
import time
from importlib import metadata
from pathlib import Path
from typing import Any

import pandas as pd

from jadsumo import __version__
from jadsumo.assimilation import PeriodicEstimation, estimation_products
from jadsumo.cosim import simulate
from jadsumo.metrics import average_travel_time, insertion_delay
from jadsumo.network import build_network, demand_arrivals
from jadsumo.rundir import atomic_dir, write_json, write_parquet, write_toml
from jadsumo.scenario import Scenario, load_scenario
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


def run_scenario(scenario: Scenario, out: Path, *, progress: bool = True) -> dict[str, Any]:
    """Run ``scenario`` into the run directory ``out``; returns the metrics.

    The directory is written atomically: if anything fails, nothing is left behind.
    """
    wall0 = time.perf_counter()
    with atomic_dir(out) as tmp:
        files = build_network(scenario, tmp / "net")
        command = sumo_command(scenario, files.net, files.routes, files.loops)
        estimation = PeriodicEstimation(scenario)
        rec, stats, timings = simulate(
            scenario, files, command, progress=progress, estimation=estimation
        )
        travel = rec.travel_times()
        traj = rec.trajectory_table()
        det = rec.detector_table()
        estimates, params, est_metrics = estimation_products(estimation, traj, det)
        att, n_done = average_travel_time(travel)
        scheduled = pd.Series(
            demand_arrivals(scenario), index=[f"v{k:05d}" for k in range(files.n_vehicles)]
        )
        write_parquet(traj, tmp / "trajectories.parquet")
        write_parquet(det, tmp / "detectors.parquet")
        write_parquet(estimates, tmp / "estimates.parquet")
        write_parquet(params, tmp / "parameters.parquet")
        write_parquet(travel, tmp / "travel_times.parquet")
        doc = scenario.to_dict()
        doc["provenance"] = provenance(command, tmp)
        write_toml(doc, tmp / "scenario.toml")
        metrics: dict[str, Any] = {
            "att_s": None if math.isnan(att) else round(att, 6),
            "n_vehicles": n_done,
            "n_inserted": len(travel),
            "n_not_inserted": files.n_vehicles - len(travel),
            "max_insertion_delay_s": round(insertion_delay(travel, scheduled), 6),
            "collisions": stats.collisions,
            "sumo_collisions": stats.sumo_collisions,
            "safety_clips": stats.safety_clips,
            "vehicle_steps": stats.vehicle_steps,
            "speed_commands": stats.speed_commands,
            "max_sync_error_m": stats.max_sync_error_m,
            "max_sync_error_mps": stats.max_sync_error_mps,
            **est_metrics,
            "timings_s": timings.as_dict(),
            "wall_s": round(time.perf_counter() - wall0, 3),
        }
        write_json(metrics, tmp / "metrics.json")
    return metrics


def estimate_run(
    run_dir: Path, method: str, overrides: list[str], out: Path | None = None
) -> tuple[Path, dict[str, Any]]:
    """Re-run only the estimation over a finished run's recorded loop data.

    The run's resolved scenario with ``estimation.method = method`` and the overrides; the
    loop data are ``detectors.parquet`` exactly as fed during the run (noise included), so the
    same settings reproduce the run's own estimates. Writes ``estimates.parquet``,
    ``parameters.parquet``, ``scenario.toml`` and ``metrics.json`` into ``out`` (default
    ``RUN_DIR/estimate-<method>``), atomically.
    """
    base = load_scenario(run_dir / "scenario.toml", [*overrides, f"estimation.method='{method}'"])
    traj = pd.read_parquet(run_dir / "trajectories.parquet")
    det = pd.read_parquet(run_dir / "detectors.parquet")
    out = run_dir / f"estimate-{method}" if out is None else out
    wall0 = time.perf_counter()
    estimation = PeriodicEstimation(base)
    estimation.feed(det)
    estimates, params, metrics = estimation_products(estimation, traj, det)
    metrics["wall_s"] = round(time.perf_counter() - wall0, 3)
    with atomic_dir(out) as tmp:
        write_parquet(estimates, tmp / "estimates.parquet")
        write_parquet(params, tmp / "parameters.parquet")
        doc = base.to_dict()
        doc["provenance"] = {"jadsumo_version": __version__, "estimated_from": str(run_dir)}
        write_toml(doc, tmp / "scenario.toml")
        write_json(metrics, tmp / "metrics.json")
    return out, metrics
