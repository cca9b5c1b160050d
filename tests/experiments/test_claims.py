"""RESULTS.md over seeds: each claim judged by its rule (share of seeds, 95 % interval), the
outcome counts, the means with intervals and the per-seed table, on hand-made summaries."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from scipy import stats

from jadsumo.experiments.claims import HOLDS_SHARE, paper_claims, sensitivity_claims
from jadsumo.experiments.paper import outcome_table, paper_summary, results_markdown

CASES = ("proper-noda", "proper-da", "ue-noda", "ue-da", "oe-noda", "oe-da")
GOOD = {"proper-noda": "proper", "proper-da": "proper", "ue-noda": "under", "ue-da": "proper",
        "oe-noda": "over", "oe-da": "proper"}  # fmt: skip


def summary(seeds: list[int], outcomes: dict[tuple[str, int], str] | None = None) -> pd.DataFrame:
    """A paper summary: every case at every seed, outcomes as the paper reports unless given;
    ΔATT of case k at seed s = k − 3 + s / 10 (OE without DA −90 + s / 10)."""
    rows = []
    for k, c in enumerate(CASES):
        for s in seeds:
            att = -90.0 + s / 10 if c == "oe-noda" else k - 3 + s / 10
            rows.append({
                "case": f"paper-{c}-s{s}", "base_case": f"paper-{c}", "seed": s, "jad": True,
                "da": c.endswith("-da"), "outcome": (outcomes or {}).get((c, s), GOOD[c]),
                "arrival_error_s": 1.0 * s, "plan_error_s": -40.0 + s, "delta_att_s": att,
                "delta_afc_ml": 2.0 * s, "density_rmse_veh_km": 7.0,
            })  # fmt: skip
    return paper_summary(pd.DataFrame(rows))


def by_text(claims: list, start: str):  # type: ignore[no-untyped-def]
    [c] = [c for c in claims if c.text.startswith(start)]
    return c


def test_share_rule_counts_only_the_claimed_outcome() -> None:
    seeds = list(range(101, 111))
    ok = by_text(paper_claims(summary(seeds)), "Without DA, the UE case")
    assert ok.holds and "holds on 10 of 10 seeds" in ok.numbers and ok.rule.startswith("holds on ≥")
    # one seed not-engaged: 9 of 10 ≥ 90 %, still holds; two (no-jam too): 8 of 10 does not
    one = summary(seeds, {("ue-noda", 101): "not-engaged"})
    assert by_text(paper_claims(one), "Without DA, the UE case").holds
    two = summary(seeds, {("ue-noda", 101): "not-engaged", ("ue-noda", 102): "no-jam"})
    c = by_text(paper_claims(two), "Without DA, the UE case")
    assert not c.holds and "holds on 8 of 10 seeds" in c.numbers
    assert "under 8, not-engaged 1, no-jam 1" in c.numbers
    # not-engaged is never proper: "with DA, UE and OE end proper" fails on that seed
    three = summary(seeds, {("ue-da", 101): "not-engaged", ("oe-da", 102): "none"})
    c = by_text(paper_claims(three), "With DA, UE and OE")
    assert not c.holds and "holds on 8 of 10 seeds" in c.numbers
    assert HOLDS_SHARE == 0.9


def test_interval_rule_uses_the_student_t_interval() -> None:
    seeds = list(range(101, 111))
    claims = paper_claims(summary(seeds))
    # proper with DA (k = 1): ΔATT = −2 + s/10 = 8.1 … 9.0, interval above 0
    x = np.array([-2 + s / 10 for s in seeds])
    lo, hi = stats.t.interval(0.95, len(x) - 1, loc=x.mean(), scale=stats.sem(x))
    c = by_text(claims, "Proper JAD reduces travel time")
    assert c.holds and not c.one_seed
    assert f"ΔATT {x.mean():+.1f} s [{lo:+.1f}, {hi:+.1f}] (n = 10)" in c.numbers
    assert "above 0 on 10 of 10 seeds" in c.numbers
    # OE without DA ≈ −85 s: below −6 s; with DA: UE (k = 3) ≈ +10.5, OE (k = 5) ≈ +12.5
    assert by_text(claims, "Without DA, control failures can").holds
    assert by_text(claims, "With DA, no significant").holds
    # paired by seed: ΔATT_DA − ΔATT_noDA = 1 on every seed for proper and UE (zero spread)
    paired = by_text(claims, "With DA, JAD helps more")
    assert "PROPER: +1.0 s [+1.0, +1.0] (n = 10), DA better on 10 of 10 seeds" in paired.numbers
    assert paired.holds


def test_an_interval_reaching_across_the_bound_does_not_hold() -> None:
    s = summary([1, 2, 3])
    att = {1: -1.0, 2: 3.0, 3: 2.5}  # mean +1.5, s = 2.18, half-width 5.4: reaches below 0
    for seed, v in att.items():
        s.loc[(s["base_case"] == "paper-proper-da") & (s["seed"] == seed), "delta_att_s"] = v
    c = by_text(paper_claims(s), "Proper JAD reduces travel time")
    half = stats.t.ppf(0.975, 2) * np.std(list(att.values()), ddof=1) / math.sqrt(3)
    assert not c.holds and f"[{1.5 - half:+.1f}, {1.5 + half:+.1f}]" in c.numbers
    assert "above 0 on 2 of 3 seeds" in c.numbers


def test_one_seed_has_no_interval_and_says_so() -> None:
    md = results_markdown(summary([1]), [])
    assert "one seed, no interval" in md
    assert "| yes (one seed) |" in md
    assert "**Tuning seeds:**" in md  # seed 1 is a tuning seed, and the text says it
    md = results_markdown(summary([101, 102]), [])
    assert "none of these seeds is one of them" in md and "**Tuning seeds:**" not in md


def test_the_seeds_note_names_the_robustness_set_only_when_it_ran() -> None:
    s = summary([101, 102])
    sens = s.assign(base_case="sens-x", case=s["case"] + "-sens")
    both = pd.concat([s, sens], ignore_index=True)
    # a sequential section alone is not the robustness set: the note says it was left out
    md = results_markdown(both, [], ("## Sequential JAD",), robust=False)
    assert "and the robustness set on" not in md
    assert "the robustness set (`--robustness`)" in md.split("**Not in this set:**")[1]
    md = results_markdown(both, [], ("## R",), robust=True)
    assert "and the robustness set on" in md and "robustness set (`--robustness`)" not in md


def test_outcome_table_and_per_seed_table() -> None:
    s = summary([101, 102, 103], {("ue-noda", 102): "no-jam", ("oe-da", 103): "weird"})
    table = outcome_table(s)
    head = table.splitlines()[0]
    assert head == ("| case | seeds | proper | under | over | not-dispatched | not-engaged | no-jam "
                    "| none | weird | missing |")  # fmt: skip
    assert "| paper-ue-noda | 3 | 0 | 2 | 0 | 0 | 0 | 1 | 0 | 0 | 0 |" in table
    assert "| paper-oe-da | 3 | 2 | 0 | 0 | 0 | 0 | 0 | 0 | 1 | 0 |" in table
    md = results_markdown(s, [])
    # the per-seed rows carry the runs' own numbers
    for row in s.itertuples():
        line = next(ln for ln in md.splitlines() if ln.startswith(f"| {row.case} "))
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert cells[1] == str(row.seed) and cells[3] == row.outcome, line
        assert f"{row.delta_att_s:.2f}" in cells and f"{row.plan_error_s:.2f}" in cells, line


def test_sensitivity_claims_per_seed() -> None:
    rows = []
    for seed in (1, 2, 3):
        for i in range(4):
            for da in (False, True):
                bad = seed == 3 and da and i == 0  # seed 3: one DA point deteriorates
                rows.append({"base_case": f"sens-{i}-{da}", "seed": seed, "da": da,
                             "outcome": "proper" if da or i == 0 else "over",
                             "delta_att_s": -8.0 if bad else (1.0 if da else -20.0)})  # fmt: skip
    fewer, no_bad = sensitivity_claims(pd.DataFrame(rows))
    assert fewer.holds and "holds on 3 of 3 seeds" in fewer.numbers
    assert "proper without DA 3/12" in fewer.numbers and "with DA 12/12" in fewer.numbers
    assert not no_bad.holds and "holds on 2 of 3 seeds" in no_bad.numbers
    assert "with DA -8.0 s" in no_bad.numbers


def _with_oracle(seeds: list[int], att: list[float]) -> pd.DataFrame:
    s = summary(seeds)
    rows = s[s["base_case"] == "paper-proper-da"].copy()
    rows = rows.assign(base_case="paper-oracle", case=[f"paper-oracle-s{x}" for x in seeds],
                       delta_att_s=att, plan_error_s=0.0)  # fmt: skip
    return pd.concat([s, rows], ignore_index=True)


def test_the_oracle_is_the_ceiling_and_proper_with_da_is_paired_against_it() -> None:
    seeds = [101, 102, 103, 104]
    # proper with DA: −2 + s/10 = 8.1 … 8.4; an oracle 1 s better on every seed
    s = _with_oracle(seeds, [-1 + x / 10 for x in seeds])
    claims = paper_claims(s)
    ceiling = by_text(claims, "The ceiling: one AbV told the no-JAD traffic")
    assert ceiling.holds and "paper-oracle: ΔATT +9.2 s" in ceiling.numbers
    assert "above 0 on 4 of 4 seeds" in ceiling.numbers and "proper 4" in ceiling.numbers
    gap = by_text(claims, "With DA, proper JAD does as well as the oracle")
    assert not gap.holds and gap.numbers == "-1.0 s [-1.0, -1.0] (n = 4)"
    # an oracle that cannot help: the ceiling fails, and DA is not below it
    s = _with_oracle(seeds, [-3.0, 1.0, -2.0, 0.5])
    claims = paper_claims(s)
    assert not by_text(claims, "The ceiling").holds
    assert by_text(claims, "With DA, proper JAD does as well as the oracle").holds
    # the oracle is neither a DA nor a no-DA case: the −6 s claims do not count it
    s = _with_oracle(seeds, [-50.0] * 4)
    assert by_text(paper_claims(s), "With DA, no significant").holds
    assert "paper-oracle" not in by_text(paper_claims(s), "Without DA, control").numbers
    # without an oracle case there is no ceiling row (older paper sets)
    assert not [c for c in paper_claims(summary(seeds)) if c.text.startswith("The ceiling")]


def test_the_bounds_section_reads_the_twins_the_uniform_run_and_the_oracle() -> None:
    from jadsumo.experiments.bounds import bounds_markdown

    seeds = [101, 102, 103]
    s = _with_oracle(seeds, [1.0, 2.0, 3.0])
    s["delay_j_veh_h"] = np.where(s["base_case"] == "paper-oracle", 15.0, 18.0)
    s["delay_reduction_pct"] = np.where(s["base_case"] == "paper-oracle", 25.0, 10.0)
    s["att_s"] = 395.0
    twins = pd.DataFrame({"base_case": "paper-nojad", "seed": seeds, "status": "complete",
                          "att_s": [398.0, 400.0, 402.0], "delay_veh_h": 20.0})  # fmt: skip
    uniform = pd.DataFrame({"base_case": ["paper-uniform"], "seed": [1], "status": "complete",
                            "att_s": [372.0], "delay_veh_h": [2.0]})  # fmt: skip
    every = pd.concat([s.assign(status="complete"), twins, uniform], ignore_index=True)
    md = bounds_markdown(s, every)
    assert (
        "| the no-JAD twins | +400.0 [+395.0, +405.0] (n = 3) | +20.0 [+20.0, +20.0] (n = 3)" in md
    )
    assert ("| the same demand, evenly spaced (no breakdown) | 372.0 | 2.0 | at most 90 % (of "
            "the twins' mean) | at most +28.0 s (of the twins' mean) |") in md  # fmt: skip
    assert ("| one AbV told the no-JAD traffic (oracle) | +395.0 [+395.0, +395.0] (n = 3) | "
            "+15.0 [+15.0, +15.0] (n = 3) | +25.0 % [+25.0, +25.0] (n = 3) | "
            "+2.0 s [-0.5, +4.5] (n = 3) |") in md  # fmt: skip
    assert "| proper JAD with DA | +395.0" in md
    # no uniform run (or an unfinished one), no oracle: the rows are left out, not n/a
    unfinished = uniform.assign(status="failed")
    md = bounds_markdown(summary(seeds), pd.concat([twins, unfinished], ignore_index=True))
    assert "(no breakdown) |" not in md and "(oracle) |" not in md
    assert "| the no-JAD twins | +400.0" in md


def test_the_no_da_claims_say_the_priors_capacity_against_the_twins_discharge() -> None:
    """The paper's UE and OE failures without DA follow from the open loop's sag capacity
    against this truth's queue discharge; the rows say both."""
    seeds = [101, 102, 103]
    s = summary(seeds)
    for case, v, rho in (("ue-noda", 30.0, 18.0), ("oe-noda", 24.0, 15.0)):
        at = s["base_case"] == f"paper-{case}"
        s.loc[at, "v_fr_ini_mps"], s.loc[at, "rho_cr_sag_ini_veh_km"] = v, rho
        s.loc[at, "twin_sag_discharge_veh_h"] = [1940.0, 1950.0, 1960.0]  # each seed's twin
    claims = paper_claims(s)
    ue = by_text(claims, "Without DA, the UE case").numbers
    assert ue.endswith(
        "; its sag capacity v_fr,ini·ρ_cr,sag,ini = 1944 veh/h against the twins' queue "
        f"discharge +1950 veh/h [{1950 - 24.8:+.0f}, {1950 + 24.8:+.0f}] (n = 3)"
    ), ue  # t(0.975, 2)·10/√3 = 24.8
    assert "= 1296 veh/h" in by_text(claims, "Without DA, the OE case").numbers
    assert "veh/h" not in by_text(paper_claims(summary(seeds)), "Without DA, the UE").numbers
