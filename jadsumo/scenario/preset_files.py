"""The presets shipped with the package (``jadsumo/scenario/presets/*.toml``) as plain dicts,
with ``base =`` layering. Building a :class:`~jadsumo.scenario.schema.Scenario` from them is
:mod:`jadsumo.scenario.schema` (``Scenario.preset``) and :mod:`jadsumo.scenario.loading`."""

from __future__ import annotations

import tomllib
from importlib import resources
from typing import Any

from jadsumo.scenario.errors import ScenarioError

__all__ = [
    "list_presets",
    "merge",
    "preset_data",
    "preset_description",
    "read_toml",
    "resolve_base",
]


def list_presets() -> list[str]:
    """Names of the presets shipped with the package."""
    files = resources.files("jadsumo.scenario.presets").iterdir()
    return sorted(p.name.removesuffix(".toml") for p in files if p.name.endswith(".toml"))


def preset_description(name: str) -> str:
    """A preset's one-line description: the first comment line of its TOML file."""
    if name not in list_presets():
        raise ScenarioError(
            f"preset: unknown preset {name!r}; allowed: {', '.join(list_presets())}"
        )
    text = resources.files("jadsumo.scenario.presets").joinpath(f"{name}.toml").read_text("utf-8")
    first = text.lstrip().splitlines()[0] if text.strip() else ""
    return first.removeprefix("#").strip() if first.startswith("#") else ""


def read_toml(text: str, origin: str) -> dict[str, Any]:
    """TOML ``text`` as a dict; malformed TOML is a ScenarioError naming ``origin``."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{origin}: malformed TOML: {exc}") from None


def preset_data(name: str, seen: tuple[str, ...] = ()) -> dict[str, Any]:
    """The preset ``name`` as a plain dict, its ``base =`` chain merged in."""
    if name in seen:
        raise ScenarioError(f"base: preset {name!r} includes itself ({' -> '.join(seen)})")
    if name not in list_presets():
        raise ScenarioError(
            f"preset: unknown preset {name!r}; allowed: {', '.join(list_presets())}"
        )
    text = resources.files("jadsumo.scenario.presets").joinpath(f"{name}.toml").read_text("utf-8")
    return resolve_base(read_toml(text, f"preset {name}"), (*seen, name))


def resolve_base(data: dict[str, Any], seen: tuple[str, ...] = ()) -> dict[str, Any]:
    """``data`` laid over the preset its top-level ``base =`` names (if any)."""
    base = data.pop("base", None)
    if base is None:
        return data
    if not isinstance(base, str):
        raise ScenarioError(f"base: must be a preset name (string), got {base!r}")
    merged = preset_data(base, seen)
    merge(merged, data)
    return merged


def merge(into: dict[str, Any], new: dict[str, Any]) -> None:
    """Lay ``new`` over ``into`` in place, table by table."""
    for key, value in new.items():
        if isinstance(value, dict) and isinstance(into.get(key), dict):
            merge(into[key], value)
        else:
            into[key] = value
