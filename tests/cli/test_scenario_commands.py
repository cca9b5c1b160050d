"""``jadsumo presets`` and ``jadsumo show``, the help of every command, and ``jadsumo run``'s
summary line (no simulation: the summary is built from metrics)."""

from __future__ import annotations

import argparse
import json
import tomllib
from pathlib import Path

import pytest
import tomli_w

from jadsumo import __version__
from jadsumo.cli.commands import COMMANDS, main
from jadsumo.cli.examples import EXAMPLES
from jadsumo.cli.parser import build_parser
from jadsumo.cli.summary import recorded_wall_s, run_summary
from jadsumo.scenario.loading import load_scenario
from jadsumo.scenario.preset_files import list_presets


def test_presets_lists_every_preset_with_its_first_comment_line(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["presets"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == list_presets()
    by_name = {line.split()[0]: line.split(maxsplit=1)[1] for line in lines}
    assert by_name["default"].startswith("The default scenario: the paper's sag corridor")
    assert all(d.endswith(".") for d in by_name.values()), by_name  # whole sentences


@pytest.mark.parametrize("preset", list_presets())
def test_show_prints_the_resolved_scenario_as_toml(
    preset: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["show", preset]) == 0
    assert tomllib.loads(capsys.readouterr().out) == load_scenario(preset).to_dict()


def test_show_applies_overrides_and_reads_files(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "mine.toml"
    path.write_text('base = "ci-breakdown"\nname = "mine"\n[driver]\nT_s = 1.3\n', "utf-8")
    overrides = ["seed=4", "driver.step_s=0.05"]
    assert main(["show", str(path), *(a for o in overrides for a in ("--set", o))]) == 0
    shown = tomllib.loads(capsys.readouterr().out)
    expected = load_scenario(path, overrides)
    assert shown == expected.to_dict()
    assert (shown["name"], shown["seed"], shown["driver"]["T_s"]) == ("mine", 4, 1.3)
    # what show prints is a complete scenario file: it loads back to the same scenario
    again = tmp_path / "again.toml"
    again.write_text(tomli_w.dumps(shown), "utf-8")
    assert load_scenario(again) == expected


def _subparsers(ap: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    action = next(a for a in ap._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def test_every_argument_has_help_and_every_command_examples() -> None:
    ap = build_parser()
    subs = _subparsers(ap)
    assert set(subs) == set(COMMANDS) == set(EXAMPLES)
    missing = [
        f"{name} {a.dest}"
        for name, p in subs.items()
        for a in p._actions
        if not isinstance(a, argparse._HelpAction) and not a.help
    ]
    assert not missing, missing
    for name, p in subs.items():
        assert isinstance(p.formatter_class, type)
        assert issubclass(p.formatter_class, argparse.RawDescriptionHelpFormatter)
        assert 1 <= len(EXAMPLES[name]) <= 3
        text = p.format_help()
        assert "examples:" in text
        assert all(f"  {cmd}\n" in text for cmd, _ in EXAMPLES[name]), text  # not re-wrapped
        assert all(cmd.split()[1 if cmd.startswith("jadsumo") else 3] == name
                   for cmd, _ in EXAMPLES[name])  # fmt: skip


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"jadsumo {__version__}"


METRICS = {"n_vehicles": 812, "att_s": 401.27, "collisions": 0, "wall_s": 20.0}


def test_run_summary_of_a_jad_run_states_outcome_and_delta_att(tmp_path: Path) -> None:
    (tmp_path / "twin").mkdir()
    (tmp_path / "twin" / "metrics.json").write_text(json.dumps({"wall_s": 12.5}))
    m = {**METRICS, "outcome": "proper", "delta_att_s": 0.84}
    wall = recorded_wall_s(tmp_path, m)
    assert wall == 32.5  # the twin's wall time included
    line = run_summary(tmp_path, m, wall, jad=True)
    assert line == (
        f"{tmp_path}: 812 vehicles, ATT 401.3 s; JAD proper, ΔATT +0.8 s/veh (twin − JAD, "
        "> 0: JAD helped); collisions 0; wall 32.5 s (twin included)"
    )


def test_run_summary_without_jad_or_without_twin(tmp_path: Path) -> None:
    assert run_summary(tmp_path, METRICS, 20.0, jad=False) == (
        f"{tmp_path}: 812 vehicles, ATT 401.3 s; collisions 0; wall 20.0 s"
    )
    assert "JAD without its twin (jad.twin = false): no outcome, no ΔATT" in run_summary(
        tmp_path, METRICS, 20.0, jad=True
    )
    assert "ΔATT n/a" in run_summary(
        tmp_path, {**METRICS, "outcome": "none", "delta_att_s": None}, 20.0, jad=True
    )
    assert recorded_wall_s(tmp_path, METRICS) == 20.0
