"""Sequential JAD in the paper set (``jadsumo paper --sequential``): its cases, the targets of
sequential JAD judged over seeds, and the section of ``RESULTS.md``.

The cases (presets ``paper-seq-noda``, ``paper-seq-da``, ``paper-seq-oracle``) run at the
named cases' seeds, each scored against the seed's no-JAD twin. The targets (the issue's, on
seeds no preset or test uses) are judged by the rules of :mod:`jadsumo.experiments.claims`:
a number by its 95 % interval over seeds, a yes/no claim by its share of seeds, a comparison
by the interval of the per-seed difference. Where the oracle (the best the control design
reaches when it knows the no-JAD traffic) misses a target too, the section says so: the
physics of this truth, not the estimate, bounds it.
"""

from __future__ import annotations

import pandas as pd

from jadsumo.analysis.replication import mean_interval, paired_difference
from jadsumo.experiments.claims import (
    BySeed,
    Claim,
    beyond,
    count_outcomes,
    fmt,
    interval_claim,
    share_claim,
)

SEQUENTIAL_CASES = ("paper-seq-noda", "paper-seq-da", "paper-seq-oracle")
DELAY_TARGET_PCT = 30.0  # the twin's delay a sequence of AbVs should take away (with DA)
ATT_TARGET_S = 4.0  # mean ΔATT with DA

#: the numbers averaged over seeds in the section: (column, label, unit)
SEQ_MEANS = (
    ("n_abvs", "AbVs", ""),
    ("delay_reduction_pct", "delay taken away", " %"),
    ("delta_att_s", "ΔATT", " s"),
    ("delta_afc_ml", "ΔAFC", " ml"),
    ("delay_nj_veh_h", "twin's delay", " veh·h"),
)
SEQ_COLUMNS = [
    "case", "seed", "outcome", "n_abvs", "n_abv_proper", "n_abv_under", "n_abv_over",
    "n_abv_no_jam", "plan_error_s", "delay_nj_veh_h", "delay_reduction_pct", "delta_att_s",
    "delta_afc_ml",
]  # fmt: skip


def sequential_claims(seq: pd.DataFrame) -> list[Claim]:
    """The targets of sequential JAD over the seeds of ``seq`` (the sequential cases' rows of
    the paper summary)."""
    by = BySeed(seq)
    da, noda, oracle = "paper-seq-da", "paper-seq-noda", "paper-seq-oracle"
    red = {c: mean_interval(by.get(c, "delay_reduction_pct")) for c in SEQUENTIAL_CASES}
    att = {c: mean_interval(by.get(c, "delta_att_s")) for c in SEQUENTIAL_CASES}
    afc = mean_interval(by.get(da, "delta_afc_ml"))
    under = [u is not None and int(u) == 0 for u in by.get(da, "n_abv_under")]
    vs_noda = paired_difference(by.get(da, "delta_att_s"), by.get(noda, "delta_att_s"))
    vs_oracle = paired_difference(by.get(oracle, "delta_att_s"), by.get(da, "delta_att_s"))
    return [
        interval_claim(
            f"With DA, a sequence of AbVs takes away ≥ {DELAY_TARGET_PCT:g} % of the twin's delay",
            f"lower end ≥ {DELAY_TARGET_PCT:g} %",
            beyond(red[da], DELAY_TARGET_PCT, above=True), [red[da]],
            f"DA {fmt(red[da], ' %')}; oracle {fmt(red[oracle], ' %')}; no DA "
            f"{fmt(red[noda], ' %')}",
        ),
        interval_claim(
            f"With DA, mean ΔATT ≥ +{ATT_TARGET_S:g} s with the interval above 0",
            f"mean ≥ {ATT_TARGET_S:g} s and lower end > 0",
            att[da].mean >= ATT_TARGET_S and beyond(att[da], 0.0, above=True), [att[da]],
            f"DA {fmt(att[da])}; oracle {fmt(att[oracle])}; no DA {fmt(att[noda])}",
        ),
        interval_claim(
            "With DA, mean ΔAFC > 0", "lower end > 0", beyond(afc, 0.0, above=True), [afc],
            f"DA {fmt(afc, ' ml')}",
        ),
        share_claim(
            "With DA, no AbV ends `under`", under,
            f"run outcomes {count_outcomes(by.get(da, 'outcome'))}",
        ),
        interval_claim(
            "The oracle is at least as good as DA (ΔATT oracle − DA, paired by seed)",
            "upper end ≥ 0", vs_oracle.n > 0 and vs_oracle.high >= 0.0,
            [vs_oracle], fmt(vs_oracle),
        ),
        interval_claim(
            "DA is better than no DA (ΔATT DA − no DA, paired by seed)", "lower end > 0",
            beyond(vs_noda, 0.0, above=True), [vs_noda], fmt(vs_noda),
        ),
    ]  # fmt: skip


def sequential_markdown(seq: pd.DataFrame) -> str:
    """The ``RESULTS.md`` section of sequential JAD: its targets, means and per-seed table."""
    lines = [
        "## Sequential JAD (several AbVs, one after another)",
        "",
        "AbVs of the stream one after another: each dispatched by the trigger once the last "
        "has passed `jad.release_m` (p_jen), up to `jad.max_abvs`, each with its own end "
        "time from the latest estimate (`paper-seq-da`), the open loop (`paper-seq-noda`) or "
        "the twin's true traffic (`paper-seq-oracle`). A run's outcome is `under` if any AbV "
        "ran into the jam, else `over` if any left a gap, else `proper` if any absorbed one. "
        "The delay taken away is 1 − delay_JAD/delay_twin over the common vehicle set.",
        "",
        "| target | rule | holds here | numbers |",
        "|---|---|---|---|",
    ]
    lines += [f"| {c.text} | {c.rule} | {c.verdict()} | {c.numbers} |"
              for c in sequential_claims(seq)]  # fmt: skip
    cols = [c for c in SEQ_MEANS if c[0] in seq.columns]
    lines += ["", "Mean over seeds [95 % interval]:", ""]
    lines += ["| case | " + " | ".join(label for _, label, _ in cols) + " |"]
    lines += ["|---" * (len(cols) + 1) + "|"]
    for case, rows in seq.groupby("base_case", sort=False):
        cells = [fmt(mean_interval(list(rows[c])), unit) for c, _, unit in cols]
        lines.append(f"| {case} | " + " | ".join(cells) + " |")
    table = seq[[c for c in SEQ_COLUMNS if c in seq.columns]]
    lines += ["", "Per seed:", "", str(table.to_markdown(index=False, floatfmt=".2f"))]
    return "\n".join(lines) + "\n"
