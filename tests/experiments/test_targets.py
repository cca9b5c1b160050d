"""The DA controller's targets on hand-made paper summaries: each rule decides at its bound,
counts (case, seed) pairs or seeds as it says, and a missing run counts against a share."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from jadsumo.experiments.claims import BySeed
from jadsumo.experiments.paper import VARIANTS, variant_cases
from jadsumo.experiments.targets import target_claims, targets_markdown

SEEDS = list(range(101, 111))
GOOD = {"proper-da": "proper", "ue-da": "proper", "oe-da": "proper", "ue-noda": "under",
        "oe-noda": "over", "proper-noda": "proper"}  # fmt: skip


def summary(change: dict[tuple[str, int], dict[str, object]] | None = None) -> pd.DataFrame:
    """Every case at every seed meeting every target unless ``change`` says otherwise:
    ΔATT = 1 + (s − 105.5)/10, ΔAFC = 2, plan error alternating ±3 s, held up 0.5 s."""
    rows = []
    for c, outcome in GOOD.items():
        for s in SEEDS:
            row = {"base_case": f"paper-{c}", "seed": s, "outcome": outcome,
                   "delta_att_s": 1.0 + (s - 105.5) / 10, "delta_afc_ml": 2.0,
                   "plan_error_s": 3.0 if s % 2 else -3.0, "abv_held_up_s": 0.5}  # fmt: skip
            row.update((change or {}).get((c, s), {}))
            rows.append(row)
    return pd.DataFrame(rows)


def by_start(start: str, change: dict[tuple[str, int], dict[str, object]] | None = None):  # type: ignore[no-untyped-def]
    [c] = [c for c in target_claims(BySeed(summary(change))) if c.text.startswith(start)]
    return c


def test_every_target_met() -> None:
    got = target_claims(BySeed(summary()))
    assert len(got) == 7 and all(c.holds for c in got), [c.text for c in got if not c.holds]
    md = targets_markdown(BySeed(summary()))
    assert md.count("| yes |") == 7 and "**no**" not in md


def test_the_proper_share_counts_case_seed_pairs() -> None:
    # 30 pairs: one miss is 29/30 = 96.7 % ≥ 95 %; two are 28/30 = 93.3 %
    one = {("oe-da", 101): {"outcome": "no-jam"}}
    assert by_start("With DA, `proper`", one).holds
    two = {**one, ("ue-da", 102): {"outcome": "not-dispatched"}}
    c = by_start("With DA, `proper`", two)
    assert not c.holds and c.numbers.startswith("28 of 30;")
    assert "no-jam 1" in c.numbers and "not-dispatched 1" in c.numbers
    missing = {("proper-da", s): {"outcome": None} for s in (101, 102)}
    assert not by_start("With DA, `proper`", missing).holds  # a missing run counts against


def test_att_needs_each_case_mean_and_lower_end() -> None:
    # OE's ΔATT spread wide: mean still 1, lower end below −1 s
    wide = {("oe-da", s): {"delta_att_s": 1.0 + (8.0 if s % 2 else -8.0)} for s in SEEDS}
    c = by_start("With DA, travel time", wide)
    assert not c.holds and "paper-oe-da: +1.0 s" in c.numbers
    # a mean below 0 fails even with a tight interval
    low = {("ue-da", s): {"delta_att_s": -0.1} for s in SEEDS}
    assert not by_start("With DA, travel time", low).holds
    assert by_start("With DA, travel time").holds


def test_fuel_plan_error_and_held_up_bounds() -> None:
    afc = {("proper-da", s): {"delta_afc_ml": -0.5} for s in SEEDS}
    assert not by_start("With DA, fuel", afc).holds
    assert "accelerating" not in by_start("With DA, fuel").numbers  # a summary without it
    # where the fuel went: the runs' and their twins' time accelerating, mean per run
    acc = {(c, s): {"accel_j_veh_h": 20.0 if s == 101 else 10.0, "accel_nj_veh_h": 11.0}
           for c in ("proper-da", "ue-da", "oe-da") for s in SEEDS}  # fmt: skip
    numbers = by_start("With DA, fuel", acc).numbers
    assert numbers.endswith("; accelerating (a > 0.3 m/s²) 11.0 veh·h a run against its twin's "
                            "11.0, more on 3 of 30"), numbers  # fmt: skip
    # pooled plan error, 30 values: shift OE's by +12 s: mean +4, sd 6.5 (met); by +18: mean +6
    for shift, ok in ((12.0, True), (18.0, False)):
        ch = {("oe-da", s): {"plan_error_s": shift + (3.0 if s % 2 else -3.0)} for s in SEEDS}
        c = by_start("With DA, an unbiased end point", ch)
        values = np.array([3.0, -3.0] * 10 + [shift + (3.0 if s % 2 else -3.0) for s in SEEDS])
        assert c.holds is ok
        assert c.numbers == f"mean {values.mean():+.1f} s, sd {values.std(ddof=1):.1f} s (n = 30)"
    # unbiased but spread: proper's at ±15 s, sd 9.2 > 8
    wide = {("proper-da", s): {"plan_error_s": 15.0 if s % 2 else -15.0} for s in SEEDS}
    c = by_start("With DA, an unbiased end point", wide)
    assert not c.holds and "mean +0.0 s, sd 9.2 s" in c.numbers
    nan_plan = {("oe-da", s): {"plan_error_s": math.nan} for s in SEEDS}  # not dispatched
    assert "(n = 20)" in by_start("With DA, an unbiased end point", nan_plan).numbers
    held = {("ue-da", 107): {"abv_held_up_s": 2.5}}
    c = by_start("With DA, the AbV is not held up", held)
    assert not c.holds and c.numbers.startswith("max 2.5 s")


def test_without_da_the_papers_failure_on_80_percent_of_seeds() -> None:
    two = {("ue-noda", s): {"outcome": "proper"} for s in (101, 102)}
    assert by_start("Without DA, UE fails", two).holds  # 8 of 10
    three = {**two, ("ue-noda", 103): {"outcome": "no-jam"}}
    c = by_start("Without DA, UE fails", three)
    assert not c.holds and c.numbers.startswith("7 of 10;")
    # a no-jam run is not the paper's failure of OE (arriving late)
    nojam = {("oe-noda", s): {"outcome": "no-jam"} for s in (101, 102, 103)}
    assert not by_start("Without DA, OE fails (`over`)", nojam).holds


def test_the_section_is_a_well_formed_table() -> None:
    rows = [ln for ln in targets_markdown(BySeed(summary())).splitlines() if ln.startswith("|")]
    assert {ln.count("|") for ln in rows} == {5}  # four cells each: no "|" inside a cell


def test_each_variant_gets_the_da_targets_of_its_own() -> None:
    variants = {k: (variant_cases(k), what) for k, (_, what) in VARIANTS.items()}
    count = variant_cases("count")
    assert count == ("paper-proper-da-count", "paper-ue-da-count", "paper-oe-da-count")
    base = summary()
    assert "`paper-*-da-" not in targets_markdown(BySeed(base), variants)  # no variant runs
    da = base[base["base_case"].str.endswith("-da")].copy()
    da["base_case"] += "-count"
    da.loc[da["base_case"] == "paper-oe-da-count", "abv_held_up_s"] = 2.5  # one target missed
    by = BySeed(pd.concat([base, da], ignore_index=True))
    got = target_claims(by, count, noda=False)
    assert len(got) == 5 and not any("Without DA" in c.text for c in got)
    assert [c.holds for c in got] == [True, True, True, True, False]
    md = targets_markdown(by, variants)
    assert "`paper-*-da-clw`" not in md  # that variant has no runs here
    main, extra = md.split("`paper-*-da-count`")
    assert "count end time" in main.splitlines()[-1]  # the variant's own heading line
    assert main.count("| yes |") == 7 and "**no**" not in main  # the paper's cases untouched
    assert extra.count("| yes |") == 4 and extra.count("| **no** |") == 1
    assert "max 2.5 s" in extra


def test_the_no_da_failures_name_the_priors_capacity_against_the_measured_discharge() -> None:
    """Whether the open loop's plan is early or late follows from its sag capacity against the
    discharge the twins' loops showed: the row says both (and nothing without the numbers)."""
    base = summary()
    assert "veh/h" not in by_start("Without DA, UE fails").numbers  # no discharge column
    for case, v, rho in (("ue-noda", 30.0, 18.0), ("oe-noda", 24.0, 15.0)):
        at = base["base_case"] == f"paper-{case}"
        base.loc[at, "v_fr_ini_mps"], base.loc[at, "rho_cr_sag_ini_veh_km"] = v, rho
        base.loc[at, "twin_sag_discharge_veh_h"] = 1900.0 + np.arange(10)  # seeds in order
    got = {c.text: c for c in target_claims(BySeed(base))}
    ue_row = got["Without DA, UE fails (`under`)"].numbers
    assert "sag capacity v_fr,ini·ρ_cr,sag,ini = 1944 veh/h" in ue_row, ue_row  # 30 × 18 × 3.6
    assert "queue discharge +1904 veh/h [+1902, +1907] (n = 10)" in ue_row, ue_row
    assert "= 1296 veh/h" in got["Without DA, OE fails (`over`)"].numbers  # 24 × 15 × 3.6
