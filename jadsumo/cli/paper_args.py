"""``jadsumo paper``'s own arguments and the parts of the paper set they choose.

By default the set is the paper's named cases (the no-JAD baseline and the six JAD cases of
Fig. 5 and Fig. 6) at the reporting seeds: 71 runs, about 10 minutes on 2 cores. ``--full``
adds the rest: the oracle, the option variants, the sensitivity grid and the robustness set
(312 runs, about 70 minutes), the plan errors' sources and the estimator comparison. Each part's
own flag, when given, wins over ``--full`` either way.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

__all__ = ["PaperParts", "add_paper_args", "paper_parts"]


def add_paper_args(p: argparse.ArgumentParser) -> None:
    """The arguments that choose the paper set's seeds and parts."""
    p.add_argument(
        "--full",
        action="store_true",
        help="the whole set: the named cases and also the oracle, the option variants (all), "
        "the sensitivity grid (small), the robustness set (312 runs, ~70 min on 2 cores), the "
        "plan errors' sources and the estimator comparison; without it, the baseline and the "
        "six cases only (71 runs, ~10 min); the flags below choose each part either way",
    )
    p.add_argument(
        "--sensitivity",
        choices=["none", "small", "full"],
        default=None,
        help="the grid of initial v_fr, ρ_cr,nor, ρ_cr,sag: small = 3×1×3, full = 3×3×3, "
        "each without and with DA (default: small with --full, else none)",
    )
    p.add_argument(
        "--seeds",
        metavar="LIST",
        help="the seeds every named case runs at, each with its own no-JAD twin: a comma list, "
        "a range a-b or both (e.g. 1-10 or 1-5,8); default: 101-110, ten seeds no preset or "
        "test was tuned on",
    )
    p.add_argument(
        "--sensitivity-seeds",
        metavar="LIST",
        help="the seeds of the sensitivity grid and the robustness set (same form); default: "
        "the first 3 of --seeds",
    )
    p.add_argument(
        "--robustness",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="the robustness runs (loop noise, loop faults, rain; 17 runs at each of "
        "--sensitivity-seeds, and the 13 DA ones again for each of --variants) (default: with "
        "--full only)",
    )
    p.add_argument(
        "--oracle",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="the oracle's reference at every seed: one AbV told the twin's true traffic, "
        "the ceiling of the control design (2 runs per seed: it runs its own twin) "
        "(default: with --full only)",
    )
    p.add_argument(
        "--sequential",
        action="store_true",
        help="also run sequential JAD (paper-seq-noda, -da, -oracle) at every seed of --seeds "
        "and add its section to RESULTS.md (4 more runs per seed: the oracle runs its own twin)",
    )
    p.add_argument(
        "--variants",
        metavar="LIST",
        default=None,
        help="the DA cases again with the toolkit's options: a comma list of count (the end "
        "time from the loops' counts) and clw (that, the loops' confirmation and waypoints), "
        "all or none (default: all with --full, else none)",
    )
    p.add_argument(
        "--plan-sources",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="where each DA run's plan error comes from: its predictions replayed with the "
        "state, the parameters or the inflow from its twin (plan_sources.csv and a RESULTS.md "
        "section; no extra SUMO run) (default: with --full only)",
    )
    p.add_argument(
        "--estimators",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="the estimator comparison: EKF, EnKF and the open loop re-estimating every seed's "
        "no-JAD loop data (no extra SUMO run) and its RESULTS.md section (default: with "
        "--full only)",
    )


@dataclass(frozen=True)
class PaperParts:
    """Which parts of the paper set run, besides the named cases."""

    sensitivity: str  # the grid's level: none, small or full
    robustness: bool
    oracle: bool
    variants: str  # the --variants list (parsed by jadsumo.experiments.paper.parse_variants)
    estimators: bool = False
    plan_sources: bool = False


def paper_parts(args: argparse.Namespace) -> PaperParts:
    """The parts ``args`` choose: each part's flag, else what ``--full`` says."""
    full = bool(args.full)

    def pick(value: object, with_full: object, without: object) -> object:
        return value if value is not None else (with_full if full else without)

    return PaperParts(
        sensitivity=str(pick(args.sensitivity, "small", "none")),
        robustness=bool(pick(args.robustness, True, False)),
        oracle=bool(pick(args.oracle, True, False)),
        variants=str(pick(args.variants, "all", "none")),
        estimators=bool(pick(args.estimators, True, False)),
        plan_sources=bool(pick(args.plan_sources, True, False)),
    )
