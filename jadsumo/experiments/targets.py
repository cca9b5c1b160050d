"""The DA controller's own targets, judged on the paper set's reporting seeds: not the paper's
claims (:mod:`jadsumo.experiments.claims`) but what JAD with DA must reach here to count as a
result over seeds, each with its rule and the numbers.

* **Proper with DA:** ``proper`` in at least :data:`PROPER_SHARE` of the (case, seed) pairs
  of the three DA cases (proper, UE and OE initial parameters).
* **ΔATT with DA:** for each DA case, mean ΔATT ≥ 0 and the lower end of its 95 % interval
  above :data:`ATT_LOW_S`.
* **ΔAFC with DA:** for each DA case, mean ΔAFC > 0.
* **An unbiased end point:** the last prediction's error (t_ep − the twin AbV's true end
  time), pooled over the DA cases and seeds of the dispatched runs: |mean| ≤
  :data:`PLAN_MEAN_S`, standard deviation ≤ :data:`PLAN_SD_S`.
* **Not held up:** the DA AbV slowed by the queue ahead for at most :data:`HELD_UP_S` in
  every dispatched run.
* **Without DA, UE and OE fail:** each ends in its failure of the paper (UE ``under``, OE
  ``over``) on at least :data:`FAIL_SHARE` of the seeds.

A missing run counts against a share; numbers are over the runs that have them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from jadsumo.analysis.replication import mean_interval
from jadsumo.experiments.claims import (
    BySeed,
    Claim,
    capacity_against_discharge,
    count_outcomes,
    finite_values,
    fmt,
    interval_claim,
)

DA_CASES = ("paper-proper-da", "paper-ue-da", "paper-oe-da")
PROPER_SHARE = 0.95
ATT_LOW_S = -1.0
PLAN_MEAN_S, PLAN_SD_S = 5.0, 8.0
HELD_UP_S = 2.0
FAIL_SHARE = 0.8
#: the no-DA cases and the failure the paper reports for each
NODA_FAILURES = (("paper-ue-noda", "under"), ("paper-oe-noda", "over"))


def _share(text: str, rule: str, flags: list[bool], need: float, numbers: str) -> Claim:
    k, n = sum(flags), len(flags)
    return Claim(text, rule, n > 0 and k >= need * n, f"{k} of {n}; {numbers}")


def target_claims(
    by: BySeed, da_cases: tuple[str, ...] = DA_CASES, noda: bool = True
) -> list[Claim]:
    """The targets over the named cases' rows of the paper summary (:class:`BySeed`): of
    ``da_cases`` (default the paper's three DA cases), and (``noda``) the no-DA failures."""
    outcomes = [o for c in da_cases for o in by.get(c, "outcome")]
    claims = [
        _share("With DA, `proper`", f"in ≥ {PROPER_SHARE:.0%} of (case, seed) pairs",
               [o == "proper" for o in outcomes], PROPER_SHARE,
               f"outcomes {count_outcomes(outcomes)}"),
    ]  # fmt: skip
    att = {c: mean_interval(by.get(c, "delta_att_s")) for c in da_cases}
    afc = {c: mean_interval(by.get(c, "delta_afc_ml")) for c in da_cases}
    claims.append(interval_claim(
        "With DA, travel time: mean ΔATT ≥ 0 for proper, UE and OE",
        f"each case's mean ≥ 0 and lower end > {ATT_LOW_S:g} s",
        all(iv.n > 0 and iv.mean >= 0.0 and iv.low > ATT_LOW_S for iv in att.values()),
        list(att.values()), "; ".join(f"{c}: {fmt(iv)}" for c, iv in att.items()),
    ))  # fmt: skip
    claims.append(Claim(
        "With DA, fuel: mean ΔAFC > 0 for proper, UE and OE", "each case's mean over seeds > 0",
        all(iv.n > 0 and iv.mean > 0.0 for iv in afc.values()),
        "; ".join(f"{c}: {fmt(iv, ' ml')}" for c, iv in afc.items()) + _accelerating(by, da_cases),
    ))  # fmt: skip
    plan = np.array(finite_values(by, da_cases, "plan_error_s"))
    sd = float(plan.std(ddof=1)) if plan.size > 1 else math.nan
    mean = float(plan.mean()) if plan.size else math.nan
    claims.append(Claim(
        "With DA, an unbiased end point: the last t_ep − the true end time, pooled",
        f"−{PLAN_MEAN_S:g} s ≤ mean ≤ +{PLAN_MEAN_S:g} s and sd ≤ {PLAN_SD_S:g} s over the "
        "dispatched runs",
        plan.size > 1 and abs(mean) <= PLAN_MEAN_S and sd <= PLAN_SD_S,
        f"mean {mean:+.1f} s, sd {sd:.1f} s (n = {plan.size})",
    ))  # fmt: skip
    held = finite_values(by, da_cases, "abv_held_up_s")
    claims.append(Claim(
        "With DA, the AbV is not held up by the queue", f"≤ {HELD_UP_S:g} s in every run",
        bool(held) and max(held) <= HELD_UP_S,
        f"max {max(held, default=math.nan):.1f} s, mean "
        f"{(sum(held) / len(held)) if held else math.nan:.1f} s (n = {len(held)})",
    ))  # fmt: skip
    for case, failure in NODA_FAILURES if noda else ():
        got = by.get(case, "outcome")
        claims.append(_share(
            f"Without DA, {case.split('-')[1].upper()} fails (`{failure}`)",
            f"on ≥ {FAIL_SHARE:.0%} of seeds", [o == failure for o in got], FAIL_SHARE,
            f"outcomes {count_outcomes(got)}" + capacity_against_discharge(by, case),
        ))  # fmt: skip
    return claims


def _accelerating(by: BySeed, da_cases: tuple[str, ...]) -> str:
    """The time the runs and their twins spent accelerating (a > 0.3 m/s²), mean per run:
    where fuel goes beyond cruising ("" for a summary without it)."""
    j, nj = (finite_values(by, da_cases, col) for col in ("accel_j_veh_h", "accel_nj_veh_h"))
    if not j or len(j) != len(nj):
        return ""
    return (
        f"; accelerating (a > 0.3 m/s²) {np.mean(j):.1f} veh·h a run against its twin's "
        f"{np.mean(nj):.1f}, more on {sum(a > b for a, b in zip(j, nj, strict=True))} of {len(j)}"
    )


def targets_markdown(
    by: BySeed, variants: Mapping[str, tuple[tuple[str, ...], str]] | None = None
) -> str:
    """The section of ``RESULTS.md``: one row per target; and, for each of ``variants``
    (a name -> its three DA cases and what they change) that has runs, the DA targets again
    over those cases."""
    lines = [
        "## Targets of JAD with DA on these seeds",
        "",
        "What JAD with DA has to reach here to count as a result over seeds (beside the "
        "paper's claims above): the share rules count (case, seed) pairs or seeds, a missing "
        "run against; the numbers are over the runs that have them.",
        "",
        "| target | rule | met | numbers |",
        "|---|---|---|---|",
    ]
    for c in target_claims(by):
        lines.append(f"| {c.text} | {c.rule} | {'yes' if c.holds else '**no**'} | {c.numbers} |")
    for name, (cases, what) in (variants or {}).items():
        if not any(o is not None for c in cases for o in by.get(c, "outcome")):
            continue
        lines += [
            "",
            f"The same targets of the DA cases with {what}: the cases `paper-*-da-{name}`, "
            "the paper presets' but for that:",
            "",
            "| target | rule | met | numbers |",
            "|---|---|---|---|",
        ]
        for c in target_claims(by, cases, noda=False):
            met = "yes" if c.holds else "**no**"
            lines.append(f"| {c.text} | {c.rule} | {met} | {c.numbers} |")
    return "\n".join(lines) + "\n"


__all__ = ["DA_CASES", "NODA_FAILURES", "target_claims", "targets_markdown"]
