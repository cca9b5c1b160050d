"""The paper set's summary figures: Fig. 6, the benefits of JAD (ΔATT, ΔAFC) without and with
DA per case, over seeds; and the sensitivity chart, ΔATT over the grid of initial parameters.

Bars are the mean over seeds, error bars the 95 % Student-t interval
(:mod:`jadsumo.analysis.replication`), and each seed's value is drawn as a dot over its bar;
with one seed there is neither an interval nor dots, only the bar. Takes a table, returns a
matplotlib Figure (no file I/O).
"""

from __future__ import annotations

import textwrap

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.colors import Normalize
from matplotlib.figure import Figure

from jadsumo.analysis.replication import Interval, finite_or_nan, mean_interval

DELTA_CMAP = "BrBG"  # ΔATT, signed, centred on 0: a colour-blind-safe diverging map
#: Fig. 6's colours, one meaning each: the bars without / with DA (Okabe-Ito grey and blue),
#: and the labels of a significant deterioration and of DA improving less than no DA (Okabe-Ito
#: vermillion and reddish purple), none of them used for anything else in the figure
BAR_COLOURS = {False: "#999999", True: "#0072B2"}
WORSE_COLOUR = "#D55E00"
DA_LESS_COLOUR = "#CC79A7"
#: the sensitivity chart's mark of each outcome (one letter each, "no-jam" and "not-engaged"
#: apart), and what the chart's title says they mean
OUTCOME_MARKS: dict[str, tuple[str, str]] = {
    "proper": ("P", "proper"),
    "under": ("U", "under"),
    "over": ("O", "over"),
    "no-jam": ("J", "no jam to absorb"),
    "not-engaged": ("E", "not engaged"),
    "not-dispatched": ("D", "not dispatched"),
    "none": ("-", "AbV did not reach p_ep"),
}

WIDTH = 0.38


def case_values(summary: pd.DataFrame, case: str, col: str) -> list[float]:
    """The per-seed values of ``col`` for ``case`` (its ``base_case``), in seed order."""
    key = "base_case" if "base_case" in summary.columns else "case"
    rows = summary[summary[key] == case]
    if "seed" in rows.columns:
        rows = rows.sort_values("seed", kind="stable")
    if rows.empty or col not in rows.columns:
        return []
    return finite_or_nan(rows[col].tolist())


def benefits_chart(summary: pd.DataFrame, threshold_s: float = -6.0) -> Figure:
    """ΔATT [s/veh] and ΔAFC [ml/veh] without vs with DA per case (paper Fig. 6 style).

    ``summary``: one row per run with ``case`` (or ``base_case`` for runs replicated over
    seeds, with ``seed``), ``delta_att_s`` and ``delta_afc_ml``; the cases whose names end in
    ``-da`` or ``-noda`` are drawn (a reference such as ``paper-oracle`` is not). Bars in
    :data:`BAR_COLOURS`; labels in :data:`WORSE_COLOUR`: a significant deterioration (mean
    ΔATT below ``threshold_s``, the dashed line of the same colour); in
    :data:`DA_LESS_COLOUR`: with DA the mean benefit is smaller than without DA.
    """
    key = "base_case" if "base_case" in summary.columns else "case"
    fig = Figure(figsize=(11, 4.5), layout="constrained")
    axes = fig.subplots(1, 2)
    pairs = [str(c) for c in summary[key] if str(c).endswith(("-da", "-noda"))]  # no oracle
    groups = sorted({c.removesuffix("-da").removesuffix("-noda") for c in pairs})
    x = np.arange(len(groups))
    n_seeds = 1
    for ax, col, unit in zip(
        axes, ("delta_att_s", "delta_afc_ml"), ("s/veh", "ml/veh"), strict=True
    ):
        stats: dict[bool, list[Interval]] = {}
        for k, (da, label) in enumerate(((False, "without DA"), (True, "with DA"))):
            values = [case_values(summary, f"{g}-{'da' if da else 'noda'}", col) for g in groups]
            stats[da] = [mean_interval(v) for v in values]
            n_seeds = max([n_seeds, *(iv.n for iv in stats[da])])
            _bars(ax, x + (k - 0.5) * WIDTH, values, stats[da], label, BAR_COLOURS[da])
        _labels(ax, x, stats, col, threshold_s)
        ax.axhline(0, color="k", lw=0.6)
        if col == "delta_att_s":
            ax.axhline(threshold_s, color=WORSE_COLOUR, lw=0.6, ls="--")
        ax.set_xticks(x, [g.removeprefix("paper-") for g in groups])
        ax.set_ylabel(f"{'ΔATT' if col == 'delta_att_s' else 'ΔAFC (VT-Micro)'} [{unit}]")
        ax.grid(alpha=0.3, axis="y")
    axes[0].legend(fontsize=8)
    over = f"\nmean over {n_seeds} seeds, 95 % interval, dots: the seeds" if n_seeds > 1 else ""
    fig.suptitle(
        "Benefits of JAD without and with DA (vermillion label: significant deterioration; "
        f"purple label: DA improves less than no DA){over}"
    )
    return fig


def _bars(
    ax: Axes, xs: np.ndarray, values: list[list[float]], ivs: list[Interval], label: str, c: str
) -> None:
    """The bars at the means, their intervals and the seeds' dots."""
    means = [iv.mean for iv in ivs]
    ax.bar(xs, means, WIDTH, label=label, color=c)
    half = [iv.half_width if iv.has_interval else np.nan for iv in ivs]
    if np.isfinite(half).any():
        ax.errorbar(xs, means, yerr=np.nan_to_num(half), fmt="none", ecolor="k", capsize=3, lw=1)
    for x0, v in zip(xs, values, strict=True):
        pts = [p for p in v if np.isfinite(p)]
        if len(pts) < 2:
            continue
        jitter = np.linspace(-0.25, 0.25, len(pts)) * WIDTH
        ax.scatter(x0 + jitter, pts, s=9, color="k", alpha=0.6, zorder=3, linewidths=0)


def _labels(
    ax: Axes, x: np.ndarray, stats: dict[bool, list[Interval]], col: str, threshold_s: float
) -> None:
    """The mean above (below) each bar's interval, coloured as the docstring says."""
    for k, da in enumerate((False, True)):
        for i, iv in enumerate(stats[da]):
            v = iv.mean
            if not np.isfinite(v):
                continue
            colour = "k"
            if col == "delta_att_s" and v < threshold_s:
                colour = WORSE_COLOUR
            elif da and np.isfinite(stats[False][i].mean) and v < stats[False][i].mean:
                colour = DA_LESS_COLOUR
            reach = iv.half_width if iv.has_interval else 0.0
            y = v + reach if v >= 0 else v - reach
            ax.annotate(
                f"{v:.1f}",
                (x[i] + (k - 0.5) * WIDTH, y),
                xytext=(0, 3 if v >= 0 else -3),  # clear of the error bar's cap
                textcoords="offset points",
                ha="center",
                va="bottom" if v >= 0 else "top",
                fontsize=8,
                color=colour,
            )


def sensitivity_chart(summary: pd.DataFrame, threshold_s: float = -6.0) -> Figure:
    """ΔATT over the grid of initial v_fr × ρ_cr,sag, without and with DA (one row per ρ_cr,nor).

    Each cell shows ΔATT [s/veh] and the outcome's mark (:data:`OUTCOME_MARKS`, the title
    lists them); text in :data:`WORSE_COLOUR` marks a significant deterioration (ΔATT below
    ``threshold_s``).
    """
    cols = ["v_fr_ini_mps", "rho_cr_nor_ini_veh_km", "rho_cr_sag_ini_veh_km"]
    rows = summary.dropna(subset=cols)
    v_levels = sorted(rows[cols[0]].unique())
    nor_levels = sorted(rows[cols[1]].unique())
    sag_levels = sorted(rows[cols[2]].unique())
    fig = Figure(figsize=(9, 3.2 * len(nor_levels) + 0.6), layout="constrained")
    axes = np.atleast_2d(fig.subplots(len(nor_levels), 2, squeeze=False))
    finite = rows["delta_att_s"].dropna().astype(float)
    lim = max(abs(float(finite.min())), abs(float(finite.max())), 1.0) if len(finite) else 1.0
    norm = Normalize(-lim, lim)
    image = None
    for r, nor in enumerate(nor_levels):
        for k, da in enumerate((False, True)):
            ax: Axes = axes[r, k]
            grid = np.full((len(sag_levels), len(v_levels)), np.nan)
            sub = rows[(rows[cols[1]] == nor) & (rows["da"] == da)]
            for row in sub.itertuples():
                i = sag_levels.index(getattr(row, cols[2]))
                j = v_levels.index(getattr(row, cols[0]))
                value = row.delta_att_s
                grid[i, j] = np.nan if value is None else float(value)
                outcome = OUTCOME_MARKS.get(str(row.outcome), ("?", ""))[0]
                text = "n/a" if not np.isfinite(grid[i, j]) else f"{grid[i, j]:.1f}"
                bad = np.isfinite(grid[i, j]) and grid[i, j] < threshold_s
                ax.text(j, i, f"{text}\n{outcome}", ha="center", va="center", fontsize=9,
                        color=WORSE_COLOUR if bad else "k",
                        weight="bold" if bad else "normal")  # fmt: skip
            image = ax.imshow(
                grid, cmap=DELTA_CMAP, norm=norm, origin="lower", aspect="auto", alpha=0.55
            )
            ax.set_xticks(range(len(v_levels)), [f"{v:g}" for v in v_levels])
            ax.set_yticks(range(len(sag_levels)), [f"{s:g}" for s in sag_levels])
            ax.set_xlabel("initial v_fr [m/s]")
            ax.set_ylabel("initial ρ_cr,sag [veh/km]")
            ax.set_title(f"{'with' if da else 'without'} DA, initial ρ_cr,nor = {nor:g} veh/km")
    if image is not None:
        fig.colorbar(image, ax=axes, label="ΔATT [s/veh] (positive: JAD helped)")
    marks = ", ".join(f"{m} {text}" for m, text in OUTCOME_MARKS.values())
    legend = textwrap.fill(f"({marks}; the most frequent outcome over the seeds)", 80)
    fig.suptitle(f"Sensitivity to the initial parameters\n{legend}", fontsize=10)
    return fig
