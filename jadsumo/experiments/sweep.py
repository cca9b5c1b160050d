"""Sweeps: a grid of scenarios, their shared no-JAD twins, execution with resume, a summary.

A grid file (TOML)::

    base = "paper-proper-da"          # a preset or a scenario file (relative to this file)
    set = ["duration_s=3600.0"]       # optional: overrides applied to every case
    [grid]                            # the cartesian product of these lists ...
    "ctm.v_fr_mps" = [24.0, 27.0, 30.0]
    seed = [1, 2]
    # ... or an explicit list of cases instead of [grid]:
    # [[cases]]
    # name = "ue"                     # optional
    # "ctm.v_fr_mps" = 30.0

Every case is resolved and validated before anything runs, so a bad grid writes nothing. A JAD
case is scored against a no-JAD twin (same truth, the AbV driving by IDM+); cases whose truths
are identical share one twin, run once: the truth does not depend on the estimator, the CTM, the
loops' noise and faults or the controller's settings (``truth_key``). A case that is itself a
no-JAD run of the same truth serves as the twin.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import socket
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pandas as pd

from jadsumo.experiments.executors import Executor, by_name
from jadsumo.experiments.grid import Plan, SweepError
from jadsumo.experiments.start_method import process_map
from jadsumo.experiments.worker import CHECKPOINTS, Result, Run
from jadsumo.rundir import (
    OutputRefused,
    claim_collection_dir,
    claim_output,
    pid_alive,
    write_atomic,
)
from jadsumo.scenario.errors import ScenarioError
from jadsumo.scenario.loading import first_difference, load_scenario

#: the metrics.json keys copied into a sweep's summary (when the run has them)
SUMMARY_METRICS = (
    "att_s",
    "afc_ml",
    "n_vehicles",
    "tts_veh_h",
    "delay_veh_h",
    "tts_total_veh_h",
    "delay_total_veh_h",
    "abv_travel_time_s",
    "abv_stops",
    "abv_fuel_ml",
    "density_rmse_veh_km",
    "density_rmse_congested_veh_km",
    "density_within_2sd",
    "density_within_2sd_congested",
    "innovation_nis",
    "v_fr_final_mps",
    "rho_cr_nor_final_veh_km",
    "rho_cr_sag_final_veh_km",
    "wall_s",
)
#: what jad_metrics adds for a JAD case, scored against its twin
JAD_METRICS = (
    "outcome",
    "arrival_error_s",
    "t_ep_true_s",
    "t_ep_final_s",
    "controller_engaged",
    "abv_min_speed_mps",
    "abv_min_speed_nj_mps",
    "plan_error_s",
    "abv_held_up_s",
    "delta_att_s",
    "delta_afc_ml",
    "delta_att_vehicles",
    "delta_tts_veh_h",
    "delta_delay_total_veh_h",
    "abv_travel_time_nj_s",
    "abv_stops_nj",
    "delay_j_veh_h",
    "delay_nj_veh_h",
    "delay_reduction_pct",
    "accel_j_veh_h",
    "accel_nj_veh_h",
    "n_abvs",
    "n_abv_proper",
    "n_abv_under",
    "n_abv_over",
    "n_abv_no_jam",
)


# --------------------------------------------------------------------------- running


def broken_run(run_dir: Path) -> str | None:
    """Why the run directory ``run_dir`` (which has a ``metrics.json``) cannot be used, or None
    when it is complete: ``metrics.json`` must be a JSON object, ``scenario.toml`` a valid
    scenario. A broken run is reported by name and run again; the others are kept."""
    try:
        m = json.loads((run_dir / "metrics.json").read_text("utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        return f"metrics.json: not valid JSON ({type(exc).__name__})"
    if not isinstance(m, dict):
        return f"metrics.json: expected a JSON object, found {type(m).__name__}"
    try:
        load_scenario(run_dir / "scenario.toml")
    except ScenarioError as exc:
        return str(exc)
    return None


def _complete(run_dir: Path) -> bool:
    return (run_dir / "metrics.json").is_file() and broken_run(run_dir) is None


def check_out_dir(out_dir: Path, runs: tuple[Run, ...]) -> None:
    """Refuse a folder that is not a sweep directory (the user's own files, a run), and one
    whose complete runs were made from other scenarios. Raises before anything is written."""
    try:
        claim_output(out_dir, "sweep", replace=True)
    except OutputRefused as exc:
        raise SweepError(str(exc)) from None
    for run in runs:
        done = out_dir / run.name
        if not _complete(done):
            continue
        old = load_scenario(done / "scenario.toml").to_dict()
        new = run.scenario.to_dict()
        diff = first_difference(old, new)
        if diff is not None:
            raise SweepError(
                f"--out {str(out_dir)!r}: run {run.name!r} exists with a different scenario "
                f"({diff}); use another --out or remove that run directory"
            )


LOCK_NAME = ".sweep.lock"


@contextmanager
def sweep_lock(out_dir: Path) -> Iterator[None]:
    """One sweep at a time per folder: ``out_dir/.sweep.lock`` holds the host and pid.

    A lock left by a process that no longer runs on this host is taken over; a live one (or one
    from another host, whose process cannot be checked) is refused with :class:`SweepError`.
    """
    lock = out_dir / LOCK_NAME
    me = f"{socket.gethostname()} {os.getpid()}"
    for _ in range(2):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            try:
                host, pid = lock.read_text("utf-8").split()
                int(pid)
            except (OSError, UnicodeDecodeError, ValueError):
                raise SweepError(
                    f"--out {str(out_dir)!r}: {LOCK_NAME} there is unreadable (not 'HOST PID'); "
                    "remove it if no sweep is writing into that folder"
                ) from None
            stale = host == socket.gethostname() and not pid_alive(int(pid))
            if not stale:
                raise SweepError(
                    f"--out {str(out_dir)!r}: another sweep is writing into it (pid {pid} on "
                    f"{host}); wait for it, or remove {LOCK_NAME} there if that process is gone"
                ) from None
            lock.unlink(missing_ok=True)
            continue
        with os.fdopen(fd, "w") as f:
            f.write(me + "\n")
        break
    try:
        yield
    finally:
        lock.unlink(missing_ok=True)


def execute(p: Plan, out_dir: Path, executor: Executor, progress: bool = True) -> list[Result]:
    """Run what is not complete yet; complete runs are reported as skipped, not run.

    Holds :func:`sweep_lock` on ``out_dir`` while it runs, so two sweeps cannot write into
    the same folder at once.
    """
    check_out_dir(out_dir, p.runs)
    broken = {
        r.name: why
        for r in p.runs
        if (out_dir / r.name / "metrics.json").is_file()
        and (why := broken_run(out_dir / r.name)) is not None
    }
    todo = [
        dataclasses.replace(r, replace=True) if r.name in broken else r
        for r in p.runs
        if r.name in broken or not (out_dir / r.name / "metrics.json").is_file()
    ]
    names = {r.name for r in todo}
    skipped = [
        {"case": r.name, "status": "skipped (complete)"} for r in p.runs if r.name not in names
    ]
    results: list[Result] = []
    if todo:
        claim_collection_dir(out_dir)
        with sweep_lock(out_dir):
            results = executor.map(todo, out_dir, progress)
            # kept if the sweep stops halfway (a resumed one starts from them), not after
            shutil.rmtree(out_dir / CHECKPOINTS, ignore_errors=True)
    for r in results:
        if r["case"] in broken:
            r["status"] = f"{r['status']} (was broken: {broken[r['case']]})"
    return by_name([*skipped, *results])


def _scores(out_dir: Path, p: Plan, jobs: int) -> dict[str, dict[str, Any]]:
    """:func:`~jadsumo.analysis.outcome.jad_metrics` of every complete case against its
    complete shared twin, ``jobs`` at a time."""
    from jadsumo.analysis.outcome import jad_metrics

    pairs = [
        (c.name, c.scenario, out_dir / c.name, out_dir / p.twin_of[c.name])
        for c in p.cases
        if c.name in p.twin_of
        and _complete(out_dir / c.name)
        and _complete(out_dir / p.twin_of[c.name])
    ]
    scored = process_map(jad_metrics, *zip(*(x[1:] for x in pairs), strict=True), jobs=jobs)
    return {x[0]: j for x, j in zip(pairs, scored, strict=True)}


def summarise(
    out_dir: Path, p: Plan, results: list[Result] | None = None, jobs: int = 1
) -> pd.DataFrame:
    """One row per case: its name, ``base_case`` (the case it replicates at its seed, else its
    own name), ``seed``, grid values, status, metrics (with ``sag_discharge_veh_h``, the
    queue discharge its loops show downstream of the sag) and (JAD cases) the scored
    outcome and ``twin_sag_discharge_veh_h``, the twin's; the JAD cases are scored against
    their shared twins ``jobs`` at a time."""
    scores = _scores(out_dir, p, jobs)
    status = {r["case"]: r for r in results or []}
    rows = []
    for c in p.cases:
        run = out_dir / c.name
        row: dict[str, Any] = {"case": c.name, "base_case": c.base_case or c.name}
        row["seed"] = c.scenario.seed
        row.update(dict(c.values))
        row["jad"] = c.scenario.jad.enabled
        row["da"] = c.scenario.estimation.method != "open-loop"  # any other estimator assimilates
        own = c.scenario.jad.enabled and c.scenario.jad.twin  # the oracle's, inside its run
        row["twin"] = p.twin_of.get(c.name, f"{c.name}/twin" if own else None)
        row["v_fr_ini_mps"] = c.scenario.ctm.v_fr_mps
        row["rho_cr_nor_ini_veh_km"] = c.scenario.ctm.rho_cr_nor_veh_km
        row["rho_cr_sag_ini_veh_km"] = c.scenario.ctm.rho_cr_sag_veh_km
        r = status.get(c.name, {})
        complete = _complete(run)
        row["status"] = "complete" if complete else r.get("status", "missing")
        row["error"] = r.get("error")
        if complete:
            m = json.loads((run / "metrics.json").read_text())
            row.update({k: m.get(k) for k in SUMMARY_METRICS})
            # the queue discharge the run's loops show downstream of the sag (None: no breakdown)
            row["sag_discharge_veh_h"] = (m.get("fd_true") or {}).get("sag_discharge_veh_h")
            twin = p.twin_of.get(c.name)
            if twin is not None and c.name in scores:
                row.update({k: scores[c.name].get(k) for k in JAD_METRICS})
                fd = json.loads((out_dir / twin / "metrics.json").read_text()).get("fd_true")
                row["twin_sag_discharge_veh_h"] = (fd or {}).get("sag_discharge_veh_h")
            elif c.scenario.jad.enabled:  # scored against its own twin (the oracle's)
                row.update({k: m.get(k) for k in JAD_METRICS})
        rows.append(row)
    return pd.DataFrame(rows)


def write_summary(out_dir: Path, summary: pd.DataFrame, results: list[Result]) -> None:
    """``summary.csv``, ``summary.parquet`` and ``runs.json`` (each run's status and error)."""
    import io

    write_atomic(out_dir / "summary.csv", summary.to_csv(index=False).encode())
    buf = io.BytesIO()
    summary.to_parquet(buf, index=False)
    write_atomic(out_dir / "summary.parquet", buf.getvalue())
    slim = [{k: v for k, v in r.items() if k != "traceback"} for r in results]
    write_atomic(out_dir / "runs.json", (json.dumps(slim, indent=2) + "\n").encode())
