"""The targets of sequential JAD in RESULTS.md, judged over seeds on a made-up summary whose
numbers are chosen so that every rule's verdict is known."""

from __future__ import annotations

import numpy as np
import pandas as pd

from jadsumo.experiments.sequential import SEQUENTIAL_CASES, sequential_claims, sequential_markdown


def summary(
    red: dict[str, list[float]], att: dict[str, list[float]], under: int = 0
) -> pd.DataFrame:
    rows = []
    for case in SEQUENTIAL_CASES:
        for k, seed in enumerate((121, 122, 123, 124)):
            rows.append({
                "case": f"{case}-s{seed}", "base_case": case, "seed": seed,
                "outcome": "under" if (under and k == 0 and case == "paper-seq-da") else "proper",
                "n_abvs": 3, "n_abv_proper": 3, "n_abv_under": under if k == 0 else 0,
                "n_abv_over": 0, "n_abv_no_jam": 0, "plan_error_s": 1.0,
                "delay_nj_veh_h": 10.0, "delay_reduction_pct": red[case][k],
                "delta_att_s": att[case][k], "delta_afc_ml": 5.0,
            })  # fmt: skip
    return pd.DataFrame(rows)


def verdicts(df: pd.DataFrame) -> list[bool]:
    return [c.holds for c in sequential_claims(df)]


GOOD_RED = {"paper-seq-da": [40.0, 42.0, 41.0, 39.0], "paper-seq-oracle": [50.0] * 4,
            "paper-seq-noda": [10.0, 12.0, 11.0, 9.0]}  # fmt: skip
GOOD_ATT = {"paper-seq-da": [6.0, 7.0, 6.5, 5.5], "paper-seq-oracle": [8.0, 9.0, 8.5, 7.5],
            "paper-seq-noda": [1.0, 2.0, 1.5, 0.5]}  # fmt: skip


def test_targets_that_hold() -> None:
    assert verdicts(summary(GOOD_RED, GOOD_ATT)) == [True] * 6


def test_targets_that_do_not_hold() -> None:
    small = {**GOOD_RED, "paper-seq-da": [20.0, 35.0, 25.0, 30.0]}  # mean 27.5 < 30
    assert verdicts(summary(small, GOOD_ATT))[0] is False
    # mean ΔATT above 4 s but an interval reaching below 0
    wide = {**GOOD_ATT, "paper-seq-da": [20.0, -8.0, 12.0, -6.0]}
    v = verdicts(summary(GOOD_RED, wide))
    assert v[1] is False and v[5] is False  # nor is DA clearly better than no DA
    assert verdicts(summary(GOOD_RED, GOOD_ATT, under=1))[3] is False  # one seed of 4 fails
    worse = {**GOOD_ATT, "paper-seq-oracle": [a - 5.0 for a in GOOD_ATT["paper-seq-da"]]}
    assert verdicts(summary(GOOD_RED, worse))[4] is False  # the oracle clearly below DA


def test_the_section_lists_the_targets_and_every_seed() -> None:
    text = sequential_markdown(summary(GOOD_RED, GOOD_ATT))
    assert text.startswith("## Sequential JAD")
    assert text.count("| yes |") == 6 and "**no**" not in text
    assert "DA +40.5 % [+38.4, +42.6] (n = 4)" in text  # the DA delay reduction, mean and CI
    assert all(f"paper-seq-da-s{s}" in text for s in (121, 122, 123, 124))
    assert np.isclose(np.mean(GOOD_RED["paper-seq-da"]), 40.5)
