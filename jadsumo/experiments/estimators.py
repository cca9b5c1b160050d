"""``jadsumo estimators``: the estimators compared on the same recorded loop data, over seeds.

For each seed the truth runs once (the base scenario at that seed without JAD, a run directory
``truth-s<seed>`` that is kept and reused when it is there with the same scenario); then every
estimator (``ekf``, ``enkf``, ``open-loop`` or any ``estimation.method``) from every initial
parameter set (:data:`INITIAL`: the scenario's own, the paper's under- and overestimation)
re-estimates its ``detectors.parquet`` through the same path as ``jadsumo estimate``
(:class:`~jadsumo.estimation.periodic.PeriodicEstimation`, one period at a time). Scores per
(seed, initial, method):

* ``density_rmse_veh_km`` and ``density_rmse_congested_veh_km``: against the Edie densities of
  the truth's trajectories (:func:`jadsumo.analysis.estimation_scores.estimation_products`);
  ``density_within_2sd_congested``: how often the congested cells' true density lies within
  the estimator's own ±2 sd (0.954 for a consistent filter); ``innovation_nis``: the mean
  normalised innovation squared per measurement (1 for a consistent filter; the EKF only);
* ``v_fr_error_mps``, ``rho_cr_nor_error_veh_km``, ``rho_cr_sag_error_veh_km``: the final θ
  minus the fundamental diagram the loops show (``fd_true``, the runs' reference; ρ_cr,sag is
  NaN when the sag never broke down);
* ``prediction_rmse_veh_km``: from every analysis, the CTM run ahead :data:`PREDICTION_S` with
  the estimate and a persistent inflow (the controller's prediction,
  :func:`~jadsumo.control.forecast.predict_states`) against the true densities then;
* ``cost_ms_per_period``: the wall time of one period's forecasts and analysis (the
  prediction not included), with BLAS at one thread (:mod:`jadsumo.threads`).

The summary has the mean and the 95 % Student-t interval over seeds of each score
(:func:`~jadsumo.analysis.replication.mean_interval`), per initial set and method.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any, cast

import numpy as np
import pandas as pd

from jadsumo.analysis.estimation_scores import cell_densities, estimation_products
from jadsumo.analysis.replication import format_interval, mean_interval
from jadsumo.control.forecast import predict_states
from jadsumo.estimation.periodic import PeriodicEstimation
from jadsumo.experiments.run import estimate_scenario, kept_result, run_scenario
from jadsumo.experiments.start_method import worker_context
from jadsumo.rundir import claim_collection_dir, read_table, write_atomic, write_parquet
from jadsumo.scenario.errors import ScenarioError
from jadsumo.scenario.loading import load_scenario
from jadsumo.threads import single_threaded_blas
from jadsumo.units import si_to_veh_km

__all__ = [
    "INITIAL",
    "METHODS",
    "PREDICTION_S",
    "SCORES",
    "compare_estimators",
    "estimators_markdown",
    "score_truths",
    "summary",
    "write_comparison",
]

METHODS = ("ekf", "enkf", "open-loop")
INITIAL: dict[str, list[str]] = {
    "proper": [],
    "ue": ["ctm.v_fr_mps=30.0", "ctm.rho_cr_nor_veh_km=23.0", "ctm.rho_cr_sag_veh_km=18.0"],
    "oe": ["ctm.v_fr_mps=24.0", "ctm.rho_cr_nor_veh_km=26.0", "ctm.rho_cr_sag_veh_km=15.0"],
}
"""The initial parameter sets: the scenario's, and the paper's UE and OE cases."""
PREDICTION_S = 600.0
"""How far ahead the prediction error is taken [s]."""
SCORES = {
    "density_rmse_veh_km": "density RMSE [veh/km]",
    "density_rmse_congested_veh_km": "congested RMSE [veh/km]",
    "density_within_2sd_congested": "congested within ±2 sd",
    "innovation_nis": "NIS per measurement",
    "v_fr_error_mps": "v_fr error [m/s]",
    "rho_cr_nor_error_veh_km": "ρ_cr,nor error [veh/km]",
    "rho_cr_sag_error_veh_km": "ρ_cr,sag error [veh/km]",
    "prediction_rmse_veh_km": f"{PREDICTION_S / 60:g}-min prediction RMSE [veh/km]",
    "cost_ms_per_period": "cost [ms/period]",
}
"""The scores of a row and their column titles in the summary."""


def truth_run(base: str, seed: int, out: Path) -> Path:
    """The truth of ``base`` at ``seed`` without JAD in ``out/truth-s<seed>`` (kept if there)."""
    scenario = load_scenario(base, [f"seed={seed}", "jad.enabled=false", "jad.abv=false"])
    run_dir = out / f"truth-s{seed}"
    if kept_result(run_dir, "run", scenario) is None:
        run_scenario(scenario, run_dir, progress=False, force=True)
    return run_dir


@single_threaded_blas()
def _score(run_dir: Path, method: str, initial: str, overrides: Sequence[str]) -> dict[str, Any]:
    """One estimator from one initial set on a truth run's loop data (see the module doc)."""
    scenario = estimate_scenario(run_dir, method, [*overrides, *INITIAL[initial]])
    traj = read_table(run_dir / "trajectories.parquet")
    det = read_table(run_dir / "detectors.parquet").sort_values(["t_s", "pos_m"])
    est = PeriodicEstimation(scenario)
    steps = round(PREDICTION_S / scenario.ctm.step_s)
    wall, ahead = 0.0, []
    for t_key, g in det.groupby("t_s", sort=True):
        t = float(cast(float, t_key))
        t0 = time.perf_counter()
        est.period(t, g["flow_veh_h"].to_numpy(), g["occupancy_pct"].to_numpy())
        wall += time.perf_counter() - t0
        e = est.estimator
        rho = predict_states(e.densities, e.theta, est.grid, est.last_inflow_vps, steps)[-1]
        ahead.append((t + PREDICTION_S, rho))
    _, _, metrics = estimation_products(est, traj, det)
    fd = metrics["fd_true"]
    assert isinstance(fd, dict)
    row: dict[str, Any] = {
        "initial": initial,
        "method": method,
        "density_rmse_veh_km": metrics["density_rmse_veh_km"],
        "density_rmse_congested_veh_km": metrics["density_rmse_congested_veh_km"],
        "density_within_2sd_congested": metrics["density_within_2sd_congested"],
        "innovation_nis": metrics["innovation_nis"],
    }
    for name, final in (("v_fr", "v_fr_final_mps"), ("rho_cr_nor", "rho_cr_nor_final_veh_km"),
                        ("rho_cr_sag", "rho_cr_sag_final_veh_km")):  # fmt: skip
        unit = "mps" if name == "v_fr" else "veh_km"
        ref, got = fd[final.replace("_final", "")], metrics[final]
        row[f"{name}_error_{unit}"] = np.nan if ref is None or got is None else got - ref
    ahead = [(t, r) for t, r in ahead if t <= scenario.duration_s + 1e-9]
    if ahead:
        times = np.array([t for t, _ in ahead])
        true = cell_densities(traj, times, est.grid.cell_m, est.grid.n_cells, scenario.ctm.step_s)
        err = si_to_veh_km(np.array([r for _, r in ahead]) - true)
        row["prediction_rmse_veh_km"] = float(np.sqrt(np.mean(err**2)))
    row["cost_ms_per_period"] = 1e3 * wall / max(len(est.records), 1)
    return row


def _seed_rows(
    seed: int, run_dir: Path, methods: Sequence[str], initial: Sequence[str],
    overrides: Sequence[str],
) -> list[dict[str, Any]]:  # fmt: skip
    """Every method from every initial set on one seed's truth run."""
    return [
        {"seed": seed, **_score(run_dir, method, init, overrides)}
        for init in initial
        for method in methods
    ]


def score_truths(
    truths: Mapping[int, Path],
    *,
    methods: Sequence[str] = METHODS,
    initial: Sequence[str] = tuple(INITIAL),
    overrides: Sequence[str] = (),
    jobs: int = 1,
    log: Any = print,
) -> pd.DataFrame:
    """The per-seed table (one row per seed, initial set and method) on the truth runs
    ``truths`` (seed → run directory), ``jobs`` seeds at a time, each in a process of its own
    (:func:`~jadsumo.experiments.start_method.worker_context`); rows in the order of
    ``truths``."""
    args = (methods, initial, overrides)
    done: dict[int, list[dict[str, Any]]] = {}
    if jobs > 1 and len(truths) > 1:
        with ProcessPoolExecutor(min(jobs, len(truths)), mp_context=worker_context()) as pool:
            futures = {pool.submit(_seed_rows, s, path, *args): s for s, path in truths.items()}
            for future in as_completed(futures):
                done[futures[future]] = future.result()
                _log_seed(log, futures[future], done[futures[future]])
    else:
        for seed, path in truths.items():
            done[seed] = _seed_rows(seed, path, *args)
            _log_seed(log, seed, done[seed])
    return pd.DataFrame([row for seed in truths for row in done[seed]])


def _log_seed(log: Any, seed: int, rows: list[dict[str, Any]]) -> None:
    for row in rows:
        log(
            f"seed {seed} {row['initial']:6s} {row['method']:9s} RMSE "
            f"{row['density_rmse_veh_km']:.2f} veh/km, {row['cost_ms_per_period']:.1f} ms/period"
        )


def write_comparison(table: pd.DataFrame, out: Path, base: str) -> None:
    """``out/estimators.csv``, ``.parquet`` and ``.md`` (:func:`summary`)."""
    table.to_csv(out / "estimators.csv", index=False)
    write_parquet(table, out / "estimators.parquet")
    write_atomic(out / "estimators.md", summary(table, base).encode("utf-8"))


def compare_estimators(
    seeds: Sequence[int],
    out: Path,
    *,
    base: str = "ci-breakdown",
    methods: Sequence[str] = METHODS,
    initial: Sequence[str] = tuple(INITIAL),
    overrides: Sequence[str] = (),
    jobs: int = 1,
    log: Any = print,
) -> pd.DataFrame:
    """Every method from every initial set on each seed's truth (``out/truth-s<seed>``, kept
    when there); writes :func:`write_comparison`'s files into ``out``, a jadsumo
    ``estimators`` directory (new, empty or one already: refused otherwise, before anything
    runs), and returns the per-seed table. ``overrides`` (``estimation.*``, ``ctm.*``
    fields) apply to every estimate, before the initial set's."""
    for init in initial:
        if init not in INITIAL:
            raise ScenarioError(f"--initial {init!r}: must be one of {', '.join(INITIAL)}")
    for method in methods:  # a bad name fails here, before any truth runs
        load_scenario(base, [*overrides, f"estimation.method='{method}'"])
    claim_collection_dir(out, "estimators")
    truths = {}
    for seed in seeds:
        t0 = time.perf_counter()
        truths[seed] = truth_run(base, seed, out)
        log(f"seed {seed}: truth in {truths[seed]} ({time.perf_counter() - t0:.0f} s)")
    table = score_truths(
        truths, methods=methods, initial=initial, overrides=overrides, jobs=jobs, log=log
    )
    write_comparison(table, out, base)
    return table


def estimators_markdown(table: pd.DataFrame, base: str) -> str:
    """The RESULTS.md section: what was compared, the table of :func:`summary`, and per
    initial set the estimator with the lowest mean density RMSE and 10-min prediction RMSE."""
    lines = [
        "## Estimators compared: EKF, EnKF and the open loop",
        "",
        "Every estimator re-estimates the loop data recorded in each seed's no-JAD run (the "
        "path of `jadsumo estimate`), from the proper and the paper's UE and OE initial "
        "parameters. Density RMSE against the truth's Edie densities (all cells, and the "
        "congested ones); final parameters minus the fundamental diagram the loops show; "
        f"the RMSE of the {PREDICTION_S / 60:g}-min prediction from every analysis (the CTM run "
        "ahead with the estimate, as the controller does); wall time per 60-s period "
        "(forecasts and analysis, BLAS at one thread; it depends on the machine's load).",
        "",
        summary(table, base).rstrip(),
        "",
    ]
    for init, g in table.groupby("initial", sort=False):
        means = g.groupby("method", sort=False)[
            ["density_rmse_veh_km", "prediction_rmse_veh_km"]
        ].mean()
        d, p = means["density_rmse_veh_km"], means["prediction_rmse_veh_km"]
        lines.append(
            f"- From the {init} parameters: lowest density RMSE {d.idxmin()} ({d.min():.2f} "
            f"veh/km), lowest prediction RMSE {p.idxmin()} ({p.min():.2f} veh/km)."
        )
    return "\n".join(lines) + "\n"


def summary(table: pd.DataFrame, base: str = "ci-breakdown") -> str:
    """The markdown table: per initial set and method, each score's mean and 95 % interval
    over the seeds."""
    seeds = sorted(set(table["seed"]))
    head = ["initial", "method", *SCORES.values()]
    lines = [
        f"{base}, seeds {', '.join(map(str, seeds))}: mean [95 % interval] over the seeds "
        "(n: the seeds with a value, where not all).",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for (init, method), g in table.groupby(["initial", "method"], sort=False):
        cells = []
        for col in SCORES:
            iv = mean_interval(g[col].tolist() if col in g else [])
            d = 1 if col == "cost_ms_per_period" else 2
            if not iv.has_interval:
                cells.append(format_interval(iv, digits=d).lstrip("+"))
                continue
            n = "" if iv.n == len(seeds) else f" (n = {iv.n})"
            cells.append(f"{iv.mean:.{d}f} [{iv.low:.{d}f}, {iv.high:.{d}f}]{n}")
        lines.append(f"| {init} | {method} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
