"""Two sets of finished sweep runs of the DA cases side by side, paired by seed: the tables of
``docs/experiments.md`` ("The trigger confirmed by a loop").

``uv run python tools/paired_runs.py DIR_A TEMPLATE_A DIR_B TEMPLATE_B SEEDS`` reads each
folder's ``summary.csv`` (outcome, plan error, time held up, ΔATT, ΔAFC, the twin AbV's
lowest speed) and each run's ``metrics.json`` (the dispatch time); a template names a run from
``{case}`` (proper, ue, oe) and ``{seed}``, e.g. ``'paper-{case}-da-s{seed}'``. It prints per
case and set: the outcome counts, the plan error's mean and sd, the time held up (mean and
max), ΔATT and ΔAFC with their 95 % Student-t intervals over seeds; per case the paired
differences B − A (dispatch time, ΔATT, ΔAFC); then the per-seed table. A run that was not
dispatched counts ΔATT = ΔAFC = 0 (its traffic is its twin's) and has no plan error.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pandas as pd

from jadsumo.analysis.replication import Interval, mean_interval, paired_difference
from jadsumo.experiments.seeds import parse_seeds

CASES = ("proper", "ue", "oe")
OUTCOMES = ("proper", "no-jam", "under", "over", "not-dispatched", "not-engaged", "none")


def load(folder: Path, template: str, case: str, seeds: tuple[int, ...]) -> pd.DataFrame:
    """One case's runs over the seeds, indexed by seed."""
    summary = pd.read_csv(folder / "summary.csv").set_index("case")
    rows = []
    for seed in seeds:
        name = template.format(case=case, seed=seed)
        r = summary.loc[name]
        if r["status"] != "complete":
            raise SystemExit(f"{folder / name}: status {r['status']}, not complete")
        m = json.loads((folder / name / "metrics.json").read_text())
        rows.append(
            {
                "seed": seed,
                "outcome": r["outcome"],
                "dispatch_s": m.get("abv_dispatch_s"),
                "plan_error_s": r["plan_error_s"],
                "held_up_s": r["abv_held_up_s"],
                "twin_min_v": r["abv_min_speed_nj_mps"],
                "datt": r["delta_att_s"],
                "dafc": r["delta_afc_ml"],
            }
        )
    return pd.DataFrame(rows).set_index("seed").astype({"dispatch_s": float})


def fmt(i: Interval, unit: str) -> str:
    """``+1.9 [-0.2, +4.0] s``."""
    if i.n == 0:
        return "n/a"
    return f"{i.mean:+.1f} [{i.mean - i.half_width:+.1f}, {i.mean + i.half_width:+.1f}] {unit}"


def case_row(case: str, tag: str, t: pd.DataFrame) -> str:
    counts = t.outcome.value_counts()
    outcomes = ", ".join(f"{int(counts[k])} {k}" for k in OUTCOMES if k in counts)
    plan = t.plan_error_s.dropna()
    return (
        f"| {case} | {tag} | {outcomes} | {plan.mean():+.1f} ({plan.std(ddof=1):.1f}) s | "
        f"{t.held_up_s.mean():.1f} / {t.held_up_s.max():.1f} s | "
        f"{fmt(mean_interval(list(t.datt)), 's')} | {fmt(mean_interval(list(t.dafc)), 'ml')} |"
    )


def paired_row(case: str, a: pd.DataFrame, b: pd.DataFrame) -> str:
    shift = b.dispatch_s - a.dispatch_s
    both = int(shift.notna().sum())
    return (
        f"| {case} | {fmt(mean_interval(list(shift)), 's')}; later on {int((shift > 0).sum())}"
        f" of {both} | {fmt(paired_difference(list(b.datt), list(a.datt)), 's')} | "
        f"{fmt(paired_difference(list(b.dafc), list(a.dafc)), 'ml')} |"
    )


def seed_row(case: str, seed: int, x: pd.Series, y: pd.Series) -> str:
    def pair(col: str, spec: str) -> str:
        return f"{x[col]:{spec}} → {y[col]:{spec}}".replace("+nan", "–").replace("nan", "–")

    return (
        f"| {case} | {seed} | {x.outcome} → {y.outcome} | {pair('dispatch_s', '.0f')} s | "
        f"{pair('twin_min_v', '.1f')} | {pair('plan_error_s', '+.1f')} s | "
        f"{pair('held_up_s', '.1f')} s | {pair('datt', '+.1f')} s | {pair('dafc', '+.1f')} ml |"
    )


def main(argv: list[str]) -> None:
    dir_a, tmpl_a, dir_b, tmpl_b, seeds_arg = argv
    seeds = parse_seeds(seeds_arg, 500, "seeds")
    sets = {
        c: (load(Path(dir_a), tmpl_a, c, seeds), load(Path(dir_b), tmpl_b, c, seeds)) for c in CASES
    }
    print("| case | set | outcomes | plan error: mean (sd) | held up: mean / max | ΔATT | ΔAFC |")
    print("|---|---|---|---|---|---|---|")
    for c, (a, b) in sets.items():
        print(case_row(c, "A", a))
        print(case_row(c, "B", b))
    print("\n| case | dispatch B − A | ΔATT B − A | ΔAFC B − A |\n|---|---|---|---|")
    for c, (a, b) in sets.items():
        print(paired_row(c, a, b))
    print(
        "\n| case | seed | outcome | dispatch | twin AbV's lowest speed [m/s] | plan error | "
        "held up | ΔATT | ΔAFC |\n|---|---|---|---|---|---|---|---|---|"
    )
    for c, (a, b) in sets.items():
        for seed in seeds:
            print(seed_row(c, seed, a.loc[seed], b.loc[seed]))


if __name__ == "__main__":
    main(sys.argv[1:])
