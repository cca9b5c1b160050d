"""Loading a scenario: presets, ``base =`` layering and ``--set`` overrides, into a validated
:class:`~jadsumo.scenario.schema.Scenario`.

A scenario is resolved in layers, each overriding the one before::

    dataclass defaults  <  preset (package data)  <  the user's file  <  --set section.key=value

A file (or preset) gives only what differs; it may name another preset to start from with a
top-level ``base = "<preset>"``. Every problem is reported as a
:class:`~jadsumo.scenario.errors.ScenarioError` whose message names the field, the value and what
is allowed; the command line turns it into exit status 2. The schema and the typed build are
:mod:`jadsumo.scenario.schema`, the range and cross-field checks
:mod:`jadsumo.scenario.validation`.
"""

from __future__ import annotations

import tomllib
import typing
from pathlib import Path
from typing import Any

from jadsumo.scenario.errors import ScenarioError
from jadsumo.scenario.preset_files import list_presets, preset_data, read_toml, resolve_base
from jadsumo.scenario.schema import Scenario, build_scenario, set_dotted

__all__ = [
    "first_difference",
    "load_scenario",
    "parse_override",
]


IGNORED_SECTIONS = ("provenance",)  # written into run directories; ignored when read back


# --------------------------------------------------------------------------- loading


def parse_override(text: str) -> tuple[str, Any]:
    """Parse ``section.key=value`` (value in TOML syntax; bare words are strings)."""
    if "=" not in text:
        raise ScenarioError(f"--set {text!r}: expected section.key=value")
    if any(c in text for c in "\n\r\x00"):
        raise ScenarioError(
            f"--set {text!r}: holds a line break or NUL; give one section.key=value per --set"
        )
    key, raw = (s.strip() for s in text.split("=", 1))
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key, value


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
        if path.suffix != ".toml":
            raise ScenarioError(
                f"scenario: {str(path)!r} is not a scenario file; jadsumo expects a TOML "
                f"scenario (*.toml) or a preset name ({', '.join(list_presets())})"
            )
        try:
            text = path.read_text("utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise ScenarioError(f"scenario: cannot read {str(path)!r}: {exc}") from None
        data = resolve_base(read_toml(text, str(path)))
        _absolute_files(data, path.parent)
    else:
        data = preset_data(str(source))
    for section in IGNORED_SECTIONS:
        data.pop(section, None)
    for item in overrides:
        key, value = parse_override(item)
        set_dotted(data, key, value)
    _absolute_files(data, Path.cwd())
    return build_scenario(data)


FILE_FIELDS = ("profile_file", "net_file")  # [road]'s file names


def _absolute_files(data: dict[str, Any], folder: Path) -> None:
    """``[road]``'s relative file names made absolute against ``folder`` (the scenario
    file's, or the working directory's for ``--set``): a run directory's ``scenario.toml``
    then names the same files wherever it is read."""
    road = data.get("road")
    if not isinstance(road, dict):
        return
    for key in FILE_FIELDS:
        value = road.get(key)
        if isinstance(value, str) and value and not Path(value).expanduser().is_absolute():
            road[key] = str((folder / value).resolve())


# --------------------------------------------------------------------------- comparing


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
