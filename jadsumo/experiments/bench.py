"""``jadsumo bench``: the truth generator against plain SUMO on the same traffic, side by side.

For every truth step the same network, routes (same demand, seed and horizon) are run, each
row with the vType of its own SUMO step (``stepping``, :func:`jadsumo.sim.network.vtype_xml`)

* (a) ``plain``: the ``sumo`` binary at that step, SUMO's own IDM drives every vehicle
  (``stepping`` = step, so one IDM iteration per step); loops as in a run;
* (b) ``jadsumo``: the co-simulation with the IDM+ truth imposed through libsumo, recording
  trajectories as a run does; when SUMO's step (``--sumo-step``, 0.1 s) is a whole multiple of
  the truth step, sub-stepped: SUMO at its step, the truth's steps in between;
* (c) ``idm``: the full-step harness with ``driver.model = "idm"``, the same law as (a), so the
  same traffic vehicle for vehicle; its ratio isolates the harness's cost;
* sub-stepped truth steps only: (d) ``jadsumo_full_step``, the same truth with SUMO at the truth
  step ((c) and (d) are skipped with ``full_step=False``), and (e) ``plain_sumo_step``, plain
  SUMO at SUMO's step (as (a) of a bench at that step).

Runs alternate a, b, c, d, e, a, b, … so that drifts in machine load hit all alike. Ratios are
wall-time ratios of runs of the same repetition: ``ratio`` (b)/(a), ``ratio_sumo_step`` (b)/(e)
(or (b)/(a) when not sub-stepped), ``ratio_full_step`` (d)/(a); vehicle-steps per second are
reported too (IDM+ traffic jams at the sag, so (b) has more vehicle-steps than (a)). Each
jadsumo run's time split (:class:`jadsumo.sim.stats.Timings`, as shares of its wall time) is
that of its median repetition.
"""

from __future__ import annotations

import statistics
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from jadsumo.experiments.bench_prefix import bench_prefix, format_prefix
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


def _modes(
    base: Scenario, step_s: float, duration_s: float, sumo_step_s: float
) -> tuple[Scenario, Scenario | None]:
    """The full-step scenario at ``step_s`` and, when SUMO's step ``sumo_step_s`` is a whole
    multiple > 1 of it, the sub-stepped one (None otherwise)."""
    full = base.replace({"driver.step_s": step_s, "duration_s": duration_s, "sumo.step_s": 0.0})
    sub = round(sumo_step_s / step_s)
    if sub < 2 or abs(sub * step_s - sumo_step_s) > 1e-9:
        return full, None
    return full, full.replace({"sumo.step_s": sumo_step_s})


def _ratios(rows: dict[str, list[tuple[float, float]]], num: str, den: str) -> dict | None:
    """Wall ratio num/den per repetition, summarised (None if either is missing)."""
    if not rows.get(num) or not rows.get(den):
        return None
    return _summary([b[0] / a[0] for a, b in zip(rows[den], rows[num], strict=True)])


def _split(timings: dict[str, float], wall: float) -> dict[str, float]:
    """Each part of the loop (:class:`jadsumo.sim.stats.Timings`) as a fraction of the wall
    time; ``other``: start, network loading and what no part counts."""
    parts = ("sumo_step", "model", "loops", "set_speed", "bookkeeping", "sample")
    out = {k: round(timings[k] / wall, 4) for k in parts}
    out["other"] = round(1.0 - sum(out.values()), 4)
    for k in ("kernel", "estimation", "control"):
        out[k] = round(timings[k] / wall, 4)
    return out


def bench_step(
    base: Scenario,
    step_s: float,
    duration_s: float,
    repeat: int,
    sumo_step_s: float = 0.1,
    full_step: bool = True,
    prefix_repeat: int = 0,
) -> dict[str, Any]:
    """Benchmark one truth step; see the module docstring. When SUMO's step ``sumo_step_s`` is
    a whole multiple of ``step_s``, ``jadsumo`` is the sub-stepped mode (SUMO at
    ``sumo_step_s``), ``jadsumo_full_step`` the full-step one (unless ``full_step`` is False;
    the IDM-law harness is full-step too and skipped with it) and ``plain_sumo_step`` plain
    SUMO at ``sumo_step_s``."""
    full, sub = _modes(base, step_s, duration_s, sumo_step_s)
    scen = sub or full
    with tempfile.TemporaryDirectory(prefix="jadsumo-bench-") as tmp:
        files = build_network(full, Path(tmp))
        command = sumo_command(full, files.net, files.routes, files.loops)
        plain_sub = None
        if sub is not None:  # plain SUMO as in the bench at that step (idmStepping = its step)
            at = full.replace({"driver.step_s": sumo_step_s})
            plain_sub = sumo_command(at, *_paths(build_network(at, Path(tmp) / "sumo-step")))
        # each jadsumo row on the network of its own scenario: the vType's ``stepping`` is
        # SUMO's step, so the sub-stepped row's SUMO IDM iterates once per SUMO step as in a run
        files_sub = build_network(sub, Path(tmp) / "sub-stepped") if sub is not None else files
        runs: list[tuple[str, Scenario, Any]] = [("jadsumo", scen, files_sub)]
        if sub is None or full_step:
            runs.append(("idm", full.replace({"driver.model": "idm"}), files))
        if sub is not None and full_step:
            runs.append(("jadsumo_full_step", full, files))
        for _, s, f in runs:  # untimed: numba's first calls (its cache load) and SUMO's start
            warm = s.replace({"duration_s": s.detectors.period_s})
            simulate(warm, f, sumo_command(warm, *_paths(f)), progress=False)
        rows: dict[str, list[tuple[float, float]]] = {"plain": []}
        timings: dict[str, list[tuple[float, dict]]] = {}
        for _ in range(repeat):
            rows["plain"].append((_plain_sumo(command), np.nan))
            for key, s, f in runs:
                wall, vs, tm = _harness(s, f, sumo_command(s, *_paths(f)))
                rows.setdefault(key, []).append((wall, vs))
                timings.setdefault(key, []).append((wall, tm))
            if plain_sub is not None:
                rows.setdefault("plain_sumo_step", []).append((_plain_sumo(plain_sub), np.nan))
    # the IDM-law harness drives the same traffic as plain SUMO vehicle for vehicle
    # (tests/sim/test_clock.py), so its exact count is plain SUMO's too
    per_vs = None
    if "idm" in rows:
        rows["plain"] = [(w, b[1]) for (w, _), b in zip(rows["plain"], rows["idm"], strict=True)]
        pairs = zip(rows["plain"], rows["jadsumo"], strict=True)
        per_vs = _summary([(b[0] / b[1]) / (a[0] / a[1]) for a, b in pairs])

    def vsps(key: str) -> dict[str, float] | None:
        if any(np.isnan(vs) for _, vs in rows[key]):
            return None
        return _summary([vs / w for w, vs in rows[key]])

    ratio = _ratios(rows, "jadsumo", "plain")
    out = {
        "step_s": step_s,
        "sumo_step_s": scen.sumo_step_s,
        "mode": "full-step" if sub is None else "sub-stepped",
        "duration_s": duration_s,
        "repeat": repeat,
        "wall_s": {k: _summary([w for w, _ in v]) for k, v in rows.items()},
        "vehicle_steps": {k: v[0][1] for k, v in rows.items() if not np.isnan(v[0][1])},
        "vehicle_steps_per_s": {k: vsps(k) for k in rows},
        "ratio": ratio,
        "ratio_sumo_step": _ratios(rows, "jadsumo", "plain_sumo_step") if sub else ratio,
        "ratio_full_step": _ratios(rows, "jadsumo_full_step", "plain"),
        "ratio_idm_harness": _ratios(rows, "idm", "plain"),
        "ratio_per_vehicle_step": per_vs,
    }
    for key in ("jadsumo", "jadsumo_full_step"):
        if key in timings:  # the repetition of median wall time
            wall, tm = sorted(timings[key], key=lambda x: x[0])[len(timings[key]) // 2]
            out[f"{key}_timings_s"], out[f"{key}_time_split"] = tm, _split(tm, wall)
    return out


def _paths(files: Any) -> tuple[Path, Path, Path]:
    return files.net, files.routes, files.loops


def run_bench(
    base: Scenario,
    steps: list[float],
    duration_s: float,
    repeat: int,
    sweep_runs: int = 0,
    sweep_duration_s: float | None = None,
    sumo_step_s: float = 0.1,
    full_step: bool = True,
    prefix_repeat: int = 0,
) -> dict[str, Any]:
    """All truth steps; ``ratio_median`` is the median wall ratio jadsumo/plain SUMO at the
    same step, at the first truth step (the worst one over all steps is
    ``ratio_median_worst``), ``ratio_median_sumo_step`` the same against plain SUMO at SUMO's
    step ``sumo_step_s`` (sub-stepped truth steps; else the same as ``ratio_median``). With
    ``sweep_runs`` > 0 also the scaling of a sweep of that many runs from 1 to 2 workers, with
    ``prefix_repeat`` > 0 a JAD run from its twin (:mod:`jadsumo.experiments.bench_prefix`)."""
    from jadsumo.estimation.ekf import bench_estimator

    results = [bench_step(base, s, duration_s, repeat, sumo_step_s, full_step) for s in steps]
    report = {
        "scenario": base.name,
        "ratio_median": results[0]["ratio"]["median"],
        "ratio_median_sumo_step": results[0]["ratio_sumo_step"]["median"],
        "ratio_median_worst": max(r["ratio"]["median"] for r in results),
        "results": results,
        "estimator": bench_estimator(),
        "prediction": bench_prediction(),
    }
    if sweep_runs > 0:
        report["sweep"] = sweep_scaling(base, sweep_runs, sweep_duration_s or duration_s)
    if prefix_repeat > 0:
        report["prefix"] = bench_prefix(prefix_repeat)
    return report


def _fmt_ratio(name: str, r: dict | None) -> list[str]:
    if r is None:
        return []
    return [f"    {name:<20} min {r['min']:.3f}  median {r['median']:.3f}  max {r['max']:.3f}"]


def _fmt_split(split: dict[str, float] | None) -> list[str]:
    if not split:
        return []
    return ["      " + ", ".join(f"{k} {100 * v:.1f} %" for k, v in split.items())]


def format_report(report: dict[str, Any]) -> str:
    lines = [f"jadsumo bench on scenario {report['scenario']!r} (wall-time ratios, same traffic)"]
    labels = {
        "plain": "plain sumo (IDM)",
        "jadsumo": "jadsumo (IDM+ truth)",
        "idm": "jadsumo (IDM law)",
        "jadsumo_full_step": "jadsumo full-step",
        "plain_sumo_step": "plain sumo at SUMO's step",
    }
    for r in report["results"]:
        w, vs = r["wall_s"], r["vehicle_steps_per_s"]
        lines.append(
            f"  truth step {r['step_s']:g} s, SUMO step {r['sumo_step_s']:g} s ({r['mode']}), "
            f"{r['duration_s']:g} s simulated, {r['repeat']} repetitions"
        )
        for key, label in labels.items():
            if key in w:
                rate = f"   {vs[key]['median'] / 1e6:.2f} M veh-steps/s" if vs.get(key) else ""
                lines.append(f"    {label:<26} wall {w[key]['median']:8.2f} s{rate}")
        lines += _fmt_ratio("ratio jadsumo/plain", r["ratio"])
        if r["mode"] == "sub-stepped":
            lines += _fmt_ratio(f"ratio vs sumo@{r['sumo_step_s']:g}", r["ratio_sumo_step"])
        lines += _fmt_ratio("ratio full-step", r["ratio_full_step"])
        lines += _fmt_ratio("ratio per veh-step", r["ratio_per_vehicle_step"])
        lines += _fmt_ratio("ratio IDM harness", r["ratio_idm_harness"])
        lines.append("    where jadsumo's time goes (share of its wall time):")
        lines += _fmt_split(r.get("jadsumo_time_split"))
        if "jadsumo_full_step_time_split" in r:
            lines.append("    where jadsumo full-step's time goes:")
            lines += _fmt_split(r["jadsumo_full_step_time_split"])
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
    if report.get("prefix"):
        lines.append(format_prefix(report["prefix"]))
    lines.append(
        f"ratio_median = {report['ratio_median']:.3f}, "
        f"ratio_median_sumo_step = {report['ratio_median_sumo_step']:.3f}"
    )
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
    from jadsumo.experiments.executors import LocalExecutor
    from jadsumo.experiments.worker import Run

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
