"""The scenario reference of the docs, generated from the schema itself.

For every field of :mod:`jadsumo.scenario.schema` (the top level and each section): its
type, default, unit (from the field name's suffix), the allowed values and its description.

* The description is the comment beside the field in ``schema.py`` or
  ``model_sections.py`` (or, failing that, the comment block right above it); other
  comment blocks of a section become its notes.
* The allowed values are the validator's own words: each field is set to values that are out
  of range (and off its step) in an otherwise default scenario, and the messages
  :func:`jadsumo.scenario.validation.validate` answers for that field are collected. Ranges
  that depend on other fields are therefore shown at those fields' defaults, as the messages
  name them. A few fields are only checked together with others (the driver changes, the loop
  fault): :data:`CONTEXT` gives the companions they are probed with.

``tests/test_docs.py`` fails when a field has no description or no allowed values here.
"""

from __future__ import annotations

import dataclasses
import inspect
import io
import re
import tokenize
import typing
from pathlib import Path
from typing import Any, Literal, get_args, get_origin

from jadsumo.scenario.errors import ScenarioError
from jadsumo.scenario.schema import SECTIONS, TOP_LEVEL, Scenario, field_names

UNITS = [  # longest suffix first
    ("_mps2", "m/s²"), ("_mps", "m/s"), ("_veh_km", "veh/km"), ("_veh_h", "veh/h"),
    ("_pct", "%"), ("_per_s", "1/s"), ("_m", "m"), ("_s", "s"),
]  # fmt: skip
RAIN = {"driver.change_at_s": [1800.0], "driver.T_after_s": [1.3], "driver.v_des_after_mps": [25.7]}
FAULT = {
    "detectors.fault": "dropout",
    "detectors.fault_loops_m": [9000.0],
    "detectors.fault_from_s": 1800.0,
    "detectors.fault_until_s": 3000.0,
}
#: companions a field is probed with (it is checked only together with them)
CONTEXT: dict[str, dict[str, Any]] = {
    **{k: RAIN for k in RAIN},
    **{k: FAULT for k in FAULT},
    "jad.abv_depart_s": {"jad.abv": True},
}
#: fields whose range is checked in another field's message (a pair of bounds, an order)
CHECKED_WITH = {
    "detectors.fault_from_s": ["detectors.fault_until_s"],
    "estimation.rho_cr_min_veh_km": ["estimation.rho_cr_max_veh_km"],
    "jad.p_jen_m": ["jad.p_jst_m", "jad.p_ep_m"],
    "ctm.step_s": ["detectors.period_s"],
}


def unit(name: str) -> str:
    """The unit a field name's suffix says (SI unless it says veh/km, veh/h or %)."""
    return next((u for suffix, u in UNITS if name.endswith(suffix)), "–")


def _class_comments(cls: type) -> tuple[dict[str, str], list[str]]:
    """A dataclass's field comments (beside, or failing that right above, each field) and
    its other comment blocks, read from the module that defines it."""
    source = Path(inspect.getfile(cls)).read_text("utf-8")
    lines = source.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(f"class {cls.__name__}"))
    end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith(("class", "@"))),
               len(lines))  # fmt: skip
    fields = {f.name for f in dataclasses.fields(cls)}
    docs: dict[str, str] = {}
    blocks: list[str] = []
    block: list[str] = []
    tokens = tokenize.generate_tokens(io.StringIO("\n".join(lines[start:end]) + "\n").readline)
    for tok in tokens:
        if tok.type == tokenize.COMMENT:
            text = tok.string.lstrip("#").strip()
            m = re.match(r"\s*(\w+)\s*:", tok.line)
            if m and m.group(1) in fields and tok.line.lstrip()[0] != "#":
                docs[m.group(1)] = text
            else:
                block.append(text)
        elif tok.type == tokenize.NAME and block and tok.string in fields:
            if tok.line.lstrip().startswith(tok.string):
                docs.setdefault(f"?{tok.string}", " ".join(block))
                blocks.append(" ".join(block))
                block = []
    for name in fields:  # the block right above stands in for a missing comment beside
        above = docs.pop(f"?{name}", None)
        if name not in docs and above is not None:
            docs[name] = above
            blocks.remove(above)
    return {k: v for k, v in docs.items() if not k.startswith("?")}, blocks


def _bad_values(tp: Any, default: Any) -> list[Any]:
    """Values that break any range or step rule a field of type ``tp`` may have."""
    if tp is float:
        return [-1e9, 0.0, 1e9, default * 1.0000371 + 0.000371]
    if tp is int:
        return [-1, 2**31]
    if tp is str:
        return ["", "a b", "x" * 200]
    if get_origin(tp) is tuple and get_args(tp)[0] is str:
        return [["e1"], ["e1", "e1"], []]
    if get_origin(tp) is tuple:
        seq = list(default) or [0.0]
        out = [[*seq[:-1], v] for v in (-1e9, 1e9)] + [[v, *seq[1:]] for v in (-1e9, 1e9)]
        return [*out, [*seq, seq[-1]], [*seq, 1e9], []]
    return []


def allowed(path: str) -> str:
    """What the field at dotted ``path`` accepts, in the validator's words."""
    section, _, name = path.rpartition(".")
    cls = SECTIONS[section] if section else Scenario
    tp = typing.get_type_hints(cls)[name]
    if get_origin(tp) is Literal:
        return "one of " + ", ".join(f"`{a!r}`" for a in get_args(tp))
    if tp is bool:
        return "`true` or `false`"
    default = getattr(cls(), name)
    base = Scenario().replace(CONTEXT.get(path, {}))
    found: list[str] = []
    for value in _bad_values(tp, default):
        try:
            base.replace({path: value})
        except ScenarioError as exc:
            field, sep, rule = str(exc).partition(": ")
            field = re.sub(r" = .*", "", field)
            rule = re.sub(r", has \d+$", "", rule)  # drop the probe's own count
            if not sep or "expected" in rule:
                continue  # a type error
            if re.fullmatch(rf"{re.escape(path)}(\[\d+\])?", field):
                text = f"each value {rule}" if "[" in field and rule.startswith("must") else rule
            elif field in CHECKED_WITH.get(path, []):
                text = f"see `{field}`"
            else:
                continue
            if text not in found:
                found.append(text)
    return "; ".join(found)


def _default(value: Any) -> str:
    if isinstance(value, bool):
        return f"`{str(value).lower()}`"
    if isinstance(value, tuple):
        return "`[" + ", ".join(f'"{v}"' if isinstance(v, str) else f"{v:g}" for v in value) + "]`"
    if isinstance(value, str):
        return f'`"{value}"`'
    return f"`{value:g}`" if isinstance(value, float) else f"`{value}`"


def _type(tp: Any) -> str:
    if get_origin(tp) is Literal:
        return "string"
    if get_origin(tp) is tuple:
        return "list of strings" if get_args(tp)[0] is str else "list of numbers"
    return {float: "number", int: "integer", str: "string", bool: "boolean"}[tp]


def rows() -> list[dict[str, str]]:
    """One row per field, in the schema's order (top level first)."""
    out = []
    for section, cls in [("", Scenario), *SECTIONS.items()]:
        docs, _ = _class_comments(cls)
        hints = typing.get_type_hints(cls)
        names = TOP_LEVEL if not section else [f.name for f in dataclasses.fields(cls)]
        for name in names:
            path = f"{section}.{name}" if section else name
            out.append({
                "path": path, "section": section or "(top level)", "name": name,
                "type": _type(hints[name]), "default": _default(getattr(cls(), name)),
                "unit": unit(name), "allowed": allowed(path), "description": docs.get(name, ""),
            })  # fmt: skip
    return out


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def _first_paragraph(doc: str | None) -> str:
    text = (doc or "").strip().split("\n\n")[0]
    text = re.sub(r":\w+:`~?([^`]+)`", r"`\1`", text)
    return " ".join(text.split())


def reference_markdown() -> str:
    """The reference: one table per section, after the top-level fields."""
    by_section: dict[str, list[dict[str, str]]] = {}
    for row in rows():
        by_section.setdefault(row["section"], []).append(row)
    parts = []
    for section, items in by_section.items():
        cls = Scenario if section == "(top level)" else SECTIONS[section]
        title = section if section == "(top level)" else f"[{section}]"
        parts.append(f"## {title}\n\n{_first_paragraph(cls.__doc__)}\n")
        parts.append("| field | type | default | unit | allowed | description |")
        parts.append("|---|---|---|---|---|---|")
        for r in items:
            cells = [f"`{r['path']}`", r["type"], r["default"], r["unit"], r["allowed"],
                     r["description"]]  # fmt: skip
            parts.append("| " + " | ".join(_cell(c) for c in cells) + " |")
        _, notes = _class_comments(cls)
        parts += [""] + [f"*Note:* {n}\n" for n in notes]
    assert [r["path"] for r in rows()] == field_names()
    return "\n".join(parts)


if __name__ == "__main__":
    print(reference_markdown())
