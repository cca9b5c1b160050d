"""The scenario: loading the TOML contract of DESIGN.md into a validated :class:`Scenario`.

A scenario is resolved in layers, each overriding the one before::

    dataclass defaults  <  preset (package data)  <  the user's file  <  --set section.key=value

A file (or preset) gives only what differs; it may name another preset to start from with a
top-level ``base = "<preset>"``. Every problem is reported as a :class:`ScenarioError` whose message
names the field, the value and what is allowed; the command line turns it into exit status 2.

This module owns the loading (presets, ``base =`` layering, ``--set`` parsing) and the typed
build (TOML values coerced to the field types). The schema, the frozen dataclasses with their
defaults, is :mod:`jadsumo.schema`; the range and cross-field checks are
:mod:`jadsumo.validation`. Their public names are re-exported here, so ``from jadsumo.scenario
import Scenario`` stays the way in.

Edge units (veh/km, veh/h, percent) live only in field names that say so; the ``*_si`` helpers
in :mod:`jadsumo.units` convert.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import typing
from importlib import resources
from pathlib import Path
from typing import Any, Literal, get_args, get_origin

from jadsumo.schema import (
    CTM,
    JAD,
    SECTIONS,
    TOP_LEVEL,
    Demand,
    Detectors,
    Driver,
    Estimation,
    Output,
    Road,
    Scenario,
    ScenarioError,
)
from jadsumo.validation import is_multiple as is_multiple
from jadsumo.validation import validate

__all__ = [
    "CTM",
    "JAD",
    "Demand",
    "Detectors",
    "Driver",
    "Estimation",
    "Output",
    "Road",
    "Scenario",
    "ScenarioError",
    "list_presets",
    "load_scenario",
]


IGNORED_SECTIONS = ("provenance",)  # written into run directories; ignored when read back


# --------------------------------------------------------------------------- loading


def list_presets() -> list[str]:
    """Names of the presets shipped with the package."""
    files = resources.files("jadsumo.presets").iterdir()
    return sorted(p.name.removesuffix(".toml") for p in files if p.name.endswith(".toml"))


def _read_toml(text: str, origin: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{origin}: malformed TOML: {exc}") from None


def _preset_data(name: str, seen: tuple[str, ...] = ()) -> dict[str, Any]:
    if name in seen:
        raise ScenarioError(f"base: preset {name!r} includes itself ({' -> '.join(seen)})")
    if name not in list_presets():
        raise ScenarioError(
            f"preset: unknown preset {name!r}; allowed: {', '.join(list_presets())}"
        )
    text = resources.files("jadsumo.presets").joinpath(f"{name}.toml").read_text("utf-8")
    return _resolve_base(_read_toml(text, f"preset {name}"), (*seen, name))


def _resolve_base(data: dict[str, Any], seen: tuple[str, ...] = ()) -> dict[str, Any]:
    base = data.pop("base", None)
    if base is None:
        return data
    if not isinstance(base, str):
        raise ScenarioError(f"base: must be a preset name (string), got {base!r}")
    merged = _preset_data(base, seen)
    _merge(merged, data)
    return merged


def _merge(into: dict[str, Any], new: dict[str, Any]) -> None:
    for key, value in new.items():
        if isinstance(value, dict) and isinstance(into.get(key), dict):
            _merge(into[key], value)
        else:
            into[key] = value


def parse_override(text: str) -> tuple[str, Any]:
    """Parse ``section.key=value`` (value in TOML syntax; bare words are strings)."""
    if "=" not in text:
        raise ScenarioError(f"--set {text!r}: expected section.key=value")
    key, raw = (s.strip() for s in text.split("=", 1))
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key, value


def _set_dotted(data: dict[str, Any], key: str, value: Any) -> None:
    parts = key.split(".")
    if len(parts) == 1:
        if parts[0] not in TOP_LEVEL:
            raise ScenarioError(
                f"{key}: unknown field; top-level fields are {', '.join(TOP_LEVEL)}, "
                f"sections are {', '.join(SECTIONS)}"
            )
        data[parts[0]] = value
        return
    if len(parts) != 2 or parts[0] not in SECTIONS:
        raise ScenarioError(f"{key}: unknown field; sections are {', '.join(SECTIONS)}")
    section, name = parts
    allowed = [f.name for f in dataclasses.fields(SECTIONS[section])]
    if name not in allowed:
        raise ScenarioError(f"{key}: unknown field; allowed in [{section}]: {', '.join(allowed)}")
    data.setdefault(section, {})[name] = value


def load_scenario(
    source: str | Path | None = None, overrides: typing.Iterable[str] = ()
) -> Scenario:
    """Load a scenario from a preset name or a TOML file, then apply ``--set`` overrides.

    Args:
        source: a preset name (see :func:`list_presets`), a path to a TOML file, or None for
            the ``default`` preset.
        overrides: strings ``section.key=value``.

    Raises:
        ScenarioError: anything wrong with the input, with a message naming the field.
    """
    if source is None:
        source = "default"
    path = Path(source)
    if str(source).endswith(".toml") or path.exists():
        if not path.is_file():
            raise ScenarioError(f"scenario: file {str(path)!r} does not exist")
        try:
            text = path.read_text("utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise ScenarioError(f"scenario: cannot read {str(path)!r}: {exc}") from None
        data = _resolve_base(_read_toml(text, str(path)))
    else:
        data = _preset_data(str(source))
    for section in IGNORED_SECTIONS:
        data.pop(section, None)
    for item in overrides:
        key, value = parse_override(item)
        _set_dotted(data, key, value)
    return _build(data)


# --------------------------------------------------------------------------- typed build


def _coerce(path: str, value: Any, tp: Any) -> Any:
    origin = get_origin(tp)
    if origin is Literal:
        allowed = get_args(tp)
        if value not in allowed:
            choices = ", ".join(repr(a) for a in allowed)
            raise ScenarioError(f"{path}: {value!r} is not allowed; choose one of {choices}")
        return value
    if origin is tuple:
        (inner, _) = get_args(tp)
        if not isinstance(value, list | tuple):
            raise ScenarioError(f"{path}: expected a list of numbers, got {value!r}")
        return tuple(_coerce(f"{path}[{i}]", v, inner) for i, v in enumerate(value))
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


def _build_section(name: str, cls: type, data: Any) -> Any:
    if not isinstance(data, dict):
        raise ScenarioError(f"[{name}]: expected a table, got {data!r}")
    hints = typing.get_type_hints(cls)
    allowed = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(data) - set(allowed))
    if unknown:
        raise ScenarioError(
            f"{name}.{unknown[0]}: unknown field; allowed in [{name}]: {', '.join(allowed)}"
        )
    kwargs = {k: _coerce(f"{name}.{k}", v, hints[k]) for k, v in data.items()}
    return cls(**kwargs)


def _build(data: dict[str, Any]) -> Scenario:
    unknown = sorted(set(data) - set(TOP_LEVEL) - set(SECTIONS))
    if unknown:
        raise ScenarioError(
            f"{unknown[0]}: unknown field; top-level fields are {', '.join(TOP_LEVEL)}, "
            f"sections are {', '.join(SECTIONS)}"
        )
    hints = typing.get_type_hints(Scenario)
    kwargs: dict[str, Any] = {}
    for key in TOP_LEVEL:
        if key in data:
            kwargs[key] = _coerce(key, data[key], hints[key])
    for name, cls in SECTIONS.items():
        if name in data:
            kwargs[name] = _build_section(name, cls, data[name])
    scenario = Scenario(**kwargs)
    validate(scenario)
    return scenario


def first_difference(a: dict[str, Any], b: dict[str, Any], prefix: str = "") -> str | None:
    """The first field (dotted, sorted order) where two scenario dicts differ, as a phrase."""
    for key in sorted(set(a) | set(b)):
        va, vb = a.get(key), b.get(key)
        if isinstance(va, dict) and isinstance(vb, dict):
            d = first_difference(va, vb, f"{prefix}{key}.")
            if d is not None:
                return d
        elif va != vb:
            return f"{prefix}{key}: {va!r} there, {vb!r} here"
    return None
