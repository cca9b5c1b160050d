"""The docs site's generated pages and its promises: the scenario reference has every field
of the schema (with a description and its allowed values), every page is in the navigation,
and the README's two commands are at its top and in CI."""

from __future__ import annotations

from pathlib import Path

import pytest

from jadsumo.scenario.schema import field_names
from tools.mkdocs_hooks import cli_help_markdown, on_page_markdown
from tools.scenario_reference import reference_markdown, rows

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = {r["path"]: r for r in rows()}


@pytest.mark.parametrize("path", field_names())
def test_the_scenario_reference_documents_every_field(path: str) -> None:
    """A new field without a comment beside it in schema.py, or without a validator, fails."""
    row = REFERENCE[path]
    assert row["description"], f"{path}: no comment beside the field in schema.py"
    assert row["allowed"], f"{path}: no allowed values found (does validation check it?)"
    assert row["default"] and row["unit"] and row["type"]


def test_the_reference_page_has_a_row_per_field_and_nothing_else() -> None:
    text = reference_markdown()
    listed = [line.split("|")[1].strip().strip("`") for line in text.splitlines()
              if line.startswith("| `")]  # fmt: skip
    assert listed == field_names()
    page = (ROOT / "docs" / "scenario-reference.md").read_text("utf-8")
    assert "<!-- scenario-reference -->" in page
    assert "| `driver.T_s` | number | `1.2` | s | must be in (0, 10] |" in on_page_markdown(page)


def test_the_cli_page_has_every_command_help() -> None:
    text = cli_help_markdown()
    for name in ("run", "plot", "estimate", "paper", "sweep", "replay", "net", "bench",
                 "presets", "show", "plan-error"):  # fmt: skip
        assert f"### `jadsumo {name}`" in text
    assert "examples:" in text


def test_every_page_is_in_the_navigation() -> None:
    config = (ROOT / "mkdocs.yml").read_text("utf-8")
    pages = sorted(p.name for p in (ROOT / "docs").glob("*.md"))
    assert [p for p in pages if f": {p}" not in config] == []


def test_the_readme_starts_with_the_two_commands_and_ci_runs_the_test_command() -> None:
    readme = (ROOT / "README.md").read_text("utf-8")
    head = readme[: readme.index("```", readme.index("```bash") + 7)]
    assert "uv run jadsumo run" in head and "uv run pytest" in head
    ci = (ROOT / ".ci" / "run").read_text("utf-8")
    assert "\nuv run pytest\n" in ci
    assert "mkdocs build --strict" in ci


def test_the_citation_file_names_the_paper_and_the_software() -> None:
    """CITATION.cff parses, cites the implemented paper with its four authors, year and arXiv
    DOI (the .tex's title and authors), and the software with its licence."""
    import yaml

    doc = yaml.safe_load((ROOT / "CITATION.cff").read_text("utf-8"))
    assert doc["cff-version"] == "1.2.0" and doc["type"] == "software" and doc["license"] == "MIT"
    paper = doc["preferred-citation"]
    tex = ROOT.parent / "shared" / "paper" / "jad-with-data-assimilation.tex"
    assert paper["title"] == "Jam-absorption driving with data assimilation"
    assert [a["family-names"] for a in paper["authors"]] == [
        "Li",
        "Nishi",
        "Yanagisawa",
        "Nishinari",
    ]
    if tex.is_file():  # the paper's source, beside the repository on the development machine
        text = tex.read_text("utf-8")
        assert all(a["given-names"] + " " + a["family-names"] in text for a in paper["authors"])
    assert paper["year"] == 2024 and paper["doi"] == "10.48550/arXiv.2409.03968"


@pytest.mark.parametrize("page", sorted(p.name for p in (ROOT / "docs").glob("*.md")))
def test_every_table_has_the_same_cells_in_every_row(page: str) -> None:
    """A "|" inside a cell (say, |mean|) splits it and shifts the rest of the row."""
    rows: list[str] = []
    for line in [*(ROOT / "docs" / page).read_text("utf-8").splitlines(), ""]:
        if line.startswith("|"):
            rows.append(line)
            continue
        counts = {r.replace("\\|", "").count("|") for r in rows}
        assert len(counts) <= 1, f"{page}: the table starting {rows[0][:60]!r}"
        rows = []
