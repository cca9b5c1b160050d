"""Named experiment sets: the paper's cases and its sensitivity grid on one shared truth.

Every case is an ordinary run (:func:`jadsumo.experiments.run.run_scenario`) executed by
:mod:`jadsumo.experiments.executors` (one process per run, locally or on Ray) through the sweep
machinery of
:mod:`jadsumo.experiments.sweep`: the JAD cases are scored against the one shared no-JAD run
(``paper-nojad``), which has the same seed, arrivals and AbV departure; complete runs are not
run again (resume); a failed run is reported with its error and does not stop the others.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, get_args

import pandas as pd

from jadsumo.analysis.outcome import RunOutcome
from jadsumo.analysis.replication import format_interval, mean_interval
from jadsumo.experiments.claims import (
    HOLDS_SHARE,
    ORACLE,
    SIGNIFICANT_DETERIORATION_S,
    paper_claims,
    sensitivity_claims,
)
from jadsumo.experiments.grid import SweepCase, SweepError
from jadsumo.experiments.seeds import format_seeds, seeded_name
from jadsumo.scenario.errors import ScenarioError
from jadsumo.scenario.loading import load_scenario

PAPER_BASELINE = "paper-nojad"
PAPER_CASES = (
    "paper-proper-noda",
    "paper-proper-da",
    "paper-ue-noda",
    "paper-ue-da",
    "paper-oe-noda",
    "paper-oe-da",
    ORACLE,
)
#: the DA cases again with the toolkit's own options (docs/models.md) beside the paper's,
#: judged by the same targets: the case suffix -> (its overrides, what it changes). "count":
#: the end time from the loops' counts; "clw": that, the loops' confirmation of the trigger
#: and the loops' waypoints
VARIANTS: dict[str, tuple[tuple[str, ...], str]] = {
    "count": (
        ("jad.end_time='count'",),
        'the count end time (`jad.end_time = "count"`: t_ep from the loops\' counts instead '
        "of the shadow)",
    ),
    "clw": (
        ("jad.end_time='count'", "jad.trigger_confirm='loop'", "jad.waypoints='loops'"),
        'the count end time, the trigger confirmed by a loop (`jad.trigger_confirm = "loop"`) '
        'and the loops\' waypoints (`jad.waypoints = "loops"`)',
    ),
}


def variant_cases(suffix: str) -> tuple[str, ...]:
    """The three DA cases of a :data:`VARIANTS` entry: ``paper-{proper,ue,oe}-da-<suffix>``."""
    return tuple(f"paper-{c}-da-{suffix}" for c in ("proper", "ue", "oe"))


def parse_variants(spec: str) -> tuple[str, ...]:
    """The :data:`VARIANTS` that ``spec`` names (``jadsumo paper --variants``): a comma list of
    their names, ``all`` or ``none``; raises :class:`SweepError` naming the allowed values."""
    names = [n for n in spec.replace(" ", "").split(",") if n]
    if names == ["all"]:
        return tuple(VARIANTS)
    if names == ["none"]:
        return ()
    bad = [n for n in names if n not in VARIANTS]
    if bad or not names or len(set(names)) < len(names):
        raise SweepError(
            f"--variants {spec!r}: allowed: a comma list of {', '.join(VARIANTS)} (each once), "
            "all or none"
        )
    return tuple(n for n in VARIANTS if n in names)  # in the table's order


#: the seeds the named cases are reported on by default: 101–110, ten seeds no preset, test or
#: calibration touched (the presets were tuned on seeds 1–6, the AbV departure on seed 1)
PAPER_SEEDS = tuple(range(101, 111))
#: how many of the seeds the sensitivity grid and the robustness set run on by default
SENSITIVITY_SEED_COUNT = 3
#: the sensitivity grid of initial values around the proper ones (27.0 m/s, 23.0 / 18.0 veh/km):
#: v_fr,ini from the OE to the UE value, ρ_cr,sag,ini from the OE value up by the same step
SENSITIVITY: dict[str, dict[str, tuple[float, ...]]] = {
    "small": {
        "ctm.v_fr_mps": (24.0, 27.0, 30.0),
        "ctm.rho_cr_nor_veh_km": (23.0,),
        "ctm.rho_cr_sag_veh_km": (15.0, 18.0, 21.0),
    },
    "full": {
        "ctm.v_fr_mps": (24.0, 27.0, 30.0),
        "ctm.rho_cr_nor_veh_km": (20.0, 23.0, 26.0),
        "ctm.rho_cr_sag_veh_km": (15.0, 18.0, 21.0),
    },
    "none": {},
}


@dataclass(frozen=True)
class Case:
    """One case of an experiment: a scenario source (preset or file), overrides and its name."""

    name: str
    source: str
    overrides: tuple[str, ...] = ()
    base_case: str | None = None


def replicate(cases: list[Case], seeds: tuple[int, ...]) -> list[Case]:
    """Every case at every seed (``seed=<s>`` last among its overrides), named
    ``<case>-s<seed>``, case by case in seed order."""
    return [
        Case(seeded_name(c.name, s), c.source, (*c.overrides, f"seed={s}"), c.name)
        for c in cases
        for s in seeds
    ]


def resolve(cases: list[Case], common: tuple[str, ...] = ()) -> list[SweepCase]:
    """Validated scenarios for the cases (raises :class:`SweepError` naming the case)."""
    out = []
    for c in cases:
        try:
            s = load_scenario(c.source, [*common, *c.overrides, f"name='{c.name}'"])
        except ScenarioError as exc:
            raise SweepError(f"case {c.name!r}: {exc}") from None
        out.append(SweepCase(c.name, s, base_case=c.base_case))
    return out


def paper_cases(variants: tuple[str, ...] = tuple(VARIANTS), oracle: bool = True) -> list[Case]:
    """The paper's baseline, its six JAD cases (Fig. 5 and Fig. 6), with ``oracle`` the
    oracle's reference (:data:`~jadsumo.experiments.claims.ORACLE`: one AbV told the twin's
    true traffic, the ceiling of the control design on this truth; not a case of Fig. 6; it
    runs its own twin, so it costs two runs), and the DA cases with the toolkit's options (the
    ``variants`` of :data:`VARIANTS`, default all; not in Fig. 6 either)."""
    options = [
        Case(c, c.removesuffix(f"-{suffix}"), VARIANTS[suffix][0])
        for suffix in variants
        for c in variant_cases(suffix)
    ]
    named = [c for c in PAPER_CASES if oracle or c != ORACLE]
    return [Case(PAPER_BASELINE, PAPER_BASELINE), *(Case(c, c) for c in named), *options]


def sensitivity_cases(level: str = "small") -> list[Case]:
    """The sensitivity grid over initial (v_fr, ρ_cr,nor, ρ_cr,sag), each without and with DA.

    Grid points equal to a named paper case (proper, UE) are left out: the named case is that
    point. Names: ``sens-v<v>-nor<ρ>-sag<ρ>-{noda,da}``.
    """
    if level not in SENSITIVITY:
        raise SweepError(f"--sensitivity {level!r}: allowed: {', '.join(SENSITIVITY)}")
    grid = SENSITIVITY[level]
    if not grid:
        return []
    named = {
        (27.0, 23.0, 18.0),  # proper
        (30.0, 23.0, 18.0),  # UE
        (24.0, 26.0, 15.0),  # OE
    }
    out = []
    for v in grid["ctm.v_fr_mps"]:
        for nor in grid["ctm.rho_cr_nor_veh_km"]:
            for sag in grid["ctm.rho_cr_sag_veh_km"]:
                if (v, nor, sag) in named:
                    continue
                for da in ("noda", "da"):
                    out.append(
                        Case(
                            f"sens-v{v:g}-nor{nor:g}-sag{sag:g}-{da}",
                            f"paper-proper-{da}",
                            (
                                f"ctm.v_fr_mps={v}",
                                f"ctm.rho_cr_nor_veh_km={nor}",
                                f"ctm.rho_cr_sag_veh_km={sag}",
                            ),
                        )
                    )
    return out


def paper_summary(summary: pd.DataFrame) -> pd.DataFrame:
    """The sweep summary's JAD rows with the paper's significance mark (ΔATT < −6 s)."""
    jad = summary[summary["jad"]].copy()
    jad["significant_deterioration"] = jad["delta_att_s"].fillna(0.0).astype(float) < (
        SIGNIFICANT_DETERIORATION_S
    )
    return jad.reset_index(drop=True)


TABLE_COLUMNS = [
    "case",
    "seed",
    "v_fr_ini_mps",
    "rho_cr_nor_ini_veh_km",
    "rho_cr_sag_ini_veh_km",
    "da",
    "outcome",
    "arrival_error_s",
    "plan_error_s",
    "abv_held_up_s",
    "delta_att_s",
    "delta_afc_ml",
    "density_rmse_veh_km",
]


#: the numbers averaged over seeds in RESULTS.md: (column, label, unit)
MEAN_COLUMNS = (
    ("delta_att_s", "ΔATT", " s"),
    ("delta_afc_ml", "ΔAFC", " ml"),
    ("arrival_error_s", "arrival error", " s"),
    ("plan_error_s", "plan error", " s"),
    ("density_rmse_veh_km", "density RMSE", " veh/km"),
)
TUNING_SEEDS = frozenset(range(1, 7))  # the seeds the presets were tuned on

#: RESULTS.md's title and what the numbers mean
_RESULTS_INTRO = [
    "# The paper's experiments on this truth",
    "",
    "Generated by `jadsumo paper`. ΔATT = ATT_nj − ATT_j [s/veh], ΔAFC = AFC_nj − AFC_j",
    "[ml/veh] (VT-Micro) over the common vehicle set (inserted in the ATT window, left the",
    "road in both runs); positive = JAD helped. Outcome: `over` = arrived > 30 s late;",
    "`under` = ran into the jam (speed below v_si_min, or planned > 30 s early and braked",
    "by the queue ahead harder than slow-in does); else `proper`. Only `proper` is a",
    "success; `not-dispatched`, `not-engaged`, `no-jam` and `none` are counted apart and",
    "never as success.",
]


def _seeds_note(named: pd.DataFrame, sens: pd.DataFrame, robust: bool) -> list[str]:
    """Which seeds the results stand on, and whether any of them is a tuning seed."""
    seeds = {int(s) for s in named["seed"]} if len(named) else set()
    other = {int(s) for s in sens["seed"]} if len(sens) else set()
    rest = "the sensitivity grid" + (" and the robustness set" if robust else "")
    lines = [
        "",
        f"**Seeds.** The named cases on seeds {format_seeds(tuple(seeds))} ({len(seeds)})"
        + (", " if other else "")
        + (f"{rest} on {format_seeds(tuple(other))}. " if other else ". ")
        + "Every seed has its own no-JAD twin (`paper-nojad-s<seed>`). Each claim is "
        "judged over seeds by the rule beside it: a yes/no claim holds when it holds on at "
        f"least {HOLDS_SHARE:.0%} of the seeds (a missing run counts as not holding), a number "
        "when its 95 % Student-t interval over seeds (t·s/√n) lies beyond the bound; DA "
        "against no DA is the interval of the per-seed difference.",
    ]
    tuned = sorted((seeds | other) & TUNING_SEEDS)
    if tuned:
        lines += [
            "",
            f"**Tuning seeds:** the presets were tuned on seeds 1–6 (the AbV departure on seed "
            f"1), and {format_seeds(tuple(tuned))} among these are such seeds: read them as "
            "calibration, not as evidence.",
        ]
    else:
        lines += [
            "",
            "The presets were tuned on seeds 1–6 (the AbV departure of 1 830 s on seed 1); "
            "none of these seeds is one of them.",
        ]
    return lines + _not_run_note(named, sens, robust)


def _not_run_note(named: pd.DataFrame, sens: pd.DataFrame, robust: bool) -> list[str]:
    """The parts of the full paper set this one left out, and how to add them."""
    cases = set(named["base_case"]) if len(named) else set()
    parts = {
        "the oracle (`--oracle`)": ORACLE in cases,
        "the option variants (`--variants all`)": any(c.split("-")[-1] in VARIANTS for c in cases),
        "the sensitivity grid (`--sensitivity small`)": len(sens) > 0,
        "the robustness set (`--robustness`)": robust,
    }
    missing = [what for what, ran in parts.items() if not ran]
    if not missing:
        return []
    return [
        "",
        f"**Not in this set:** {', '.join(missing)}; their claims and sections are absent, "
        "not failed. `jadsumo paper --full` runs them all (312 runs, about 70 minutes on 2 cores).",
    ]


def outcome_table(summary: pd.DataFrame) -> str:
    """Per case, how many seeds ended in each outcome (``missing``: no outcome scored)."""
    known = list(get_args(RunOutcome))
    found = {str(o) for o in summary["outcome"].dropna()} - set(known)
    kinds = [*known, *sorted(found), "missing"]
    lines = ["| case | seeds | " + " | ".join(kinds) + " |", "|---" * (len(kinds) + 2) + "|"]
    for case, rows in summary.groupby("base_case", sort=False):
        out = rows["outcome"].where(rows["outcome"].notna(), "missing").astype(str)
        counts = [int((out == k).sum()) for k in kinds]
        lines.append(f"| {case} | {len(rows)} | " + " | ".join(map(str, counts)) + " |")
    return "\n".join(lines)


def means_table(summary: pd.DataFrame) -> str:
    """Per case, the mean and 95 % interval over seeds of :data:`MEAN_COLUMNS`."""
    cols = [c for c in MEAN_COLUMNS if c[0] in summary.columns]
    head = "| case | " + " | ".join(label for _, label, _ in cols) + " |"
    lines = [head, "|---" * (len(cols) + 1) + "|"]
    for case, rows in summary.groupby("base_case", sort=False):
        cells = [format_interval(mean_interval(list(rows[c])), unit) for c, _, unit in cols]
        lines.append(f"| {case} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _per_seed(summary: pd.DataFrame) -> str:
    cols = [c for c in TABLE_COLUMNS if c in summary.columns]
    order = {c: k for k, c in enumerate(dict.fromkeys(summary["base_case"]))}
    rows = summary.assign(_k=summary["base_case"].map(order))
    rows = rows.sort_values(["_k", "seed"], kind="stable")
    return str(rows[cols].to_markdown(index=False, floatfmt=".2f"))


def results_markdown(
    summary: pd.DataFrame,
    runs: list[dict[str, Any]],
    sections: tuple[str, ...] = (),
    robust: bool | None = None,
) -> str:
    """RESULTS.md: which of the paper's claims hold on this truth over seeds, with the numbers.

    ``summary`` is :func:`paper_summary`'s table (named cases ``paper-*`` and sensitivity rows
    ``sens-*``, with ``base_case`` and ``seed``); ``sections`` are further Markdown sections
    appended (e.g. sequential JAD, robustness); ``robust`` says whether the robustness set
    ran (default: whether there are sections).
    """
    sens = summary[summary["base_case"].str.startswith("sens-")]
    named = summary[summary["base_case"].str.startswith("paper-")]
    claims = paper_claims(named) + (sensitivity_claims(sens) if len(sens) else [])
    robust = bool(sections) if robust is None else robust
    lines = [*_RESULTS_INTRO, *_seeds_note(named, sens, robust), ""]
    lines += ["| claim of the paper | rule | holds here | numbers |", "|---|---|---|---|"]
    lines += [f"| {c.text} | {c.rule} | {c.verdict()} | {c.numbers} |" for c in claims]
    lines += ["", "## The paper's cases", "", "Outcomes over seeds:", "", outcome_table(named)]
    lines += ["", "Mean over seeds [95 % interval]:", "", means_table(named)]
    lines += ["", "Per seed:", "", _per_seed(named)]
    if len(sens):
        lines += ["", "## Sensitivity grid (initial v_fr, ρ_cr,nor, ρ_cr,sag)", ""]
        lines += ["Outcomes over seeds:", "", outcome_table(sens), ""]
        lines += ["Mean over seeds [95 % interval]:", "", means_table(sens), ""]
        lines += ["Per seed:", "", _per_seed(sens)]
    for section in sections:
        lines += ["", section.rstrip()]
    lines += [""]
    failed = [r for r in runs if r["status"] == "failed"]
    if failed:
        lines += ["## Failed runs", ""] + [f"- {r['case']}: {r['error']}" for r in failed]
    return "\n".join(lines) + "\n"
