"""The commands that read scenarios without running anything: ``jadsumo presets`` (the
packaged presets with their one-line descriptions) and ``jadsumo show`` (a scenario resolved
and validated, printed as the TOML a run directory's ``scenario.toml`` would hold, without its
``[provenance]``)."""

from __future__ import annotations

import argparse

import tomli_w

from jadsumo.cli.parser import EXIT_OK
from jadsumo.scenario.loading import load_scenario
from jadsumo.scenario.preset_files import list_presets, preset_description

__all__ = ["cmd_presets", "cmd_show"]


def cmd_presets(args: argparse.Namespace) -> int:
    """One line per preset: its name and the first comment line of its TOML file."""
    names = list_presets()
    width = max(len(n) for n in names)
    for name in names:
        print(f"{name:<{width}}  {preset_description(name)}".rstrip())
    return EXIT_OK


def cmd_show(args: argparse.Namespace) -> int:
    """The resolved, validated scenario (preset or file, ``base =`` and ``--set`` applied)."""
    scenario = load_scenario(args.scenario, args.overrides)
    print(tomli_w.dumps(scenario.to_dict()), end="")
    return EXIT_OK
