"""What the commands write besides runs: a finished run's figures, and the paper set's summary,
figures (Figs. 5, 6 and the sensitivity chart) and ``RESULTS.md``."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import pandas as pd

from jadsumo.analysis.benefits import benefits_chart, sensitivity_chart
from jadsumo.analysis.plots import (
    density_comparison,
    jad_and_twin,
    loop_speed_heatmap,
    parameter_estimates,
    time_space_diagram,
)
from jadsumo.experiments.bounds import BOUND, bounds_markdown
from jadsumo.experiments.claims import ORACLE, BySeed
from jadsumo.experiments.estimators import estimators_markdown, score_truths, write_comparison
from jadsumo.experiments.grid import MAX_RUNS, Plan, SweepError, plan
from jadsumo.experiments.paper import (
    PAPER_BASELINE,
    PAPER_CASES,
    PAPER_SEEDS,
    SENSITIVITY,
    SENSITIVITY_SEED_COUNT,
    VARIANTS,
    Case,
    paper_cases,
    paper_summary,
    replicate,
    resolve,
    results_markdown,
    sensitivity_cases,
    variant_cases,
)
from jadsumo.experiments.plan_sources_section import (
    DA_CASES,
    plan_sources_markdown,
    plan_sources_table,
)
from jadsumo.experiments.robustness import robustness_cases, robustness_markdown, robustness_summary
from jadsumo.experiments.run import check_detectors_match
from jadsumo.experiments.sequential import SEQUENTIAL_CASES, sequential_markdown
from jadsumo.experiments.start_method import process_map
from jadsumo.experiments.sweep import summarise, write_summary
from jadsumo.experiments.targets import targets_markdown
from jadsumo.experiments.worker import Result
from jadsumo.rundir import (
    claim_collection_dir,
    read_metrics,
    read_table,
    save_figure,
    write_atomic,
)
from jadsumo.scenario.loading import load_scenario
from jadsumo.sim.network import loop_chainages

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def run_figures(run_dir: Path) -> dict[str, Figure]:
    """The figures of a finished run (``jadsumo plot``), by file name: the time-space diagram
    (with the predictions and the twin of a JAD run), the loop speeds and, when the run has
    estimates, densities and parameters against the truth."""
    scenario = load_scenario(run_dir / "scenario.toml")
    traj = read_table(run_dir / "trajectories.parquet")
    det = read_table(run_dir / "detectors.parquet")
    check_detectors_match(scenario, det, run_dir)
    pred_file = run_dir / "predictions.parquet"
    pred = read_table(pred_file) if pred_file.is_file() else None
    twin_file = run_dir / "twin" / "trajectories.parquet"
    twin = read_table(twin_file) if twin_file.is_file() else None
    figures = {
        "time_space.png": time_space_diagram(
            traj, scenario, loop_chainages(scenario), predictions=pred, twin_traj=twin
        ),
        "loop_speeds.png": loop_speed_heatmap(det, scenario),
    }
    if twin is not None and "is_abv" in traj:  # a JAD run: beside its twin
        figures["jad_and_twin.png"] = jad_and_twin(traj, twin, scenario, pred)
    if (run_dir / "estimates.parquet").is_file() and (run_dir / "parameters.parquet").is_file():
        est = read_table(run_dir / "estimates.parquet")
        par = read_table(run_dir / "parameters.parquet")
        metrics_file = run_dir / "metrics.json"
        truth = read_metrics(metrics_file).get("fd_true") if metrics_file.is_file() else None
        figures["densities.png"] = density_comparison(est, scenario)
        figures["parameters.png"] = parameter_estimates(par, scenario, truth)
    return figures


def paper_plan(
    sensitivity: str,
    robustness: bool,
    overrides: tuple[str, ...],
    seeds: tuple[int, ...] = PAPER_SEEDS,
    sensitivity_seeds: tuple[int, ...] | None = None,
    sequential: bool = False,
    variants: tuple[str, ...] = tuple(VARIANTS),
    oracle: bool = True,
) -> Plan:
    """The paper set: its named cases (and, with ``sequential``, the sequential cases of
    :data:`~jadsumo.experiments.sequential.SEQUENTIAL_CASES`) at every seed of ``seeds``, the
    sensitivity grid at
    ``sensitivity`` and (if ``robustness``) the robustness set at every seed of
    ``sensitivity_seeds`` (default: the first :data:`SENSITIVITY_SEED_COUNT` of ``seeds``);
    the DA cases again for each of ``variants`` (:data:`VARIANTS`, default all) and, with
    ``oracle``, the oracle's reference at every seed of ``seeds``; every case
    validated (raises on bad overrides, a ``seed=`` override, or more than
    :data:`MAX_RUNS` runs)."""
    if any(o.replace(" ", "").startswith("seed=") for o in overrides):
        raise SweepError(
            "--set seed=...: the paper's seeds are --seeds (e.g. --seeds 1-10) and "
            "--sensitivity-seeds, not --set"
        )
    sens_seeds = seeds[:SENSITIVITY_SEED_COUNT] if sensitivity_seeds is None else sensitivity_seeds
    extra = sensitivity_cases(sensitivity) + (robustness_cases(variants) if robustness else [])
    named = paper_cases(variants, oracle) + (
        [Case(c, c) for c in SEQUENTIAL_CASES] if sequential else []
    )
    total = len(named) * len(seeds) + len(extra) * len(sens_seeds) + 1
    if total > MAX_RUNS:
        raise SweepError(
            f"--seeds: the paper set would be {total} runs ({len(named)} cases × {len(seeds)} "
            f"seeds + {len(extra)} × {len(sens_seeds)} --sensitivity-seeds + {BOUND}), more than "
            f"{MAX_RUNS}; give fewer seeds"
        )
    bound = Case(BOUND, BOUND, (f"seed={seeds[0]}",))  # deterministic: any reporting seed
    specs = replicate(named, seeds) + replicate(extra, sens_seeds) + [bound]
    return plan(resolve(specs, overrides))


def _fig5(out: Path, p: Plan, named: pd.DataFrame, jobs: int) -> None:
    """Fig. 5 of each named case at the first seed (``fig5_<case>.png``), ``jobs`` at a time."""
    if named.empty:
        return
    first = int(named["seed"].iloc[0])
    todo = [
        (out / str(row.case), _twin_dir(out, p, str(row.case)), out / f"fig5_{row.base_case}.png")
        for row in named[named["seed"] == first].itertuples()
        if (out / str(row.case) / "metrics.json").is_file()
    ]
    process_map(draw_fig5, *zip(*todo, strict=True), jobs=jobs)


def draw_fig5(run: Path, twin: Path, dest: Path) -> None:
    """The time-space diagram of the run in ``run`` (its predicted shadows and its twin's
    uncontrolled AbV drawn over it) into ``dest``."""
    s = load_scenario(run / "scenario.toml")
    fig = time_space_diagram(
        pd.read_parquet(run / "trajectories.parquet"), s, loop_chainages(s),
        predictions=pd.read_parquet(run / "predictions.parquet"),
        twin_traj=pd.read_parquet(twin / "trajectories.parquet"),
    )  # fmt: skip
    save_figure(fig, dest, 120)


def _twin_dir(out: Path, p: Plan, case: str) -> Path:
    """A JAD case's twin: the shared one of the plan, or its own (the oracle's, in its run)."""
    return out / p.twin_of[case] if case in p.twin_of else out / case / "twin"


def _jad_and_twin(out: Path, p: Plan, seq: pd.DataFrame) -> None:
    """Each sequential case at the first seed beside its twin (``fig_<case>.png``)."""
    if seq.empty:
        return
    first = int(seq["seed"].iloc[0])
    for row in seq[seq["seed"] == first].itertuples():
        run = out / str(row.case)
        twin = _twin_dir(out, p, str(row.case))
        if not (run / "metrics.json").is_file() or not (twin / "metrics.json").is_file():
            continue
        fig = jad_and_twin(
            pd.read_parquet(run / "trajectories.parquet"),
            pd.read_parquet(twin / "trajectories.parquet"),
            load_scenario(run / "scenario.toml"),
            pd.read_parquet(run / "predictions.parquet"),
        )
        save_figure(fig, out / f"fig_{row.base_case}.png", 110)


def sensitivity_rows(
    sens: pd.DataFrame, named: pd.DataFrame, rho_cr_nor_levels: tuple[float, ...]
) -> pd.DataFrame:
    """The rows of the sensitivity chart: the grid's points (``sens``) and the paper's six JAD
    cases that are points of it (proper and UE), at the grid's seeds and ``ρ_cr,nor`` levels.
    The baseline, the oracle and the option variants share the proper point's initial
    parameters but are not points of the grid (drawn there, they would overprint it)."""
    six = [c for c in PAPER_CASES if c != ORACLE]
    cases = named[named["base_case"].isin(six) & named["seed"].isin(set(sens["seed"]))]
    rows = pd.concat([sens, cases])
    return rows[rows["rho_cr_nor_ini_veh_km"].isin(rho_cr_nor_levels)]


def _over_seeds(rows: pd.DataFrame) -> pd.DataFrame:
    """One row per case: the mean ΔATT over its seeds and its most frequent outcome."""

    def one(g: pd.DataFrame) -> pd.Series:
        first = g.iloc[0].copy()
        first["delta_att_s"] = pd.to_numeric(g["delta_att_s"], errors="coerce").mean()
        modes = g["outcome"].dropna().mode()
        first["outcome"] = modes.iloc[0] if len(modes) else None
        return first

    return pd.DataFrame([one(g) for _, g in rows.groupby("base_case", sort=False)])


def _estimator_section(out: Path, p: Plan, named: pd.DataFrame, jobs: int, log: Any) -> str:
    """EKF, EnKF and the open loop on the loop data of every seed's no-JAD twin of the named
    cases (:func:`~jadsumo.experiments.estimators.score_truths`), into ``out/estimators/``;
    the RESULTS.md section ("" when no twin is complete)."""
    twins: dict[int, Path] = {}
    for row in named.itertuples():
        name = p.twin_of.get(str(row.case))
        if name is not None and (out / name / "metrics.json").is_file():
            twins.setdefault(int(cast(int, row.seed)), out / name)
    if not twins:
        return ""
    log(f"estimators: EKF, EnKF and open loop on the loop data of {len(twins)} twins")
    table = score_truths(dict(sorted(twins.items())), jobs=jobs, log=lambda _line: None)
    dest = out / "estimators"
    claim_collection_dir(dest, "estimators")
    write_comparison(table, dest, PAPER_BASELINE)
    return estimators_markdown(table, PAPER_BASELINE)


def _plan_sources_section(out: Path, p: Plan, named: pd.DataFrame, jobs: int, log: Any) -> str:
    """Where the DA cases' plan errors come from (:mod:`jadsumo.experiments.plan_sources_section`),
    with ``out/plan_sources.csv``; "" when no DA run was dispatched."""
    pairs: dict[tuple[str, int], tuple[Path, Path]] = {}
    for row in named[named["base_case"].isin(DA_CASES)].itertuples():
        run, twin = out / str(row.case), _twin_dir(out, p, str(row.case))
        if (run / "predictions.parquet").is_file() and (twin / "metrics.json").is_file():
            pairs[(str(row.base_case), int(cast(int, row.seed)))] = (run, twin)
    if not pairs:
        return ""
    log(f"plan error: the predictions of {len(pairs)} DA runs replayed from their twins")
    table = plan_sources_table(pairs, jobs)
    write_atomic(out / "plan_sources.csv", table.to_csv(index=False).encode("utf-8"))
    return plan_sources_markdown(table)


def write_paper_report(
    out: Path,
    p: Plan,
    runs: list[Result],
    sensitivity: str,
    robustness: bool,
    *,
    estimators: bool = False,
    plan_sources: bool = True,
    jobs: int = 1,
    log: Any = print,
) -> Path:
    """The paper set's summary tables, figures and ``RESULTS.md`` in ``out``; returns the
    path of ``RESULTS.md``. The work after the runs goes ``jobs`` processes at a time: the
    scores against the twins, with ``plan_sources`` the DA runs' predictions replayed for where
    their plan errors come from, with ``estimators`` the estimators compared on the twins'
    loop data; each of the two adds its section to RESULTS.md."""
    every = summarise(out, p, runs, jobs)  # the twins and the bound's run too
    summary = paper_summary(every)
    write_summary(out, summary, runs)
    seq = summary[summary["base_case"].isin(SEQUENTIAL_CASES)]
    named = summary[summary["base_case"].str.startswith("paper-") & ~summary.index.isin(seq.index)]
    _fig5(out, p, named, jobs)
    _jad_and_twin(out, p, seq)
    save_figure(benefits_chart(named), out / "fig6_benefits.png", 150)
    sens = summary[summary["base_case"].str.startswith("sens-")]
    if len(sens):
        levels = SENSITIVITY[sensitivity]["ctm.rho_cr_nor_veh_km"]
        on_grid = _over_seeds(sensitivity_rows(sens, named, levels))
        save_figure(sensitivity_chart(on_grid), out / "fig_sensitivity.png", 130)
    sections: tuple[str, ...] = (
        targets_markdown(BySeed(named), {k: (variant_cases(k), v[1]) for k, v in VARIANTS.items()}),
        bounds_markdown(named, every),
    )
    if len(seq):
        sections += (sequential_markdown(seq),)
    if robustness:
        sections += (robustness_markdown(robustness_summary(summary)),)
    if plan_sources:
        section = _plan_sources_section(out, p, named, jobs, log)
        sections += (section,) if section else ()
    if estimators:
        section = _estimator_section(out, p, named, jobs, log)
        sections += (section,) if section else ()
    text = results_markdown(summary[~summary.index.isin(seq.index)], runs, sections, robustness)
    write_atomic(out / "RESULTS.md", text.encode("utf-8"))
    return out / "RESULTS.md"


__all__ = ["paper_plan", "run_figures", "write_paper_report"]
