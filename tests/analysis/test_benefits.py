"""Fig. 6 over seeds: bars at the means, error bars the 95 % interval, one dot per seed; with
one seed only the bars, as before."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from matplotlib.collections import LineCollection, PathCollection
from scipy import stats

from jadsumo.analysis.benefits import benefits_chart


def _summary(seeds: list[int]) -> pd.DataFrame:
    rng = np.random.default_rng(6)
    rows = []
    for case in ("paper-proper-noda", "paper-proper-da", "paper-oe-noda", "paper-oe-da"):
        for s in seeds:
            rows.append({"case": f"{case}-s{s}", "base_case": case, "seed": s,
                         "delta_att_s": float(rng.normal(-20 if case == "paper-oe-noda" else 1)),
                         "delta_afc_ml": float(rng.normal(3.0))})  # fmt: skip
    return pd.DataFrame(rows)


def test_bars_are_means_and_error_bars_the_t_interval() -> None:
    summary = _summary([101, 102, 103, 104, 105])
    ax = benefits_chart(summary).axes[0]
    bars = sorted(ax.patches, key=lambda b: b.get_x())  # x: oe-noda, oe-da, proper-noda, ...
    order = ["paper-oe-noda", "paper-oe-da", "paper-proper-noda", "paper-proper-da"]
    for bar, case in zip(bars, order, strict=True):
        x = summary[summary["base_case"] == case]["delta_att_s"].to_numpy()
        assert bar.get_height() == pytest.approx(x.mean())
    errs = [c for c in ax.collections if isinstance(c, LineCollection)]  # without / with DA
    halves = sorted(
        float(seg[1][1] - seg[0][1]) / 2 for e in errs for seg in e.get_segments()
    )  # one vertical segment per bar: mean ± half-width
    want = sorted(
        stats.t.ppf(0.975, 4) * stats.sem(summary[summary["base_case"] == c]["delta_att_s"])
        for c in order
    )
    assert halves == pytest.approx(want)
    dots = [c for c in ax.collections if isinstance(c, PathCollection)]
    assert sum(len(d.get_offsets()) for d in dots) == len(summary)  # one dot per run
    got = sorted(float(y) for d in dots for _, y in d.get_offsets())
    assert got == pytest.approx(sorted(summary["delta_att_s"]))


def test_one_seed_is_bars_only() -> None:
    summary = _summary([1])
    fig = benefits_chart(summary)
    ax = fig.axes[0]
    assert not [c for c in ax.collections if isinstance(c, (LineCollection, PathCollection))]
    heights = sorted(b.get_height() for b in ax.patches)
    assert heights == pytest.approx(sorted(summary["delta_att_s"]))
    # the table without seeds (one row per case, as before) draws the same bars
    old = summary.drop(columns=["base_case", "seed"]).assign(case=summary["base_case"])
    again = sorted(b.get_height() for b in benefits_chart(old).axes[0].patches)
    assert again == pytest.approx(heights)


def test_one_meaning_per_colour() -> None:
    """The bars' two colours (without / with DA) are never a label's; a label is black, or
    vermillion for a mean ΔATT below the −6 s line (drawn in the same colour), or purple where
    DA's mean is below no DA's, and each of these for exactly the bars that qualify."""
    from matplotlib.colors import to_hex

    from jadsumo.analysis.benefits import BAR_COLOURS, DA_LESS_COLOUR, WORSE_COLOUR

    summary = _summary([101, 102, 103])
    summary.loc[summary["base_case"] == "paper-proper-da", "delta_att_s"] -= 3.0  # DA below
    ax = benefits_chart(summary).axes[0]
    bar_colours = {to_hex(b.get_facecolor()) for b in ax.patches}
    assert bar_colours == {to_hex(c) for c in BAR_COLOURS.values()}
    labels = {t.get_text(): to_hex(t.get_color()) for t in ax.texts}
    assert not set(labels.values()) & bar_colours
    means = summary.groupby("base_case")["delta_att_s"].mean()
    for case, mean in means.items():
        want = "#000000"
        if mean < -6.0:
            want = WORSE_COLOUR.lower()
        elif str(case).endswith("-da") and mean < means[str(case).replace("-da", "-noda")]:
            want = DA_LESS_COLOUR.lower()
        assert labels[f"{mean:.1f}"] == want, case
    assert set(labels.values()) == {"#000000", WORSE_COLOUR.lower(), DA_LESS_COLOUR.lower()}
    dashed = [ln for ln in ax.get_lines() if ln.get_linestyle() == "--"]
    assert [to_hex(ln.get_color()) for ln in dashed] == [WORSE_COLOUR.lower()]


def test_the_sensitivity_chart_marks_every_outcome_apart_one_label_per_cell() -> None:
    from typing import get_args

    from matplotlib.colors import to_hex

    from jadsumo.analysis.benefits import OUTCOME_MARKS, WORSE_COLOUR, sensitivity_chart
    from jadsumo.analysis.outcome import RunOutcome

    assert set(OUTCOME_MARKS) == set(get_args(RunOutcome))
    assert len({m for m, _ in OUTCOME_MARKS.values()}) == len(OUTCOME_MARKS)  # one letter each
    outcomes = list(OUTCOME_MARKS)
    rows, k = [], 0
    for da in (False, True):
        for v in (24.0, 27.0, 30.0):
            for sag in (15.0, 18.0, 21.0):
                rows.append({"v_fr_ini_mps": v, "rho_cr_nor_ini_veh_km": 23.0,
                             "rho_cr_sag_ini_veh_km": sag, "da": da,
                             "delta_att_s": -10.0 + 2 * k, "outcome": outcomes[k % 7]})  # fmt: skip
                k += 1
    fig = sensitivity_chart(pd.DataFrame(rows))
    title = " ".join(fig.texts[0].get_text().split())  # wrapped over lines
    assert all(f"{m} {text}" in title for m, text in OUTCOME_MARKS.values())
    for ax, da in zip(fig.axes[:2], (False, True), strict=True):
        labels = [t for t in ax.texts]
        assert len(labels) == 9
        assert len({t.get_position() for t in labels}) == 9  # no two labels on one cell
        for t in labels:
            j, i = t.get_position()
            row = next(r for r in rows if r["da"] == da and r["v_fr_ini_mps"] == (24, 27, 30)[j]
                       and r["rho_cr_sag_ini_veh_km"] == (15, 18, 21)[i])  # fmt: skip
            value, mark = t.get_text().split("\n")
            assert float(value) == row["delta_att_s"]
            assert mark == OUTCOME_MARKS[row["outcome"]][0]
            bad = row["delta_att_s"] < -6.0
            assert to_hex(t.get_color()) == (WORSE_COLOUR.lower() if bad else "#000000")


def test_the_oracles_reference_is_not_a_pair_of_bars() -> None:
    summary = _summary([101, 102, 103])
    oracle = summary[summary["base_case"] == "paper-proper-da"].assign(
        base_case="paper-oracle", delta_att_s=50.0
    )
    ax = benefits_chart(pd.concat([summary, oracle])).axes[0]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["oe", "proper"]
    assert len(ax.patches) == 4 and max(b.get_height() for b in ax.patches) < 50.0
