"""Arguments several sub-commands share (:mod:`jadsumo.cli.parser`,
:mod:`jadsumo.cli.plan_error`)."""

from __future__ import annotations

import argparse

__all__ = ["add_set_option"]


def add_set_option(p: argparse.ArgumentParser, help: str) -> None:
    """``--set SECTION.KEY=VALUE`` (repeatable) into ``args.overrides``."""
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help=help,
    )
