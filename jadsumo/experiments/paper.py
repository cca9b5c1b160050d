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
from typing import Any

import pandas as pd

from jadsumo.experiments.grid import SweepCase, SweepError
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
)
SIGNIFICANT_DETERIORATION_S = -6.0  # the paper's threshold on ΔATT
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


def resolve(cases: list[Case], common: tuple[str, ...] = ()) -> list[SweepCase]:
    """Validated scenarios for the cases (raises :class:`SweepError` naming the case)."""
    out = []
    for c in cases:
        try:
            s = load_scenario(c.source, [*common, *c.overrides, f"name='{c.name}'"])
        except ScenarioError as exc:
            raise SweepError(f"case {c.name!r}: {exc}") from None
        out.append(SweepCase(c.name, s))
    return out


def paper_cases() -> list[Case]:
    """The paper's baseline and its six JAD cases (Fig. 5 and Fig. 6)."""
    return [Case(PAPER_BASELINE, PAPER_BASELINE), *(Case(c, c) for c in PAPER_CASES)]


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


def results_markdown(
    summary: pd.DataFrame, runs: list[dict[str, Any]], sections: tuple[str, ...] = ()
) -> str:
    """RESULTS.md: which of the paper's claims hold on this truth, with the numbers.

    ``summary`` is :func:`paper_summary`'s table (named cases ``paper-*`` and sensitivity rows
    ``sens-*``); ``sections`` are further Markdown sections appended (e.g. robustness).
    """
    sens = summary[summary["case"].str.startswith("sens-")]
    summary = summary[summary["case"].str.startswith("paper-")]
    by = summary.set_index("case")

    def get(case: str, col: str) -> Any:
        return by.loc[case, col] if case in by.index else None

    def fmt(v: Any, unit: str = "") -> str:
        return "n/a" if v is None or (isinstance(v, float) and pd.isna(v)) else f"{v:.1f}{unit}"

    noda = summary[~summary["da"]]
    da = summary[summary["da"]]
    claims = [
        (
            "Without DA, the UE case fails by running into the jam (underestimated control)",
            get("paper-ue-noda", "outcome") == "under",
            f"UE without DA: outcome {get('paper-ue-noda', 'outcome')}, planned "
            f"{fmt(get('paper-ue-noda', 'plan_error_s'), ' s')} vs the true end time, held up "
            f"by the queue {fmt(get('paper-ue-noda', 'abv_held_up_s'), ' s')}, AbV minimum "
            f"speed {fmt(get('paper-ue-noda', 'abv_min_speed_mps'), ' m/s')}",
        ),
        (
            "Without DA, the OE case fails by arriving late (overestimated control)",
            get("paper-oe-noda", "outcome") == "over",
            f"OE without DA: outcome {get('paper-oe-noda', 'outcome')}, arrival error "
            f"{fmt(get('paper-oe-noda', 'arrival_error_s'), ' s')}",
        ),
        (
            "With DA, UE and OE both end proper",
            get("paper-ue-da", "outcome") == "proper" and get("paper-oe-da", "outcome") == "proper",
            f"UE with DA: {get('paper-ue-da', 'outcome')}; OE with DA: "
            f"{get('paper-oe-da', 'outcome')}",
        ),
        (
            "Without DA, control failures can deteriorate traffic significantly (ΔATT < −6 s)",
            bool(noda["significant_deterioration"].any()),
            "ΔATT without DA: "
            + ", ".join(f"{r.case}: {fmt(r.delta_att_s, ' s')}" for r in noda.itertuples()),
        ),
        (
            "With DA, no significant deterioration",
            not bool(da["significant_deterioration"].any()),
            "ΔATT with DA: "
            + ", ".join(f"{r.case}: {fmt(r.delta_att_s, ' s')}" for r in da.itertuples()),
        ),
        (
            "Proper JAD without DA (27.0 / 23.0 / 18.0) is proper (paper Fig. 5(a)-ii)",
            get("paper-proper-noda", "outcome") == "proper",
            f"outcome {get('paper-proper-noda', 'outcome')}, arrival error "
            f"{fmt(get('paper-proper-noda', 'arrival_error_s'), ' s')}",
        ),
        (
            "Proper JAD reduces travel time (ΔATT > 0)",
            (get("paper-proper-da", "delta_att_s") or -1.0) > 0,
            f"ΔATT proper with DA: {fmt(get('paper-proper-da', 'delta_att_s'), ' s')}",
        ),
    ]
    lines = [
        "# The paper's experiments on this truth",
        "",
        "Generated by `jadsumo paper`. ΔATT = ATT_nj − ATT_j [s/veh], ΔAFC = AFC_nj − AFC_j",
        "[ml/veh] (VT-Micro) over the common vehicle set (inserted in the ATT window, left the",
        "road in both runs); positive = JAD helped. Outcome: `over` = arrived > 30 s late;",
        "`under` = ran into the jam (speed below v_si_min, or planned > 30 s early and braked",
        "by the queue ahead harder than slow-in does); else `proper`.",
        "",
        "| claim of the paper | holds here | numbers |",
        "|---|---|---|",
    ]
    if len(sens):
        tally = {
            da: sens[sens["da"] == da]["outcome"].value_counts().to_dict() for da in (False, True)
        }
        n_proper = {da: int(tally[da].get("proper", 0)) for da in tally}
        n_all = {da: int((sens["da"] == da).sum()) for da in tally}
        claims.append(
            (
                "Over the sensitivity grid, DA reduces control failures",
                n_proper[True] > n_proper[False],
                f"proper without DA: {n_proper[False]}/{n_all[False]} {tally[False]}; with DA: "
                f"{n_proper[True]}/{n_all[True]} {tally[True]}",
            )
        )
        worst = {da: sens[sens["da"] == da]["delta_att_s"].min() for da in (False, True)}
        claims.append(
            (
                "Over the sensitivity grid, DA prevents significant deteriorations",
                not bool(sens[sens["da"]]["significant_deterioration"].any()),
                f"worst ΔATT without DA {fmt(worst[False], ' s')}, with DA "
                f"{fmt(worst[True], ' s')}",
            )
        )
    lines += [f"| {c} | {'yes' if ok else '**no**'} | {n} |" for c, ok, n in claims]
    cols = [c for c in TABLE_COLUMNS if c in summary.columns]
    table = summary[cols].to_markdown(index=False, floatfmt=".2f")
    lines += ["", "## The paper's cases", "", table]
    if len(sens):
        lines += ["", "## Sensitivity grid (initial v_fr, ρ_cr,nor, ρ_cr,sag)", ""]
        lines += [sens[cols].to_markdown(index=False, floatfmt=".2f")]
    for section in sections:
        lines += ["", section.rstrip()]
    lines += [""]
    failed = [r for r in runs if r["status"] == "failed"]
    if failed:
        lines += ["## Failed runs", ""] + [f"- {r['case']}: {r['error']}" for r in failed]
    return "\n".join(lines) + "\n"
