"""The field rules the scenario's validators share, each failing with the one-line message
``"<field> = <value>: <allowed>"`` (a :class:`~jadsumo.scenario.errors.ScenarioError`):
ranges, whole multiples of a step (:func:`is_multiple`), and SUMO's time resolution.
"""

from __future__ import annotations

import math
import typing
from typing import TYPE_CHECKING, Any

from jadsumo.scenario.errors import ScenarioError

if TYPE_CHECKING:
    from jadsumo.scenario.schema import Scenario

__all__ = [
    "SUMO_TIME_RESOLUTION_S",
    "fail",
    "is_multiple",
    "multiple",
    "nonneg",
    "on_sumo_step",
    "positive",
]

SUMO_TIME_RESOLUTION_S = 0.001
"""SUMO counts time in whole milliseconds: its step must be a multiple of this."""


def fail(path: str, value: Any, allowed: str) -> typing.NoReturn:
    """Raise the one-line :class:`ScenarioError` ``"<field> = <value>: <allowed>"``."""
    raise ScenarioError(f"{path} = {value!r}: {allowed}")


def positive(path: str, value: float, upper: float = math.inf) -> None:
    """``value`` in (0, upper]."""
    if not 0.0 < value <= upper:
        rng = "must be > 0" if math.isinf(upper) else f"must be in (0, {upper:g}]"
        fail(path, value, rng)


def nonneg(path: str, value: float, upper: float = math.inf) -> None:
    """``value`` in [0, upper]."""
    if not 0.0 <= value <= upper:
        rng = "must be >= 0" if math.isinf(upper) else f"must be in [0, {upper:g}]"
        fail(path, value, rng)


def is_multiple(value: float, step: float, rel: float = 1e-9) -> bool:
    """True if ``value`` is a positive integer multiple of ``step`` (to round-off)."""
    k = round(value / step)
    return k >= 1 and abs(value - k * step) <= rel * max(abs(value), step)


def multiple(path: str, value: float, step_path: str, step: float) -> None:
    """``value`` a positive whole multiple of the field ``step_path`` = ``step``."""
    if not step > 0.0:  # the step's own range may be checked later, with its section
        positive(step_path, step)
    if not is_multiple(value, step):
        fail(path, value, f"must be a positive integer multiple of {step_path} = {step:g}")


def on_sumo_step(path: str, value: float, s: Scenario) -> None:
    """``value`` a whole number of SUMO steps (``driver.step_s`` when ``sumo.step_s`` is 0)."""
    multiple(path, value, "sumo.step_s" if s.sumo.step_s else "driver.step_s", s.sumo_step_s)
