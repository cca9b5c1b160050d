"""Robustness experiments (the paper's future work): JAD with DA under loop noise, loop faults and
traffic characteristics that change mid-run (rain), on the paper's shared truth.

Every JAD case is an ordinary run of ``paper-proper-da`` (or ``paper-oe-da``) with ``--set``
overrides and ``jad.twin = false``; it is scored (:func:`jadsumo.analysis.outcome.jad_metrics`)
against the
no-JAD run with the same truth, :func:`twin_of`. Loop noise and loop faults change only what the
estimator is fed, not the traffic, so those cases share the paper's baseline ``paper-nojad``;
rain changes the traffic itself, so each rain intensity has its own no-JAD twin (``paper-nojad``
with the same rain), listed among the cases.

Noise levels are multiples of the loop noise the estimator assumes (``[estimation]``
``flow_sd_veh_h`` = 150 veh/h, ``occupancy_sd_pct`` = 1 %): ×1 is noise the filter's R matches,
×2 and ×4 are under-modelled. (The ``[detectors]`` noise defaults are 0: the paper's cases feed
the loops' counts as they are, so ×0 is ``paper-proper-da`` itself, re-run under its own name.)
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from jadsumo.experiments.claims import SIGNIFICANT_DETERIORATION_S
from jadsumo.experiments.paper import PAPER_BASELINE, VARIANTS, Case
from jadsumo.scenario.model_sections import Estimation

__all__ = [
    "RAIN",
    "robustness_cases",
    "robustness_markdown",
    "robustness_summary",
    "run_command",
    "twin_of",
]

NOISE_MULTIPLES = (0, 1, 2, 4)

# Rain, from t = 1200 s (the start of the demand ramp, ~13 min before the dry sag breaks down):
# every driver keeps a longer desired time headway and a lower desired speed.
#
# * Capacity. HCM 2010 Exhibit 10-15 (freeway capacity reduction in rain, as reproduced in FHWA
#   "Guide for Highway Capacity and Operations Analysis of ATDM Strategies", FHWA-HOP-13-042,
#   App. A, Table 33): 0.10-0.25 in/h ("moderate"): mean 7.24 % (5.67-10.10 %); > 0.25 in/h
#   ("heavy"): mean 14.13 % (10.72-17.67 %). Smith, Byrne, Copperman, Hennessy, Goodall (TRB
#   2004, Hampton Roads): light rain 4-10 %, heavy rain 25-30 %.
# * Speed. Smith et al. (2004): rain of any intensity lowers operating speeds by ~3-6.5 %;
#   Prevedouros & Kongsil (2003, synthesis of 26 studies): FHWA's factors 10 % (light) and 16 %
#   (heavy rain) speed reduction; Rahman & Lownes (Transp. Res. F 15(4), 2012): platooned
#   vehicles 3.7 % slower in rain.
# * Headway. Rahman & Lownes (2012): mean time gap 1.97 s dry, 2.10 s in rain (+6.6 %);
#   Hogema (TNO, 1996): fewer headways below 1 s in rain; Hranac et al. (FHWA-HOP-07-073, 2006):
#   jam density unaffected by weather (so s0 and L stay).
#
# Chosen (proposed) so that the truth's IDM+ capacity v_des / (s0 + v_des·T + L) falls by the
# HCM's mean reduction: dry 27.0 m/s, 1.2 s -> 2 467 veh/h; moderate 25.7 m/s (-4.8 %), 1.3 s
# (+8 %) -> 2 290 veh/h (-7.2 %); heavy 24.3 m/s (-10 %), 1.4 s (+17 %) -> 2 133 veh/h (-13.5 %).
RAIN_FROM_S = 1200.0
RAIN: dict[str, tuple[float, float]] = {  # intensity -> (T_after_s, v_des_after_mps)
    "moderate": (1.3, 25.7),
    "heavy": (1.4, 24.3),
}

# Loop faults on the loops around the sag (8 600-8 900 m) for the periods ending in
# (1800, 3000] s: from before the jam forms there (dry baseline: ~1 980 s) through the AbV's
# whole slow-in (it enters at 2 100 s and reaches p_ep at ~2 490 s).
FAULT_WINDOW = ("detectors.fault_from_s=1800.0", "detectors.fault_until_s=3000.0")
SAG_LOOPS = "[8500.0, 9000.0]"
WIDE_LOOPS = "[7500.0, 8000.0, 8500.0, 9000.0, 9500.0]"


@dataclass(frozen=True)
class _Meta:
    group: str  # "noise", "fault", "rain" or "baseline"
    what: str  # one line for the table
    twin: str  # the no-JAD run with the same truth
    variant: str = ""  # the VARIANTS entry the case runs with ("": the preset as it is)


def _rain_set(intensity: str) -> tuple[str, ...]:
    T, v = RAIN[intensity]
    return (
        f"driver.change_at_s=[{RAIN_FROM_S}]",
        f"driver.T_after_s=[{T}]",
        f"driver.v_des_after_mps=[{v}]",
    )


def _noise_set(k: int) -> tuple[str, ...]:
    e = Estimation()
    return (
        f"detectors.flow_noise_sd_veh_h={k * e.flow_sd_veh_h}",
        f"detectors.occupancy_noise_sd_pct={k * e.occupancy_sd_pct}",
    )


def _catalogue() -> dict[str, tuple[Case, _Meta]]:
    nojad = "jad.twin=false"
    out: dict[str, tuple[Case, _Meta]] = {}

    def add(name: str, source: str, sets: tuple[str, ...], meta: _Meta) -> None:
        out[name] = (Case(name, source, sets), meta)
        if meta.group == "baseline" or not source.endswith("-da"):
            return  # the variants change the DA controller only
        for suffix, (more, _) in VARIANTS.items():  # each right after its preset's case
            v = f"{name}-{suffix}"
            out[v] = (Case(v, source, (*sets, *more)), dataclasses.replace(meta, variant=suffix))

    for intensity in RAIN:
        add(
            f"rob-rain-{intensity}-nojad",
            PAPER_BASELINE,
            _rain_set(intensity),
            _Meta("baseline", f"no JAD, {intensity} rain", f"rob-rain-{intensity}-nojad"),
        )
    for k in NOISE_MULTIPLES:
        e = Estimation()
        add(
            f"rob-noise-x{k}",
            "paper-proper-da",
            (*_noise_set(k), nojad),
            _Meta(
                "noise",
                f"proper, loop noise ×{k} (flow {k * e.flow_sd_veh_h:g} veh/h, occupancy "
                f"{k * e.occupancy_sd_pct:g} %)",
                PAPER_BASELINE,
            ),
        )
    add(
        "rob-noise-x4-oe",
        "paper-oe-da",
        (*_noise_set(4), nojad),
        _Meta("noise", "OE, loop noise ×4", PAPER_BASELINE),
    )
    for name, source, kind, loops, what in (
        ("rob-dropout-sag", "paper-proper-da", "dropout", SAG_LOOPS, "proper, 8.5/9.0 km out"),
        ("rob-dropout-wide", "paper-proper-da", "dropout", WIDE_LOOPS, "proper, 7.5-9.5 km out"),
        ("rob-dropout-sag-oe", "paper-oe-da", "dropout", SAG_LOOPS, "OE, 8.5/9.0 km out"),
        ("rob-stuck-sag", "paper-proper-da", "stuck", SAG_LOOPS, "proper, 8.5/9.0 km stuck"),
    ):
        fault = (f"detectors.fault='{kind}'", f"detectors.fault_loops_m={loops}", *FAULT_WINDOW)
        add(
            name,
            source,
            (*fault, nojad),
            _Meta("fault", f"{what}, periods ending in (1800, 3000] s", PAPER_BASELINE),
        )
    for intensity in RAIN:
        T, v = RAIN[intensity]
        # with DA from proper and OE initial values, and without DA (the contrast: the open
        # loop keeps the dry v_fr = 27 m/s)
        for init, source, suffix in (
            ("proper", "paper-proper-da", ""),
            ("OE", "paper-oe-da", "-oe"),
            ("proper, no DA", "paper-proper-noda", "-noda"),
        ):
            add(
                f"rob-rain-{intensity}{suffix}",
                source,
                (*_rain_set(intensity), nojad),
                _Meta(
                    "rain",
                    f"{init}, {intensity} rain from {RAIN_FROM_S:g} s: T 1.2 → {T:g} s, "
                    f"v_des 27 → {v:g} m/s",
                    f"rob-rain-{intensity}-nojad",
                ),
            )
    return out


def robustness_cases(variants: tuple[str, ...] = ()) -> list[Case]:
    """The robustness runs: the rain twins (no JAD) first, then the JAD-with-DA cases, each
    DA case followed by its runs with the controller options of ``variants`` (names of
    :data:`jadsumo.experiments.paper.VARIANTS`, named ``<case>-<suffix>``: the same noise,
    fault or rain with, e.g., the end time from the loops' counts).

    The shared dry baseline ``paper-nojad`` (:data:`jadsumo.experiments.paper.PAPER_BASELINE`) is
    not
    among them: it is the paper set's. Every JAD case has ``jad.twin=false``; score it against
    :func:`twin_of`.
    """
    return [case for case, meta in _catalogue().values() if meta.variant in ("", *variants)]


def twin_of(case: str) -> str:
    """The name of the no-JAD run with the same truth as ``case`` (its yardstick)."""
    return _catalogue()[case][1].twin


def run_command(case: Case, out_dir: Path) -> list[str]:
    """``jadsumo run`` arguments that run ``case`` alone into ``out_dir/<case.name>``."""
    argv = ["jadsumo", "run", case.source, "--out", str(out_dir / case.name)]
    for item in (*case.overrides, f"name='{case.name}'"):
        argv += ["--set", item]
    return argv


def _num(v: Any) -> float | None:
    return None if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)


def robustness_summary(summary: pd.DataFrame) -> pd.DataFrame:
    """The robustness JAD cases of a scored sweep summary, with their group and setting.

    ``summary``: :func:`jadsumo.experiments.sweep.summarise`'s table of a plan that includes
    :func:`robustness_cases` (each case already scored against :func:`twin_of`'s run). Returns
    its rows of the complete robustness JAD cases with two more columns, ``group`` and
    ``what``, in the catalogue's order.
    """
    cat = _catalogue()
    jad = [n for n, (_, meta) in cat.items() if meta.group != "baseline"]
    base = summary["base_case"] if "base_case" in summary.columns else summary["case"]
    rows = summary[base.isin(jad) & summary["outcome"].notna()].copy()
    rows["base_case"] = base[rows.index]
    rows["group"] = [cat[c][1].group for c in rows["base_case"]]
    rows["variant"] = [cat[c][1].variant for c in rows["base_case"]]
    rows["what"] = [
        cat[c][1].what + (f"; `-{cat[c][1].variant}`" if cat[c][1].variant else "")
        for c in rows["base_case"]
    ]
    order = {name: k for k, name in enumerate(jad)}
    rows["_order"] = rows["base_case"].map(order)
    keys = ["_order", "seed"] if "seed" in rows.columns else ["_order"]
    rows = rows.sort_values(keys, kind="stable").drop(columns="_order")
    return rows.reset_index(drop=True)


def robustness_markdown(summary: pd.DataFrame) -> str:
    """A RESULTS.md section: does JAD with DA still end proper, and at what cost, per case.

    ``summary``: :func:`robustness_summary`'s table (columns ``case, what, da, outcome,
    arrival_error_s, t_ep_true_s, t_ep_final_s, abv_min_speed_mps, delta_att_s, delta_afc_ml,
    density_rmse_veh_km``).
    """

    def fmt(v: Any, unit: str, signed: bool = True) -> str:
        x = _num(v)
        if x is None:
            return "n/a"
        return f"{x:+.1f}{unit}" if signed else f"{x:.1f}{unit}"

    def diff(a: Any, b: Any) -> float | None:
        x, y = _num(a), _num(b)
        return None if x is None or y is None else x - y

    lines = [
        "## Robustness (the paper's future work)",
        "",
        "JAD (`paper-proper-da`; `paper-oe-da` where marked OE; the open loop where marked no",
        "DA) under loop noise, loop faults around the sag and rain, each scored against the",
        "no-JAD run with the same truth (the shared `paper-nojad` for noise and faults, a rain",
        "twin for rain). Noise ×k = k times the noise the EKF assumes (150 veh/h, 1 %",
        "occupancy). Rain: the truth drivers' T and v_des change at t = 1 200 s (moderate /",
        "heavy: the HCM 2010 mean capacity reductions, 7 % / 14 %). ΔATT, ΔAFC: no JAD − JAD",
        f"(positive = JAD helped); ΔATT < {SIGNIFICANT_DETERIORATION_S:g} s is a significant",
        "deterioration. On one lane an early AbV cannot arrive early (it queues: `under`, seen",
        "in its minimum speed), so the arrival error is ~0 unless the AbV is late; the error of",
        "the last t_ep prediction before it arrived shows how close the estimate was.",
        "",
        "| case | setting | proper | arrival error | last t_ep error | AbV min speed | ΔATT "
        "| ΔAFC | density RMSE |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in summary.itertuples():
        proper = "yes" if r.outcome == "proper" else f"**no** ({r.outcome})"
        lines.append(
            f"| {r.case} | {r.what} | {proper} | {fmt(r.arrival_error_s, ' s')} | "
            f"{fmt(diff(r.t_ep_final_s, r.t_ep_true_s), ' s')} | "
            f"{fmt(r.abv_min_speed_mps, ' m/s', signed=False)} | "
            f"{fmt(r.delta_att_s, ' s')} | {fmt(r.delta_afc_ml, ' ml')} | "
            f"{fmt(r.density_rmse_veh_km, ' veh/km', signed=False)} |"
        )
    if summary.empty:
        lines.append("| (no complete runs) | | | | | | | | |")
        da = summary
    else:
        da = summary[summary["da"].astype(bool)]
    variant = da["variant"] if "variant" in da.columns else pd.Series("", index=da.index)
    presets = da[variant == ""]
    n_ok = int((presets["outcome"] == "proper").sum()) if len(presets) else 0
    lines += ["", f"JAD with DA ends proper in {n_ok} of {len(presets)} cases{_by_seed(presets)}."]
    for suffix in VARIANTS:
        rows = da[variant == suffix]
        if len(rows):
            ok = int((rows["outcome"] == "proper").sum())
            lines.append(
                f"With `-{suffix}` ({VARIANTS[suffix][1]}): {ok} of {len(rows)}{_by_seed(rows)}."
            )
    return "\n".join([*lines, ""])


def _by_seed(da: pd.DataFrame) -> str:
    """With several seeds: how many runs of each case ended proper (only ``proper`` counts)."""
    if "seed" not in da.columns or da["seed"].nunique() < 2:
        return ""
    per = da.groupby("base_case", sort=False)["outcome"]
    counts = [f"{c} {int((o == 'proper').sum())}/{len(o)}" for c, o in per]
    return f" (cases × seeds {da['seed'].nunique()}; proper per case: {', '.join(counts)})"
