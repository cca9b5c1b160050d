"""mkdocs hooks (``mkdocs.yml``: ``hooks:``): the pages generated from the code when the site
is built. ``<!-- scenario-reference -->`` becomes the scenario reference
(:mod:`scenario_reference`), ``<!-- cli-help -->`` every command's ``--help``."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from scenario_reference import reference_markdown

from jadsumo.cli.parser import build_parser


def cli_help_markdown() -> str:
    """``jadsumo --help`` and every sub-command's ``--help``, as text blocks."""
    os.environ["COLUMNS"] = "96"  # argparse wraps to the terminal's width
    ap = build_parser()
    sub = next(a for a in ap._actions if isinstance(a, argparse._SubParsersAction))
    parts = [f"### `jadsumo`\n\n```text\n{ap.format_help()}```\n"]
    for name, p in sub.choices.items():
        parts.append(f"### `jadsumo {name}`\n\n```text\n{p.format_help()}```\n")
    return "\n".join(parts)


def on_page_markdown(markdown: str, **kwargs: Any) -> str:
    if "<!-- scenario-reference -->" in markdown:
        markdown = markdown.replace("<!-- scenario-reference -->", reference_markdown())
    if "<!-- cli-help -->" in markdown:
        markdown = markdown.replace("<!-- cli-help -->", cli_help_markdown())
    return markdown
