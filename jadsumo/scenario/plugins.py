"""The names a scenario may give its estimator and controller (``estimation.method``,
``jad.controller``), and the lookup of the plug-ins among them.

A name is one of three kinds:

* a **built-in** (:data:`BUILTIN`: ``"ekf"``, ``"enkf"``, ``"open-loop"``; ``"jad"``), whose
  classes the registries of the layers above hold (:mod:`jadsumo.estimation.registry`,
  :mod:`jadsumo.control.registry`);
* the name of an **entry point** of the group :data:`ESTIMATORS_GROUP` or
  :data:`CONTROLLERS_GROUP` of an installed distribution (``[project.entry-points]`` in its
  ``pyproject.toml``), found with :func:`importlib.metadata.entry_points`;
* a **``"package.module:Class"``** string (an importable module and an attribute of it).

The scenario layer knows the built-ins only by name (their classes live above it), so the check
here, :func:`check_plugin`, is what makes an unknown name a one-line
:class:`~jadsumo.scenario.errors.ScenarioError` (exit status 2) before anything runs: a
``module:Class`` is imported to check it, an entry point only looked up (loaded when the run
makes its estimator). :func:`load_plugin` gives the object a plug-in name stands for.
"""

from __future__ import annotations

import importlib
import re
from importlib.metadata import EntryPoint, entry_points
from typing import Any

from jadsumo.scenario.errors import ScenarioError, did_you_mean

__all__ = [
    "BUILTIN",
    "CONTROLLERS_GROUP",
    "ESTIMATORS_GROUP",
    "available",
    "check_plugin",
    "is_spec",
    "load_plugin",
]

ESTIMATORS_GROUP = "jadsumo.estimators"
"""The entry-point group of third-party estimators."""
CONTROLLERS_GROUP = "jadsumo.controllers"
"""The entry-point group of third-party controllers."""
BUILTIN: dict[str, tuple[str, ...]] = {
    ESTIMATORS_GROUP: ("ekf", "enkf", "open-loop"),
    CONTROLLERS_GROUP: ("jad",),
}
"""The built-in names of each group, the first one the default."""

_SPEC_RE = re.compile(r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*(\.[A-Za-z_]\w*)*")


def is_spec(name: str) -> bool:
    """Whether ``name`` has the form ``"package.module:Class"``."""
    return _SPEC_RE.fullmatch(name) is not None


def _entry_points(group: str) -> dict[str, EntryPoint]:
    return {ep.name: ep for ep in entry_points(group=group)}


def available(group: str) -> list[str]:
    """The built-in names of ``group``, then its installed entry points' names (sorted)."""
    builtin = BUILTIN[group]
    return [*builtin, *sorted(n for n in _entry_points(group) if n not in builtin)]


def _import_spec(path: str, spec: str) -> Any:
    """The attribute ``Class`` of the module ``package.module`` of ``spec``, or the one-line
    error naming the field."""
    module_name, _, attr = spec.partition(":")
    try:
        obj: Any = importlib.import_module(module_name)
    except ImportError as exc:
        raise ScenarioError(
            f"{path} = {spec!r}: cannot import module {module_name!r} ({exc})"
        ) from None
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ScenarioError(f"{path} = {spec!r}: module {module_name!r} has no {attr!r}")
        obj = getattr(obj, part)
    return obj


def check_plugin(path: str, name: str, group: str) -> None:
    """Raise the one-line :class:`ScenarioError` unless ``name`` is a built-in of ``group``,
    one of its entry points or an importable ``"package.module:Class"``."""
    if name in BUILTIN[group] or name in _entry_points(group):
        return
    if is_spec(name):
        _import_spec(path, name)
        return
    names = available(group)
    raise ScenarioError(
        f"{path} = {name!r}: must be one of {', '.join(map(repr, names))}, an entry point of "
        f"the group {group!r} or 'package.module:Class'{did_you_mean(name.lower(), names)}"
    )


def load_plugin(path: str, name: str, group: str) -> Any:
    """The object (a class or factory) the entry point or ``"package.module:Class"`` ``name``
    stands for; the built-ins are the registries' own.

    Raises:
        ScenarioError: ``name`` is neither (an entry point that fails to load included).
    """
    ep = _entry_points(group).get(name)
    if ep is not None:
        try:
            return ep.load()
        except (ImportError, AttributeError) as exc:
            raise ScenarioError(
                f"{path} = {name!r}: the entry point {ep.value!r} of {group!r} does not load "
                f"({exc})"
            ) from None
    check_plugin(path, name, group)
    return _import_spec(path, name)
