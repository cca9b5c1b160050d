"""The bounds beside the paper's results (``/work/shared/EVALUATION.md``): what any control, and
what the best one of this design, could reach on the same truth.

* **Without any breakdown** (``paper-uniform``): the paper's demand with evenly spaced
  arrivals (``demand.arrivals = "uniform"``), one deterministic run. Its delay is what remains
  when the sag does not break down; the twins' delay beyond it is the breakdown's, the most a
  controller could take away.
* **The oracle** (``paper-oracle``): one AbV told the no-JAD traffic, the ceiling of the
  paper's control design (trigger and t_ep from the twin, no estimate).

The twins' and the uniform run's ATT and delay are each run's own (every vehicle inserted in
the ATT window); a JAD case's delay is over the common vehicle set with its twin
(``delay_j_veh_h``, and ``delay_reduction_pct`` = 1 − delay_j / delay_nj, as in
:func:`jadsumo.analysis.twin.twin_comparison`).
"""

from __future__ import annotations

import math

import pandas as pd

from jadsumo.analysis.replication import mean_interval
from jadsumo.experiments.claims import ORACLE, BySeed, fmt
from jadsumo.experiments.paper import PAPER_BASELINE

BOUND = "paper-uniform"
"""The bound's case: the paper's demand, evenly spaced arrivals (one run)."""
#: the JAD rows of the bounds table: case, label
BOUND_ROWS = (
    (ORACLE, "one AbV told the no-JAD traffic (oracle)"),
    ("paper-proper-da", "proper JAD with DA"),
)


def _column(rows: pd.DataFrame, col: str) -> list[float]:
    return [float(v) for v in rows[col]] if col in rows.columns else []


def bounds_markdown(named: pd.DataFrame, every: pd.DataFrame) -> str:
    """The "Bounds" section of ``RESULTS.md`` from the named JAD cases' rows of the paper
    summary and the sweep summary of every run (the twins ``paper-nojad-s<seed>`` and the
    uniform run, when it ran)."""
    by = BySeed(named)
    complete = every[every["status"] == "complete"] if "status" in every.columns else every
    twins = complete[complete["base_case"] == PAPER_BASELINE]
    uniform = complete[complete["base_case"] == BOUND]
    twin_att = mean_interval(_column(twins, "att_s"))
    twin_delay = mean_interval(_column(twins, "delay_veh_h"))
    lines = [
        "## Bounds: what control could reach on this truth",
        "",
        "Mean over seeds [95 % interval]. The twins' and the uniform run's ATT and delay are "
        "each run's own; a JAD case's delay is over the common vehicle set with its twin, and "
        "the delay taken away is 1 − delay_JAD / delay_twin per seed. The uniform run is the "
        "same demand with evenly spaced arrivals (`paper-uniform`, one deterministic run): "
        "what is left without a breakdown.",
        "",
        "| reference | ATT [s] | delay [veh·h] | delay taken away | ΔATT |",
        "|---|---|---|---|---|",
        f"| the no-JAD twins | {fmt(twin_att, '')} | {fmt(twin_delay, '')} | – | – |",
    ]
    if len(uniform):
        att, delay = float(uniform["att_s"].iloc[0]), float(uniform["delay_veh_h"].iloc[0])
        most = 100.0 * (1.0 - delay / twin_delay.mean) if twin_delay.n else math.nan
        gain = twin_att.mean - att if twin_att.n else math.nan
        lines.append(
            f"| the same demand, evenly spaced (no breakdown) | {att:.1f} | {delay:.1f} | "
            f"at most {most:.0f} % (of the twins' mean) | at most {gain:+.1f} s (of the "
            "twins' mean) |"
        )
    for case, label in BOUND_ROWS:
        if all(v is None for v in by.get(case, "delay_j_veh_h")):
            continue
        cells = [
            fmt(mean_interval(by.get(case, "att_s")), ""),
            fmt(mean_interval(by.get(case, "delay_j_veh_h")), ""),
            fmt(mean_interval(by.get(case, "delay_reduction_pct")), " %"),
            fmt(mean_interval(by.get(case, "delta_att_s"))),
        ]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


__all__ = ["BOUND", "BOUND_ROWS", "bounds_markdown"]
