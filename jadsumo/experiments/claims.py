"""The paper's claims judged over seeds (``/work/shared/EVALUATION.md``): each claim is checked
on every seed, and holds overall only by its stated rule.

Two kinds of rule, written next to each claim in ``RESULTS.md``:

* a **share** rule for a yes/no claim about one seed (an outcome): it holds on at least
  :data:`HOLDS_SHARE` of the seeds (9 of 10; with 3 seeds, all 3). A seed whose run is missing
  or failed counts as not holding.
* an **interval** rule for a number: the 95 % Student-t interval over seeds lies beyond the
  bound (lower end above it, or upper end below it), computed on the per-seed *difference*
  where two cases are compared (DA against no DA, paired by seed). With one seed there is no
  interval: the value itself is compared and the verdict says "one seed".

Only ``proper`` counts as a success; ``not-dispatched``, ``not-engaged``, ``no-jam`` and ``none``
never do.
The input is the paper summary (:func:`jadsumo.experiments.sweep.summarise`), with the
``base_case`` and ``seed`` columns; a metric a run does not have is NaN.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import pandas as pd

from jadsumo.analysis.replication import (
    Interval,
    format_interval,
    format_share,
    mean_interval,
    paired_difference,
)

HOLDS_SHARE = 0.9
SIGNIFICANT_DETERIORATION_S = -6.0  # the paper's threshold on ΔATT
_DA = (False, True)
ORACLE = "paper-oracle"  # the named reference case told the twin's true traffic
SHARE_RULE = f"holds on ≥ {HOLDS_SHARE:.0%} of seeds"


@dataclass(frozen=True)
class Claim:
    """One claim: its text, the rule that decides it, the verdict and the numbers."""

    text: str
    rule: str
    holds: bool
    numbers: str
    one_seed: bool = False

    def verdict(self) -> str:
        word = "yes" if self.holds else "**no**"
        return f"{word} (one seed)" if self.one_seed else word


class BySeed:
    """A summary's values by (case, seed): ``get(case, column)`` lists them in seed order."""

    def __init__(self, summary: pd.DataFrame) -> None:
        self.rows = summary.set_index(["base_case", "seed"]) if len(summary) else None
        self.seeds = sorted(int(s) for s in summary["seed"].unique()) if len(summary) else []

    def get(self, case: str, col: str) -> list[Any]:
        out: list[Any] = []
        for s in self.seeds:
            key = (case, s)
            if self.rows is None or key not in self.rows.index or col not in self.rows.columns:
                out.append(None)
                continue
            v = self.rows.loc[key, col]
            out.append(None if _missing(v) else v)
        return out


def _missing(v: Any) -> bool:
    return v is None or (isinstance(v, float) and math.isnan(v))


def share_claim(text: str, flags: list[bool], numbers: str) -> Claim:
    """A yes/no claim per seed, judged by :data:`HOLDS_SHARE`."""
    k, n = sum(flags), len(flags)
    holds = n > 0 and k >= HOLDS_SHARE * n
    return Claim(text, SHARE_RULE, holds, f"{format_share(k, n)}; {numbers}")


def beyond(iv: Interval, bound: float, above: bool) -> bool:
    """The interval lies above (``above``) or below ``bound``; with one seed, the value."""
    if iv.n == 0:
        return False
    if not iv.has_interval:
        return iv.mean > bound if above else iv.mean < bound
    return iv.low > bound if above else iv.high < bound


def count_outcomes(values: list[Any]) -> str:
    """``proper 7, under 2, no-jam 1`` over seeds (a missing outcome as ``missing``)."""
    tally: dict[str, int] = {}
    for v in values:
        key = "missing" if _missing(v) else str(v)
        tally[key] = tally.get(key, 0) + 1
    return ", ".join(f"{k} {n}" for k, n in sorted(tally.items(), key=lambda kv: -kv[1]))


def _outcome_claim(
    by: BySeed, text: str, case: str, want: str, extra: str, col: str, why: str = ""
) -> Claim:
    outcomes = by.get(case, "outcome")
    flags = [o == want for o in outcomes]
    iv = mean_interval(by.get(case, col))
    return share_claim(text, flags, f"outcomes {count_outcomes(outcomes)}; {extra} {fmt(iv)}{why}")


def fmt(iv: Interval, unit: str = " s") -> str:
    """An interval for a table cell (:func:`format_interval`, seconds by default)."""
    return format_interval(iv, unit)


def finite_values(by: BySeed, cases: tuple[str, ...], col: str) -> list[float]:
    """The finite values of ``col`` over ``cases`` and their seeds (missing ones left out)."""
    vals = [by.get(c, col) for c in cases]
    return [float(v) for vs in vals for v in vs if v is not None and math.isfinite(float(v))]


def capacity_against_discharge(by: BySeed, case: str) -> str:
    """Why the open loop's plan is early or late: its sag capacity v_fr,ini·ρ_cr,sag,ini
    against the queue discharge the twins' loops showed (``twin_sag_discharge_veh_h``); a
    capacity above the discharge predicts a jam that ends too soon (``under``), below it one
    that lasts too long (``over``). Empty without the numbers."""
    v = finite_values(by, (case,), "v_fr_ini_mps")
    rho = finite_values(by, (case,), "rho_cr_sag_ini_veh_km")
    q = finite_values(by, (case,), "twin_sag_discharge_veh_h")
    if not (v and rho and q):
        return ""
    cap = v[0] * rho[0] * 3.6  # m/s × veh/km → veh/h
    iv = mean_interval(q)
    return (
        f"; its sag capacity v_fr,ini·ρ_cr,sag,ini = {cap:.0f} veh/h against the twins' queue "
        f"discharge {format_interval(iv, ' veh/h', 0)}"
    )


def paper_claims(named: pd.DataFrame) -> list[Claim]:
    """The claims about the paper's named cases over the seeds of ``named``."""
    by = BySeed(named)
    att = {c: mean_interval(by.get(c, "delta_att_s")) for c in _cases(named)}
    noda = [c for c in att if c.endswith("-noda")]
    da = [c for c in att if c.endswith("-da")]
    bound = SIGNIFICANT_DETERIORATION_S
    ue_da = by.get("paper-ue-da", "outcome")
    ue_oe = [
        a == "proper" and b == "proper"
        for a, b in zip(ue_da, by.get("paper-oe-da", "outcome"), strict=True)
    ]
    claims = [
        _outcome_claim(by, "Without DA, the UE case fails by running into the jam "
                       "(underestimated control)", "paper-ue-noda", "under",
                       "plan error", "plan_error_s",
                       capacity_against_discharge(by, "paper-ue-noda")),
        _outcome_claim(by, "Without DA, the OE case fails by arriving late (overestimated "
                       "control)", "paper-oe-noda", "over", "arrival error", "arrival_error_s",
                       capacity_against_discharge(by, "paper-oe-noda")),
        share_claim("With DA, UE and OE both end proper", ue_oe,
                    f"UE with DA: {count_outcomes(by.get('paper-ue-da', 'outcome'))}; OE with "
                    f"DA: {count_outcomes(by.get('paper-oe-da', 'outcome'))}"),
        interval_claim(
            f"Without DA, control failures can deteriorate traffic significantly "
            f"(ΔATT < {bound:g} s)",
            f"some no-DA case's ΔATT interval lies below {bound:g} s",
            any(beyond(att[c], bound, above=False) for c in noda),
            [att[c] for c in noda], _att_list(by, noda, lambda x: x < bound, f"below {bound:g} s"),
        ),
        interval_claim(
            "With DA, no significant deterioration",
            f"every DA case's ΔATT interval lies above {bound:g} s",
            bool(da) and all(beyond(att[c], bound, above=True) for c in da),
            [att[c] for c in da], _att_list(by, da, lambda x: x >= bound, f"above {bound:g} s"),
        ),
        _outcome_claim(by, "Proper JAD without DA (27.0 / 23.0 / 18.0) is proper (paper Fig. "
                       "5(a)-ii)", "paper-proper-noda", "proper", "arrival error",
                       "arrival_error_s"),
        interval_claim(
            "Proper JAD reduces travel time (ΔATT > 0)",
            "the ΔATT interval of proper with DA lies above 0",
            beyond(att.get("paper-proper-da", mean_interval([])), 0.0, above=True),
            [att.get("paper-proper-da", mean_interval([]))],
            _att_list(by, ["paper-proper-da"], lambda x: x > 0, "above 0"),
        ),
    ]  # fmt: skip
    claims.append(_paired_claim(by))
    if ORACLE in att:
        claims += _oracle_claims(by)
    return claims


def _oracle_claims(by: BySeed) -> list[Claim]:
    """The ceiling: what one AbV reaches when it is told the twin's true traffic (trigger and
    t_ep from the twin), and how far proper JAD with DA stays below it, paired by seed."""
    att = mean_interval(by.get(ORACLE, "delta_att_s"))
    afc = mean_interval(by.get(ORACLE, "delta_afc_ml"))
    gap = paired_difference(by.get("paper-proper-da", "delta_att_s"), by.get(ORACLE, "delta_att_s"))
    return [
        interval_claim(
            "The ceiling: one AbV told the no-JAD traffic (oracle: trigger and t_ep from the "
            "twin, no estimate) reduces travel time (ΔATT > 0)",
            "the ΔATT interval of the oracle lies above 0",
            beyond(att, 0.0, above=True), [att],
            _att_list(by, [ORACLE], lambda x: x > 0, "above 0")
            + f"; ΔAFC {fmt(afc, ' ml')}; outcomes {count_outcomes(by.get(ORACLE, 'outcome'))}",
        ),
        interval_claim(
            "With DA, proper JAD does as well as the oracle (ΔATT with DA − oracle, paired by "
            "seed)",
            "the paired difference's upper end ≥ 0",
            gap.n > 0 and gap.high >= 0.0, [gap], fmt(gap),
        ),
    ]  # fmt: skip


def _cases(summary: pd.DataFrame) -> list[str]:
    return list(dict.fromkeys(summary["base_case"]))


def interval_claim(text: str, rule: str, holds: bool, ivs: list[Interval], numbers: str) -> Claim:
    one = any(iv.n == 1 for iv in ivs)
    return Claim(text, f"95 % interval over seeds: {rule}", holds, numbers, one_seed=one)


def _att_list(by: BySeed, cases: list[str], ok: Callable[[float], bool], what: str) -> str:
    """``paper-oe-noda: −89.9 s [..] (n = 10), below on 10 of 10 seeds; ...``."""
    parts = []
    for c in cases:
        vals = by.get(c, "delta_att_s")
        k = sum(1 for v in vals if v is not None and ok(float(v)))
        parts.append(f"{c}: ΔATT {fmt(mean_interval(vals))}, {what} on {k} of {len(vals)} seeds")
    return "; ".join(parts)


def _paired_claim(by: BySeed) -> Claim:
    """DA against no DA, paired by seed: the interval of ΔATT_DA − ΔATT_noDA per setting."""
    parts, holds, ivs = [], True, []
    for setting in ("proper", "ue", "oe"):
        a = by.get(f"paper-{setting}-da", "delta_att_s")
        b = by.get(f"paper-{setting}-noda", "delta_att_s")
        iv = paired_difference(a, b)
        ivs.append(iv)
        k = sum(1 for x, y in zip(a, b, strict=True) if x is not None and y is not None and x > y)
        holds = holds and beyond(iv, 0.0, above=True)
        parts.append(f"{setting.upper()}: {fmt(iv)}, DA better on {k} of {len(a)} seeds")
    return interval_claim(
        "With DA, JAD helps more than without DA (ΔATT with DA − without, paired by seed)",
        "the paired difference's interval lies above 0 for proper, UE and OE",
        holds, ivs, "; ".join(parts),
    )  # fmt: skip


def sensitivity_claims(sens: pd.DataFrame) -> list[Claim]:
    """The claims about the sensitivity grid, one verdict per seed over all its points."""
    seeds = sorted(int(s) for s in sens["seed"].unique())
    fewer, no_bad = [], []
    n_proper = {False: 0, True: 0}
    total = {False: 0, True: 0}
    for s in seeds:
        rows = sens[sens["seed"] == s]
        k = {da: int((rows[rows["da"] == da]["outcome"] == "proper").sum()) for da in _DA}
        for da in _DA:
            n_proper[da] += k[da]
            total[da] += int((rows["da"] == da).sum())
        fewer.append(k[True] > k[False])
        att = rows[rows["da"].astype(bool)]["delta_att_s"].astype(float)
        no_bad.append(bool(att.notna().all() and (att >= SIGNIFICANT_DETERIORATION_S).all()))
    tally = {da: count_outcomes(list(sens[sens["da"] == da]["outcome"])) for da in _DA}
    worst = {da: sens[sens["da"] == da]["delta_att_s"].astype(float).min() for da in _DA}
    return [
        share_claim(
            "Over the sensitivity grid, DA reduces control failures (more points proper with "
            "DA than without, per seed)",
            fewer,
            f"proper without DA {n_proper[False]}/{total[False]} ({tally[False]}); with DA "
            f"{n_proper[True]}/{total[True]} ({tally[True]}) over all points and seeds",
        ),
        share_claim(
            "Over the sensitivity grid, DA prevents significant deteriorations (no DA point "
            f"with ΔATT < {SIGNIFICANT_DETERIORATION_S:g} s, per seed)",
            no_bad,
            f"worst ΔATT without DA {worst[False]:.1f} s, with DA {worst[True]:.1f} s over all "
            "seeds",
        ),
    ]
