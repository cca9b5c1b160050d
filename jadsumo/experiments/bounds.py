"""The bounds beside the paper's results (``/work/shared/EVALUATION.md``): what any control, and
what the best one of this design, could reach on the same truth.

* **Without any breakdown** (``paper-uniform``): the paper's demand with evenly spaced
  arrivals (``demand.arrivals = "uniform"``), one deterministic run. Its delay is what remains
  when the sag does not break down; the twins' delay beyond it is the breakdown's, the most a
  controller could take away.
* **The oracle** (``paper-oracle``): one AbV told the no-JAD traffic, the ceiling of the
  paper's control design (trigger and t_ep from the twin, no estimate).

Delays are the common vehicle set's (``delay_nj_veh_h`` for the twin, ``delay_j_veh_h`` with
JAD, as in :func:`jadsumo.analysis.twin.twin_comparison`); the uniform run's is its own
``delay_veh_h`` over the same ATT window.
"""

from __future__ import annotations

import math

import pandas as pd

from jadsumo.analysis.replication import mean_interval
from jadsumo.experiments.claims import ORACLE, BySeed, fmt

BOUND = "paper-uniform"
"""The bound's case: the paper's demand, evenly spaced arrivals (one run)."""
#: the rows of the bounds table: case, label
BOUND_ROWS = (
    (ORACLE, "one AbV told the no-JAD traffic (oracle)"),
    ("paper-proper-da", "proper JAD with DA"),
)


def bounds_markdown(named: pd.DataFrame, uniform_delay_veh_h: float | None) -> str:
    """The "Bounds" section of ``RESULTS.md`` from the named cases' rows of the paper summary
    and the uniform run's delay (None when it did not run)."""
    by = BySeed(named)
    twins = mean_interval(by.get("paper-proper-da", "delay_nj_veh_h"))
    lines = [
        "## Bounds: what control could reach on this truth",
        "",
        "The delay of the common vehicle set [veh·h], mean over seeds [95 % interval], and the "
        "share of the twin's delay taken away (1 − delay_JAD / delay_twin, per seed). The "
        "uniform run is the same demand with evenly spaced arrivals (`paper-uniform`, one "
        "deterministic run): what is left without a breakdown.",
        "",
        "| reference | delay | delay taken away | ΔATT |",
        "|---|---|---|---|",
        f"| the no-JAD twins | {fmt(twins, '')} | – | – |",
    ]
    if uniform_delay_veh_h is not None and math.isfinite(uniform_delay_veh_h):
        most = 100.0 * (1.0 - uniform_delay_veh_h / twins.mean) if twins.n else math.nan
        lines.append(
            f"| the same demand, evenly spaced (no breakdown) | {uniform_delay_veh_h:.1f} | "
            f"at most {most:.0f} % (of the twins' mean) | – |"
        )
    for case, label in BOUND_ROWS:
        if all(v is None for v in by.get(case, "delay_j_veh_h")):
            continue
        delay = mean_interval(by.get(case, "delay_j_veh_h"))
        taken = mean_interval(by.get(case, "delay_reduction_pct"))
        att = mean_interval(by.get(case, "delta_att_s"))
        lines.append(f"| {label} | {fmt(delay, '')} | {fmt(taken, ' %')} | {fmt(att)} |")
    return "\n".join(lines) + "\n"


__all__ = ["BOUND", "BOUND_ROWS", "bounds_markdown"]
