"""RESULTS.md's "Where the plan error comes from": the replay of
:mod:`jadsumo.analysis.plan_sources` over the paper set's DA runs, each against its seed's
no-JAD twin, as a mean (sd) per case and source, and ``plan_sources.csv`` beside it."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import pandas as pd

from jadsumo.analysis.plan_sources import SOURCES, RunRecords, plan_error_sources
from jadsumo.experiments.start_method import process_map
from jadsumo.threads import single_threaded_blas

__all__ = ["DA_CASES", "plan_sources_markdown", "plan_sources_table"]

DA_CASES = ("paper-proper-da", "paper-ue-da", "paper-oe-da")
"""The cases whose first AbV's plan error is taken apart."""


def _one(run: Path, twin: Path) -> pd.DataFrame:
    with single_threaded_blas():
        table = plan_error_sources(RunRecords.load(run, twin))
    return table[table["abv"] == 1]


def plan_sources_table(
    pairs: Mapping[tuple[str, int], tuple[Path, Path]], jobs: int = 1
) -> pd.DataFrame:
    """``case, seed, source, plan_error_s`` for every (case, seed) → (run, twin) in ``pairs``,
    ``jobs`` runs at a time."""
    keys = list(pairs)
    tables = process_map(_one, *zip(*(pairs[k] for k in keys), strict=True), jobs=jobs)
    parts = [
        t.assign(case=case, seed=seed)[["case", "seed", "source", "plan_error_s"]]
        for (case, seed), t in zip(keys, tables, strict=True)
    ]
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()


def _cell(values: pd.Series) -> str:
    v = values.dropna()
    if v.empty:
        return "–"
    sd = f"{v.std(ddof=1):.1f}" if len(v) > 1 else "–"
    return f"{v.mean():+.1f} ({sd})".replace("-", "−")


def plan_sources_markdown(table: pd.DataFrame) -> str:
    """The section: one row per case and one pooled, one column per source."""
    if table.empty:
        return ""
    head = "| runs | " + " | ".join(SOURCES) + " |"
    lines = [head, "|" + "---|" * (len(SOURCES) + 1)]
    groups = [(f"{c} ({table[table['case'] == c]['seed'].nunique()})", table[table["case"] == c])
              for c in dict.fromkeys(table["case"])]  # fmt: skip
    groups.append((f"pooled ({len(table[['case', 'seed']].drop_duplicates())})", table))
    for label, rows in groups:
        cells = [_cell(rows.loc[rows["source"] == s, "plan_error_s"]) for s in SOURCES]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    wide = table.pivot_table(index=["case", "seed"], columns="source", values="plan_error_s")
    inflow = (wide["measured inflow"] - wide["recorded"]).abs().max()
    model = wide["all true"]
    state = wide["recorded"] - wide["true state"]
    return "\n".join(
        [
            "## Where the plan error comes from",
            "",
            "Each DA run's prediction chain replayed offline (`jadsumo plan-error`): from the "
            "run's recorded inputs (it reproduces the run's t_ep), then with the state (the "
            "truth's cell densities, or the estimate scaled between loops to their cumulative "
            "counts), the parameters (the FD the twin's loops show) or the future inflow (the "
            "entrance flows measured later) taken from the twin, and with all three. The last "
            "t_ep minus the twin AbV's time at p_ep [s], mean (sd) over seeds.",
            "",
            *lines,
            "",
            f"- The inflow forecast changes no plan by more than {inflow:.1f} s: the vehicles "
            "that enter after the AbV cannot delay its shadow.",
            f"- The prediction model's own error (all true, pooled): {_cell(model)} s; the "
            f"state estimate's (recorded − true state): {_cell(state)} s. The recorded plan "
            "error is their sum, not either alone (see [the diagnosis](experiments.md"
            "#where-the-plan-error-comes-from)).",
            "",
        ]
    )
