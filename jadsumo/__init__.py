"""jadsumo: jam-absorption driving with data assimilation, co-simulated with Eclipse SUMO.

The public face for Python users (each name is imported on first use, so ``import jadsumo``
stays cheap and changes no environment variable)::

    jadsumo.run(...)  jadsumo.open_run(path)  jadsumo.sweep(grid, out)  jadsumo.Run
    jadsumo.Scenario  jadsumo.load_scenario(...)  jadsumo.list_presets()  jadsumo.ScenarioError

The command line is ``jadsumo`` (:mod:`jadsumo.cli.commands`).
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_PUBLIC = {
    "run": "jadsumo.experiments.api",
    "open_run": "jadsumo.experiments.api",
    "sweep": "jadsumo.experiments.api",
    "Run": "jadsumo.experiments.api",
    "Scenario": "jadsumo.scenario.schema",
    "load_scenario": "jadsumo.scenario.loading",
    "list_presets": "jadsumo.scenario.preset_files",
    "ScenarioError": "jadsumo.scenario.errors",
}
__all__ = ["__version__", *_PUBLIC]


def __getattr__(name: str) -> Any:
    if name in _PUBLIC:
        return getattr(importlib.import_module(_PUBLIC[name]), name)
    raise AttributeError(f"module 'jadsumo' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
