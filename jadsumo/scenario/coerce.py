"""Coercion of a TOML (or Python) value to a scenario field's declared type, with the one-line
error of :class:`~jadsumo.scenario.errors.ScenarioError` naming the field when it does not fit.
"""

from __future__ import annotations

import math
from typing import Any, Literal, get_args, get_origin

from jadsumo.scenario.errors import ScenarioError

__all__ = ["coerce_value"]


def coerce_value(path: str, value: Any, tp: Any) -> Any:
    """``value`` read from TOML (or Python) as the field type ``tp`` at ``path``: Literal names,
    tuples of numbers, bool, int, finite float, str; anything else is a one-line
    :class:`ScenarioError` naming the field."""
    origin = get_origin(tp)
    if origin is Literal:
        allowed = get_args(tp)
        if value not in allowed:
            choices = ", ".join(repr(a) for a in allowed)
            if not isinstance(value, str) and all(isinstance(a, str) for a in allowed):
                hint = str(value).lower() if str(value).lower() in allowed else allowed[0]
                raise ScenarioError(  # e.g. nan, inf or true read as TOML values, not names
                    f"{path}: expected one of {choices} (a string), got the "
                    f"{type(value).__name__} {value!r}; quote it, e.g. {path}='{hint}'"
                )
            raise ScenarioError(f"{path}: {value!r} is not allowed; choose one of {choices}")
        return value
    if origin is tuple:
        (inner, _) = get_args(tp)
        if not isinstance(value, list | tuple):
            kind = "strings" if inner is str else "numbers"
            raise ScenarioError(f"{path}: expected a list of {kind}, got {value!r}")
        return tuple(coerce_value(f"{path}[{i}]", v, inner) for i, v in enumerate(value))
    if tp is bool:
        if not isinstance(value, bool):
            raise ScenarioError(f"{path}: expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{path}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ScenarioError(f"{path}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ScenarioError(f"{path}: expected a finite number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ScenarioError(f"{path}: expected a string, got {value!r}")
        return value
    raise TypeError(f"unsupported field type {tp!r} at {path}")  # pragma: no cover
