"""`jadsumo paper`'s parts: the default set is the named cases, --full adds the rest, each
part's own flag wins over both; RESULTS.md says what the set left out."""

from __future__ import annotations

import pandas as pd
import pytest

from jadsumo.cli.paper_args import PaperParts, paper_parts
from jadsumo.cli.parser import build_parser
from jadsumo.experiments.paper import parse_variants, results_markdown
from jadsumo.experiments.report import paper_plan


def parts(*argv: str) -> PaperParts:
    return paper_parts(build_parser().parse_args(["paper", *argv]))


@pytest.mark.parametrize(
    ("argv", "want", "n_runs"),
    [
        ((), PaperParts("none", False, False, "none"), 7 * 10 + 1),
        (("--full",), PaperParts("small", True, True, "all", True, True), 312),
        (
            ("--full", "--no-oracle", "--sensitivity", "none"),
            PaperParts("none", True, False, "all", True, True),
            (7 + 6) * 10 + (17 + 2 * 13) * 3 + 1,  # each variant's robustness too
        ),
        (("--full", "--no-estimators"), PaperParts("small", True, True, "all", False, True), 312),
        (("--plan-sources",), PaperParts("none", False, False, "none", False, True), 71),
        (("--estimators",), PaperParts("none", False, False, "none", True), 71),
        (
            ("--oracle", "--variants", "clw"),
            PaperParts("none", False, True, "clw"),
            (8 + 3) * 10 + 1,
        ),
        (
            ("--robustness", "--sensitivity-seeds", "101"),
            PaperParts("none", True, False, "none"),
            7 * 10 + 17 + 1,
        ),
        (
            ("--robustness", "--variants", "clw"),
            PaperParts("none", True, False, "clw"),
            (7 + 3) * 10 + (17 + 13) * 3 + 1,
        ),
    ],
)
def test_the_default_is_the_named_cases_and_full_adds_the_rest(
    argv: tuple[str, ...], want: PaperParts, n_runs: int
) -> None:
    got = parts(*argv)
    assert got == want
    args = build_parser().parse_args(["paper", *argv])
    sens_seeds = (101,) if args.sensitivity_seeds else None
    p = paper_plan(got.sensitivity, got.robustness, (), sensitivity_seeds=sens_seeds,
                   variants=parse_variants(got.variants), oracle=got.oracle)  # fmt: skip
    assert len(p.runs) == n_runs
    assert ("paper-oracle-s101" in {r.name for r in p.runs}) is got.oracle


def _named(cases: list[str]) -> pd.DataFrame:
    return pd.DataFrame(
        {
            "case": [f"{c}-s1" for c in cases],
            "base_case": cases,
            "seed": 1,
            "outcome": "proper",
            "status": "complete",
        }
    )


def test_results_say_which_parts_were_left_out() -> None:
    small = results_markdown(_named(["paper-nojad", "paper-proper-da"]), [], robust=False)
    note = next(line for line in small.splitlines() if line.startswith("**Not in this set:**"))
    for part in ("the oracle (`--oracle`)", "the option variants (`--variants all`)",
                 "the sensitivity grid", "the robustness set", "`jadsumo paper --full`"):  # fmt: skip
        assert part in note
    some = results_markdown(
        _named(["paper-nojad", "paper-proper-da", "paper-oracle", "paper-proper-da-clw"]),
        [],
        robust=True,
    )
    note = next(line for line in some.splitlines() if line.startswith("**Not in this set:**"))
    assert "sensitivity grid" in note
    assert "oracle" not in note and "variants" not in note and "robustness" not in note
