"""``jadsumo bench``: the truth generator against plain SUMO on the same traffic, side by side.

For every step size the same network, routes (same demand, seed and horizon) are run

* (a) ``plain-sumo``: the ``sumo`` binary, SUMO's own IDM drives every vehicle (``stepping`` =
  step, so one IDM iteration per step); loops as in a run;
* (b) ``jadsumo``: the co-simulation with the IDM+ truth imposed through libsumo, recording
  trajectories as a run does;
* (c) ``jadsumo-idm``: the same harness with ``driver.model = "idm"`` — the same law as (a), so
  the same traffic vehicle for vehicle; its ratio isolates the harness's cost.

Runs alternate a, b, c, a, b, c, … so that drifts in machine load hit all three alike. Ratios are
wall-time ratios of runs of the same repetition; vehicle-steps per second are reported too
(IDM+ traffic jams at the sag, so (b) has more vehicle-steps than (a)).
"""

from __future__ import annotations

import statistics
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from jadsumo.scenario.schema import Scenario
from jadsumo.sim.clock import simulate
from jadsumo.sim.network import build_network
from jadsumo.sim.sumo import sumo_command


def _plain_sumo(command: list[str]) -> float:
    """Wall time [s] of the plain ``sumo`` binary on ``command``."""
    i = command.index("--duration-log.disable")
    cmd = [*command[:i], *command[i + 2 :], "--duration-log.statistics", "true"]
    t0 = time.perf_counter()
    proc = subprocess.run(
        cmd,
        capture_output=True,
        text=True,
        check=False,
    )
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"plain sumo failed: {proc.stderr.strip()[-500:]}")
    return wall


def _harness(scenario: Scenario, files: Any, command: list[str]) -> tuple[float, float, dict]:
    t0 = time.perf_counter()
    _, stats, timings = simulate(scenario, files, command, progress=False)
    return time.perf_counter() - t0, float(stats.vehicle_steps), timings.as_dict()


def _summary(values: list[float]) -> dict[str, float]:
    return {
        "min": round(min(values), 4),
        "median": round(statistics.median(values), 4),
        "max": round(max(values), 4),
    }


def bench_step(base: Scenario, step_s: float, duration_s: float, repeat: int) -> dict[str, Any]:
    """Benchmark one step size; see the module docstring."""
    scen = base.replace({"driver.step_s": step_s, "duration_s": duration_s})
    scen_idm = scen.replace({"driver.model": "idm"})
    with tempfile.TemporaryDirectory(prefix="jadsumo-bench-") as tmp:
        files = build_network(scen, Path(tmp))
        command = sumo_command(scen, files.net, files.routes, files.loops)
        rows: dict[str, list[tuple[float, float]]] = {"plain": [], "jadsumo": [], "idm": []}
        timings: list[dict] = []
        for _ in range(repeat):
            wall_plain = _plain_sumo(command)
            wall, vs, tm = _harness(scen, files, command)
            rows["jadsumo"].append((wall, vs))
            timings.append(tm)
            wall, vs, _ = _harness(scen_idm, files, command)
            rows["idm"].append((wall, vs))
            # the IDM-law harness drives the same traffic as plain SUMO vehicle for vehicle
            # (tests/sim/test_clock.py), so its exact count is plain SUMO's too
            rows["plain"].append((wall_plain, vs))
    ratio = [b[0] / a[0] for a, b in zip(rows["plain"], rows["jadsumo"], strict=True)]
    ratio_idm = [b[0] / a[0] for a, b in zip(rows["plain"], rows["idm"], strict=True)]
    per_vs = [
        (b[0] / b[1]) / (a[0] / a[1]) for a, b in zip(rows["plain"], rows["jadsumo"], strict=True)
    ]

    def vsps(key: str) -> dict[str, float]:
        return _summary([vs / w for w, vs in rows[key]])

    return {
        "step_s": step_s,
        "duration_s": duration_s,
        "repeat": repeat,
        "wall_s": {k: _summary([w for w, _ in v]) for k, v in rows.items()},
        "vehicle_steps": {k: v[0][1] for k, v in rows.items()},
        "vehicle_steps_per_s": {k: vsps(k) for k in rows},
        "ratio": _summary(ratio),
        "ratio_idm_harness": _summary(ratio_idm),
        "ratio_per_vehicle_step": _summary(per_vs),
        "jadsumo_timings_s": timings[len(timings) // 2],
    }


def run_bench(
    base: Scenario,
    steps: list[float],
    duration_s: float,
    repeat: int,
    sweep_runs: int = 0,
    sweep_duration_s: float | None = None,
) -> dict[str, Any]:
    """All step sizes; ``ratio_median`` is the median wall ratio jadsumo/plain SUMO at the
    first step size (the worst one over all step sizes is ``ratio_median_worst``). With
    ``sweep_runs`` > 0 also the scaling of a sweep of that many runs from 1 to 2 workers."""
    from jadsumo.estimation.ekf import bench_estimator

    results = [bench_step(base, s, duration_s, repeat) for s in steps]
    report = {
        "scenario": base.name,
        "ratio_median": results[0]["ratio"]["median"],
        "ratio_median_worst": max(r["ratio"]["median"] for r in results),
        "results": results,
        "estimator": bench_estimator(),
        "prediction": bench_prediction(),
    }
    if sweep_runs > 0:
        report["sweep"] = sweep_scaling(base, sweep_runs, sweep_duration_s or duration_s)
    return report


def format_report(report: dict[str, Any]) -> str:
    lines = [f"jadsumo bench on scenario {report['scenario']!r} (wall-time ratios, same traffic)"]
    for r in report["results"]:
        w = r["wall_s"]
        vs = r["vehicle_steps_per_s"]
        lines += [
            f"  step {r['step_s']:g} s, {r['duration_s']:g} s simulated, {r['repeat']} repetitions",
            f"    plain sumo (IDM)     wall {w['plain']['median']:8.2f} s   "
            f"{vs['plain']['median'] / 1e6:.2f} M veh-steps/s",
            f"    jadsumo (IDM+ truth) wall {w['jadsumo']['median']:8.2f} s   "
            f"{vs['jadsumo']['median'] / 1e6:.2f} M veh-steps/s",
            f"    jadsumo (IDM law)    wall {w['idm']['median']:8.2f} s   "
            f"{vs['idm']['median'] / 1e6:.2f} M veh-steps/s",
            "    ratio jadsumo/plain  min {min:.3f}  median {median:.3f}  max {max:.3f}".format(
                **r["ratio"]
            ),
            "    ratio per veh-step   min {min:.3f}  median {median:.3f}  max {max:.3f}".format(
                **r["ratio_per_vehicle_step"]
            ),
            "    ratio IDM harness    min {min:.3f}  median {median:.3f}  max {max:.3f}".format(
                **r["ratio_idm_harness"]
            ),
            f"    where jadsumo's time goes [s]: {r['jadsumo_timings_s']}",
        ]
    e = report.get("estimator")
    if e:
        lines.append(
            f"  estimator (EKF, {e['n_cells']} cells + 3 parameters): forecast "
            f"{e['forecast_ms']:.3f} ms, analysis {e['analysis_ms']:.3f} ms, one "
            f"{e['forecasts_per_period']}-forecast period {e['period_ms']:.3f} ms "
            f"(dense F P F^T: {e['dense_period_ms']:.3f} ms)"
        )
    pr = report.get("prediction")
    if pr:
        lines.append(
            f"  JAD prediction (CTM {pr['horizon_s']:g} s ahead + shadow walk, "
            f"{pr['n_cells']} cells): {pr['prediction_ms']:.2f} ms per loop period"
        )
    sw = report.get("sweep")
    if sw:
        lines.append(
            f"  sweep of {sw['runs']} runs ({sw['duration_s']:g} s simulated each, seeds "
            f"1-{sw['runs']}), local backend: "
            + ", ".join(f"{j} worker(s) {w:.1f} s" for j, w in sw["wall_s"].items())
            + f"; speed-up 1 -> {max(sw['wall_s'], key=int)} workers {sw['speedup']:.2f}"
            f" (efficiency {sw['efficiency']:.2f})"
        )
    lines.append(f"ratio_median = {report['ratio_median']:.3f}")
    return "\n".join(lines)


def bench_prediction(n_cells: int = 100, horizon_s: float = 1800.0, repeat: int = 20) -> dict:
    """Median wall time [ms] of one JAD prediction: the CTM run forward ``horizon_s`` from a
    congested estimate (persistence inflow) plus the shadow walk to p_ep (eqs. 13-16), as the
    controller does after every analysis."""
    from jadsumo.control.forecast import predict_states
    from jadsumo.control.shadow import shadow_trajectory
    from jadsumo.estimation.ctm import CTMGrid, ctm_step
    from jadsumo.units import VEH_H, VEH_KM

    paper = (27.0, 23.0 * VEH_KM, 18.0 * VEH_KM)
    grid = CTMGrid(100.0, n_cells, 3.0, int(0.86 * n_cells), 142.9 * VEH_KM, paper)
    theta = np.array(paper)
    rho = np.zeros(n_cells)
    for _ in range(1200):  # 1 h of 2 000 veh/h: a queue at the sag
        rho = ctm_step(rho, theta, grid, 2000.0 * VEH_H)
    steps = round(horizon_s / grid.step_s)
    p_ep = grid.cell_m * n_cells * 0.89
    times, t_ep = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        states = predict_states(rho, theta, grid, 2000.0 * VEH_H, steps)
        t_ep = shadow_trajectory(0.4 * p_ep, 0.0, states, grid, theta, p_ep).t_ep_s
        times.append(time.perf_counter() - t0)
    return {
        "prediction_ms": round(1e3 * statistics.median(times), 3),
        "horizon_s": horizon_s,
        "n_cells": n_cells,
        "t_ep_s": t_ep,
    }


def sweep_scaling(
    base: Scenario, runs: int, duration_s: float, jobs: tuple[int, ...] = (1, 2)
) -> dict[str, Any]:
    """Wall time of the same small sweep (``runs`` seeds) on 1, 2, … local workers.

    Every job count runs the identical set of runs into its own temporary folder, so the
    speed-up is measured side by side in one call: wall(1 worker) / wall(N workers).
    """
    from jadsumo.experiments.executors import LocalExecutor, Run

    todo = [
        Run(f"seed-{k}", base.replace({"seed": k, "duration_s": duration_s, "name": f"seed-{k}"}))
        for k in range(1, runs + 1)
    ]
    wall: dict[str, float] = {}
    for j in jobs:
        with tempfile.TemporaryDirectory(prefix="jadsumo-bench-sweep-") as tmp:
            t0 = time.perf_counter()
            results = LocalExecutor(j).map(todo, Path(tmp), progress=False)
            wall[str(j)] = round(time.perf_counter() - t0, 2)
        failed = [r for r in results if r["status"] != "done"]
        if failed:
            raise RuntimeError(f"bench sweep: run {failed[0]['case']} failed: {failed[0]}")
    speedup = wall[str(jobs[0])] / wall[str(jobs[-1])]
    return {
        "runs": runs,
        "duration_s": duration_s,
        "wall_s": wall,
        "speedup": round(speedup, 3),
        "efficiency": round(speedup / (jobs[-1] / jobs[0]), 3),
    }
