"""Named experiment sets and the local executor: the paper's cases on one shared truth.

Every case is an ordinary run (:func:`jadsumo.runner.run_scenario`) in its own process (libsumo is
one simulation per process; ``spawn``, one task per child). The JAD cases are run without their
own twin (``jad.twin = false``) and scored against the one shared no-JAD run, which has the same
seed, arrivals and AbV departure. A case whose run directory is already complete is not run
again (resume); a case that fails is reported with its error and does not stop the others.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import time
import traceback
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd
from tqdm import tqdm

from jadsumo.scenario import load_scenario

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


@dataclass(frozen=True)
class Case:
    """One run of an experiment: a scenario source, overrides and its run directory."""

    name: str
    source: str
    overrides: tuple[str, ...]


def run_case(case: Case, out_dir: str) -> dict[str, Any]:
    """Worker: run one case (in a fresh process). Errors come back as plain text."""
    from jadsumo.runner import run_scenario

    out = Path(out_dir) / case.name
    if (out / "metrics.json").is_file():
        return {"case": case.name, "status": "skipped (complete)"}
    t0 = time.perf_counter()
    try:
        scenario = load_scenario(case.source, [*case.overrides, f"name='{case.name}'"])
        run_scenario(scenario, out, progress=False)
    except Exception as exc:  # reported, not raised: the other cases go on
        return {
            "case": case.name,
            "status": "failed",
            "error": f"{type(exc).__name__}: {exc}",
            "traceback": traceback.format_exc(limit=5),
        }
    return {"case": case.name, "status": "done", "wall_s": round(time.perf_counter() - t0, 2)}


def run_cases(
    cases: list[Case],
    out_dir: Path,
    jobs: int,
    progress: bool = True,
    executor: Callable[[Case, str], dict[str, Any]] = run_case,
) -> list[dict[str, Any]]:
    """Run the cases locally, ``jobs`` at a time, one process per run."""
    out_dir.mkdir(parents=True, exist_ok=True)
    results: list[dict[str, Any]] = []
    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, max_tasks_per_child=1) as pool:
        futures = {pool.submit(executor, c, str(out_dir)): c for c in cases}
        bar = tqdm(total=len(cases), unit="run", disable=not progress or None, desc="runs")
        for fut in as_completed(futures):
            try:
                results.append(fut.result())
            except Exception as exc:  # a worker that died (killed, out of memory)
                results.append({"case": futures[fut].name, "status": "failed", "error": repr(exc)})
            bar.update(1)
        bar.close()
    return sorted(results, key=lambda r: str(r["case"]))


def paper_cases(jad_overrides: tuple[str, ...] = ()) -> list[Case]:
    """The paper's baseline and its six JAD cases (no own twins: the baseline is shared)."""
    base = Case(PAPER_BASELINE, PAPER_BASELINE, jad_overrides)
    jad = [Case(c, c, (*jad_overrides, "jad.twin=false")) for c in PAPER_CASES]
    return [base, *jad]


def summarise(out_dir: Path, cases: list[Case]) -> pd.DataFrame:
    """One row per JAD case: initial values, DA on/off, outcome, arrival error, ΔATT, ΔAFC."""
    from jadsumo.runner import jad_metrics

    twin = out_dir / PAPER_BASELINE
    rows = []
    for case in cases:
        run = out_dir / case.name
        if case.name == PAPER_BASELINE or not (run / "metrics.json").is_file():
            continue
        s = load_scenario(run / "scenario.toml")
        m = json.loads((run / "metrics.json").read_text())
        j = jad_metrics(s, run, twin)
        rows.append(
            {
                "case": case.name,
                "v_fr_ini_mps": s.ctm.v_fr_mps,
                "rho_cr_nor_ini_veh_km": s.ctm.rho_cr_nor_veh_km,
                "rho_cr_sag_ini_veh_km": s.ctm.rho_cr_sag_veh_km,
                "da": s.estimation.method == "ekf",
                "outcome": j["outcome"],
                "arrival_error_s": j["arrival_error_s"],
                "t_ep_true_s": j["t_ep_true_s"],
                "t_ep_final_s": j["t_ep_final_s"],
                "abv_min_speed_mps": j["abv_min_speed_mps"],
                "delta_att_s": j["delta_att_s"],
                "delta_afc_ml": j["delta_afc_ml"],
                "significant_deterioration": (j["delta_att_s"] or 0.0)
                < SIGNIFICANT_DETERIORATION_S,
                "density_rmse_veh_km": m["density_rmse_veh_km"],
                "v_fr_final_mps": m["v_fr_final_mps"],
                "rho_cr_sag_final_veh_km": m["rho_cr_sag_final_veh_km"],
            }
        )
    return pd.DataFrame(rows)


def results_markdown(summary: pd.DataFrame, runs: list[dict[str, Any]]) -> str:
    """RESULTS.md: which of the paper's claims hold on this truth, with the numbers."""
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
            f"UE without DA: outcome {get('paper-ue-noda', 'outcome')}, AbV minimum speed "
            f"{fmt(get('paper-ue-noda', 'abv_min_speed_mps'), ' m/s')}",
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
        "[ml/veh] (VT-Micro) over the vehicles that completed the road in both runs; positive =",
        "JAD helped. Outcome: `over` = arrived > 30 s late; `under` = ran into the jam (speed",
        "below v_si_min); else `proper`.",
        "",
        "| claim of the paper | holds here | numbers |",
        "|---|---|---|",
    ]
    lines += [f"| {c} | {'yes' if ok else '**no**'} | {n} |" for c, ok, n in claims]
    lines += ["", "## Summary", "", summary.to_markdown(index=False, floatfmt=".2f"), ""]
    failed = [r for r in runs if r["status"] == "failed"]
    if failed:
        lines += ["## Failed runs", ""] + [f"- {r['case']}: {r['error']}" for r in failed]
    return "\n".join(lines) + "\n"
