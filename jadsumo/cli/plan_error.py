"""``jadsumo plan-error RUN_DIR ...``: where each JAD run's plan error comes from
(:func:`jadsumo.analysis.plan_sources.plan_error_sources`), one column per source, one row per
run and AbV; the twin is ``RUN_DIR/twin``, the one a sweep's ``summary.csv`` names, or
``--twin``."""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

from jadsumo.cli.options import add_set_option
from jadsumo.rundir import RunDataError, require_run_dir, write_atomic

__all__ = ["COLUMNS", "add_plan_error_args", "check_csv", "plan_error_table", "twin_of", "wide"]

NEEDS = ("scenario.toml", "predictions.parquet", "estimates.parquet", "parameters.parquet")
COLUMNS = ["run", "abv", "source", "t_ep_s", "plan_error_s"]


def check_csv(path: Path) -> None:
    """``--csv`` may name a new file in an existing folder, or a table plan-error wrote (its
    first line is :data:`COLUMNS`); never someone's other file."""
    if not path.parent.is_dir():
        raise RunDataError(f"--csv {str(path)!r}: no such directory")
    if path.exists() or path.is_symlink():
        try:
            first = path.read_text("utf-8").splitlines()[:1] if path.is_file() else None
        except (OSError, UnicodeDecodeError):
            first = None
        if first != [",".join(COLUMNS)]:
            raise RunDataError(f"--csv {str(path)!r}: exists and is not a plan-error table; "
                               "nothing was changed, name a new file")  # fmt: skip


def add_plan_error_args(p: argparse.ArgumentParser) -> None:
    """The sub-command's arguments."""
    p.add_argument("run_dirs", type=Path, nargs="+", metavar="RUN_DIR", help="finished JAD runs")
    p.add_argument(
        "--twin",
        type=Path,
        help="the no-JAD twin of a single RUN_DIR (default: RUN_DIR/twin, or the twin its "
        "sweep's summary.csv names)",
    )
    p.add_argument("--csv", type=Path, help="also write the long table (run, abv, source, ...)")
    add_set_option(
        p,
        "what if: make the estimate again from the run's loop data with this estimation.*, "
        "ctm.* or jad.end_time setting (repeatable), then replay",
    )


def twin_of(run: Path, given: Path | None = None) -> Path:
    """A JAD run's twin: ``given``, its own ``twin/``, or its sweep's (``summary.csv``)."""
    if given is not None:
        return require_run_dir(given, ("metrics.json", "estimates.parquet"))
    if (run / "twin" / "metrics.json").is_file():
        return run / "twin"
    summary = run.parent / "summary.csv"
    if summary.is_file():
        rows = pd.read_csv(summary, usecols=["case", "twin"])
        twin = rows.loc[rows["case"] == run.name, "twin"].dropna()
        if len(twin) and (run.parent / str(twin.iloc[0]) / "metrics.json").is_file():
            return run.parent / str(twin.iloc[0])
    raise RunDataError(f"RUN_DIR {str(run)!r}: no twin found (no twin/, none in ../summary.csv); "
                       "give --twin")  # fmt: skip


def plan_error_table(args: argparse.Namespace) -> pd.DataFrame:
    """The long table of every RUN_DIR: ``run, abv, source, t_ep_s, plan_error_s``."""
    from jadsumo.analysis.plan_sources import RunRecords, plan_error_sources, re_estimated
    from jadsumo.scenario.loading import parse_override

    what_if = dict(parse_override(item) for item in args.overrides)
    if args.csv is not None:
        check_csv(args.csv)

    if args.twin is not None and len(args.run_dirs) > 1:
        raise RunDataError("--twin: only with a single RUN_DIR")
    parts = []
    for run in args.run_dirs:
        try:
            require_run_dir(run, NEEDS)
        except FileNotFoundError as exc:
            raise RunDataError(f"{exc}; plan-error needs a JAD run") from None
        rec = RunRecords.load(run, twin_of(run, args.twin))
        rec = re_estimated(rec, what_if) if what_if else rec
        parts.append(plan_error_sources(rec).assign(run=run.name))
    table = pd.concat(parts, ignore_index=True)[COLUMNS]
    if args.csv is not None:
        write_atomic(args.csv, table.to_csv(index=False).encode("utf-8"))
    return table


def wide(table: pd.DataFrame) -> pd.DataFrame:
    """One row per run and AbV, one column per source (plan error [s]), in SOURCES order."""
    order = list(dict.fromkeys(table["source"]))
    out = table.pivot_table(index=["run", "abv"], columns="source", values="plan_error_s",
                            sort=False, dropna=False)  # fmt: skip
    return out[order]
